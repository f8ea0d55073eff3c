"""The car ahead across a split: a car that has just turned off a shared road still has its body
over the other lane where the roads part at a shallow angle (the default city's north and west
loops after their shared stretch)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cityspec.scenario import load_scenario
from mainframe.cars_ahead import CarsAhead, split_look_back
from mainframe.supervisor import fleet_for

ROOT = Path(__file__).parents[2]
CITY = ROOT / "scenarios" / "udssc.yaml"
TWO_LOOPS = Path(__file__).parents[1] / "cityspec" / "data" / "two_loops.yaml"


def split_on(route: str, segment: str) -> float:
    """m, route position where ``segment`` ends on ``route``."""
    r = load_scenario(CITY).routes[route]
    k = [g.id for g in r.segments].index(segment)
    return float(r.offsets[k + 1])


def test_look_back_is_gamma_or_until_the_rear_is_clear() -> None:
    sc = load_scenario(CITY)
    m, rules = fleet_for(sc)
    lb = split_look_back(m, rules.gamma, rules.car_length, rules.car_width)
    west, north = m.index["west"], m.index["north"]
    assert np.all(lb >= rules.gamma)
    # West parts from north at a shallow angle: 0.30 m past the split its centre line is only
    # 8 cm off north's, so its rear is clear at about 0.50 m.
    assert lb[west, north] == pytest.approx(0.50, abs=0.03)
    # The rear point there is a car width plus the margin off north's centre line.
    r_w, r_n = sc.routes["west"], sc.routes["north"]
    split = split_on("west", "wn_shared")
    xw, yw, _ = r_w.poses(np.array([split + lb[west, north] - 0.5 * rules.car_length]))
    u = np.linspace(3.0, 5.5, 2500)
    xn, yn, _ = r_n.poses(u)
    assert np.min(np.hypot(xn - xw[0], yn - yw[0])) >= rules.car_width + 0.04 - 1e-3
    m2, rules2 = fleet_for(load_scenario(TWO_LOOPS))
    assert np.all(split_look_back(m2, rules2.gamma, 0.2, 0.1) == rules2.gamma)


@pytest.mark.parametrize(("past", "held"), [(0.40, True), (0.60, False)])
def test_a_car_just_past_a_shallow_split_still_holds_the_follower(past: float, held: bool) -> None:
    sc = load_scenario(CITY)
    m, rules = fleet_for(sc)
    route = np.array([m.index["west"], m.index["north"]], dtype=np.intp)
    lb = split_look_back(m, rules.gamma, rules.car_length, rules.car_width)
    ahead = CarsAhead(m, route, lb)
    # Car 0 stands on west `past` beyond the split; car 1 on north 5 cm before it.
    pos = np.array([split_on("west", "wn_shared") + past, split_on("north", "wn_shared") - 0.05])
    k = 41
    s_lead, v_lead, leader = ahead.find(
        pos, np.zeros((2, k)), np.zeros((2, k)), np.ones(2, dtype=bool), rules.lookahead_m
    )
    if held:
        assert leader[1] == 0
        # Counted where it would be on north: the same distance past the split.
        assert s_lead[1, 0] == pytest.approx(pos[1] + 0.05 + past, abs=1e-9)
        assert np.all(v_lead[1] == 0.0)
    else:
        assert leader[1] == -1 and np.all(np.isinf(s_lead[1]))
    assert leader[0] == -1  # the follower is behind it, never ahead


@pytest.mark.parametrize(
    ("past", "held"), [(0.05, True), (0.20, True), (0.60, True), (0.80, False)]
)
def test_past_a_split_after_a_shared_stretch_shorter_than_the_look_back(
    past: float, held: bool
) -> None:
    # The corridor's ramp b shares only a_b (0.5 m) with the main road a, and a car on a keeps
    # its body over b's lane for 0.73 m past where a leaves a_b: a car that stopped there holds
    # the car behind it on b from the split on, not only once it is 0.23 m past it.
    sc = load_scenario(ROOT / "scenarios" / "corridor.yaml")
    m, rules = fleet_for(sc)
    a, b = m.index["a"], m.index["b"]
    lb = split_look_back(m, rules.gamma, rules.car_length, rules.car_width)
    assert lb[a, b] == pytest.approx(0.73, abs=0.02)
    split_a = float(
        sc.routes["a"].offsets[[g.id for g in sc.routes["a"].segments].index("a_b") + 1]
    )
    split_b = float(
        sc.routes["b"].offsets[[g.id for g in sc.routes["b"].segments].index("a_b") + 1]
    )
    ahead = CarsAhead(m, np.array([a, b], dtype=np.intp), lb)
    pos = np.array([split_a + past, split_b - 0.15])
    k = 41
    s_lead, _, leader = ahead.find(
        pos, np.zeros((2, k)), np.zeros((2, k)), np.ones(2, dtype=bool), rules.lookahead_m
    )
    if held:
        assert leader[1] == 0
        assert s_lead[1, 0] == pytest.approx(pos[1] + 0.15 + past, abs=1e-9)
    else:
        assert leader[1] == -1
    assert leader[0] == -1
