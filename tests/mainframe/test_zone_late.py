"""The zone rule when a conflict zone is taken while a CAV is already too close to stop before
it (two loops, x1; sans-IO through the mainframe core): the CAV brakes as hard as it may, stops
as early as it can (partly in the zone), waits there while the other car is in the zone, and
goes on once it is out."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from citysim.metrics import rectangles_overlap  # the sim's collision test, not the supervisor's
from cityspec import wire
from cityspec.profiles import constant_profile
from cityspec.scenario import Scenario, load_scenario
from mainframe.core import CavSpec, CoreSettings, MainframeCore
from mainframe.supervisor import fleet_for

TWO_LOOPS = Path(__file__).parents[1] / "cityspec" / "data" / "two_loops.yaml"
V = 0.28
DT = 0.05  # s between horizon samples


def corners(x: float, y: float, th: float) -> np.ndarray:
    """A 0.2 × 0.1 m body's corners (4, 2), centred on its motion-capture point."""
    c, s = math.cos(th), math.sin(th)
    box = ((0.1, 0.05), (-0.1, 0.05), (-0.1, -0.05), (0.1, -0.05))
    return np.array([(x + u * c - v * s, y + u * s + v * c) for u, v in box])


@pytest.fixture
def scenario() -> Scenario:
    return load_scenario(TWO_LOOPS)


def make_core(
    sc: Scenario, s0: dict[int, float], human: int | None, speeds: dict[int, float] | None = None
) -> MainframeCore:
    speeds = speeds or {}
    specs = [
        CavSpec(
            v.id,
            v.route,
            sc.routes[v.route],
            ("127.0.0.1", 9),
            constant_profile(v.id, speeds.get(v.id, V), 120.0, s0=s0[v.id], ramp=2.0),
            human=v.id == human,
        )
        for v in sc.vehicles
    ]
    mf = MainframeCore(specs, CoreSettings(), fleet=fleet_for(sc))
    mf.command(0.0, "arm")
    mf.command(0.0, "start")
    return mf


def status(vid: int, seq: int, v: float) -> bytes:
    st = wire.Status(
        vid, seq, 0, 0, 0, wire.Mode.RUN, wire.ErrorCode.NONE, 90, 0.0, v, 0.0, 0.0, 0.0, 7800, 0, 0
    )
    return wire.encode_status(st)


def horizons(mf: MainframeCore) -> tuple[np.ndarray, np.ndarray]:
    rec = mf.batch.rec
    return rec["s"][:, None] + rec["samples"][:, :, 0], rec["samples"][:, :, 1].astype(float)


def x1_start(mf: MainframeCore, route: int) -> float:
    """m, where x1's widened stretch begins on ``route`` (0: a, 1: b)."""
    sup = mf.supervisor
    assert sup is not None
    e = next(k for k, e in enumerate(sup.map.entries) if e.zone_id == "x1" and e.route == route)
    return float(sup.zones.start[e])


class Floor:
    """Ticks at 50 Hz from t = 1 s: each CAV is where its last command put it (and reports
    RUN at that speed), the human car wherever ``human_at(t)`` puts it (no status)."""

    def __init__(self, mf: MainframeCore, sc: Scenario, human: int) -> None:
        self.mf, self.sc, self.human = mf, sc, human
        self.last = {v.id: float(mf.bank.s0[i]) for i, v in enumerate(sc.vehicles)}
        self.v = dict.fromkeys(self.last, 0.0)
        self.k = 0

    def tick(self, human_at: float) -> tuple[np.ndarray, np.ndarray]:
        now = 1.0 + self.k * 0.02
        self.last[self.human] = human_at
        for v in self.sc.vehicles:
            route = self.sc.routes[v.route]
            self.mf.on_pose(now, v.id, *route.pose_at(route.wrap(self.last[v.id])))
            if v.id != self.human:
                self.mf.on_status(now, status(v.id, self.k, self.v[v.id]))
        self.mf.tick(now, round(now * 1e6))
        s, v = horizons(self.mf)
        for i, veh in enumerate(self.sc.vehicles):
            if veh.id != self.human:
                self.last[veh.id], self.v[veh.id] = float(s[i, 0]), float(v[i, 0])
        self.k += 1
        return s, v


def test_a_cav_too_close_to_stop_brakes_hard_and_waits_inside_while_the_zone_is_taken(
    scenario: Scenario,
) -> None:
    # Human car 3 stands on loop b, its front 3 cm short of x1's widened stretch: the CAVs pass
    # it. CAV 1 comes up loop a at 0.28 m/s. When CAV 1 is 0.15 m from x1's stretch (it needs
    # 0.16 m to stop braking at 2·|u_min|), car 3's driver drives into x1 at 0.2 m/s and
    # crosses it.
    mf = make_core(scenario, {1: 0.5, 2: 4.5, 3: 0.0}, human=3)
    a0, b0 = x1_start(mf, 0), x1_start(mf, 1)
    stand = b0 - 0.03
    mf = make_core(scenario, {1: 0.5, 2: 4.5, 3: stand}, human=3)
    sup = mf.supervisor
    assert sup is not None
    eb = sup.rules.emergency_brake
    e_a, e_b = (
        next(k for k, e in enumerate(sup.map.entries) if e.zone_id == "x1" and e.route == r)
        for r in (0, 1)
    )
    out_a = a0 + float(sup.zones.zone_len[e_a, 0])
    out_b = b0 + float(sup.zones.zone_len[e_b, 0])  # car 3 is out of x1's stretch here
    floor = Floor(mf, scenario, human=3)
    while floor.last[1] < a0 - 0.15:
        floor.tick(stand)
        assert floor.k < 2000
    assert floor.v[1] == pytest.approx(V, abs=1e-6)  # at its plan's speed, nothing holds it
    s_go, v_go = floor.last[1], floor.v[1]
    k_go = floor.k
    route_a, route_b = scenario.routes["a"], scenario.routes["b"]

    def human(k: int) -> float:
        return stand + 0.2 * (k - k_go + 1) * 0.02

    def touching() -> bool:
        one = corners(*route_a.pose_at(route_a.wrap(floor.last[1])))
        three = corners(*route_b.pose_at(route_b.wrap(floor.last[3])))
        return rectangles_overlap(one, three)

    # The first horizon after the zone is taken brakes at 2·|u_min| from its first sample to a
    # standstill: it stops as early as its braking limit allows, partly in x1's stretch.
    s, v = floor.tick(human(floor.k))
    decel = -np.diff(v[0]) / DT
    assert decel.max() <= eb + 1e-3  # float32 on the wire
    assert v[0, -1] == pytest.approx(0.0, abs=1e-4)
    k_stop = int(v_go / eb / DT)
    assert np.all(decel[:k_stop] == pytest.approx(eb, abs=2e-3))
    assert s[0, -1] == pytest.approx(s_go + v_go * 0.02 + v_go**2 / (2 * eb), abs=0.012)
    assert s[0, -1] > a0
    # It stands there while car 3 is in x1 (nothing commands a person; no body touches).
    stood = []
    while floor.last[3] < out_b - 0.01:
        floor.tick(human(floor.k))
        stood.append(floor.last[1])
        assert not touching()
    assert max(stood) == pytest.approx(float(s[0, -1]), abs=0.012)
    assert stood[-1] - stood[-40] < 1e-4 and floor.v[1] < 1e-3  # at rest, waiting
    # Car 3 out of x1: car 1 goes on through x1.
    for _ in range(150):
        floor.tick(human(floor.k))
        assert not touching()
    assert floor.last[1] > out_a + 0.1
    rep = mf.supervision()
    holds = [e["what"] for e in rep["events"] if e["vehicle_id"] == 1 and e["kind"] == "hold"]  # type: ignore[union-attr]
    assert holds[:2] == [
        "zone x1: 3 first, too close to stop: braking hard",
        "zone x1: in it after 3, waits until 3 is out",
    ]
    assert rep["vehicles"]["1"]["interventions"] >= 1  # type: ignore[index]
    assert rep["vehicles"]["3"]["interventions"] == 0  # type: ignore[index]


def test_a_cav_too_close_to_stop_goes_on_when_it_clears_the_zone_before_the_other_comes(
    scenario: Scenario,
) -> None:
    # As above, but car 3's driver sets off from 0.55 m before x1's stretch at 0.1 m/s: it
    # reaches x1 in 5.5 s, CAV 1 is through x1 in under 2 s. Braking would only stop CAV 1 in
    # x1, in car 3's way: it carries on at its plan's speed.
    mf = make_core(scenario, {1: 0.5, 2: 4.5, 3: 0.0}, human=3)
    a0, b0 = x1_start(mf, 0), x1_start(mf, 1)
    stand = b0 - 0.55
    mf = make_core(scenario, {1: 0.5, 2: 4.5, 3: stand}, human=3)
    sup = mf.supervisor
    assert sup is not None
    floor = Floor(mf, scenario, human=3)
    while floor.last[1] < a0 - 0.15:
        floor.tick(stand)
        assert floor.k < 2000
    k_go = floor.k
    speeds = []
    for _ in range(120):
        floor.tick(stand + 0.1 * (floor.k - k_go + 1) * 0.02)
        speeds.append(floor.v[1])
    e_a = next(k for k, e in enumerate(sup.map.entries) if e.zone_id == "x1" and e.route == 0)
    assert floor.last[1] > a0 + float(sup.zones.zone_len[e_a, 0])  # through x1
    assert min(speeds) == pytest.approx(V, abs=1e-6)  # never braked
    assert floor.last[3] < b0  # car 3 had not reached x1
    assert not [e for e in mf.supervision()["events"] if e["vehicle_id"] == 1]  # type: ignore[union-attr]


def test_a_car_in_a_zone_stops_short_of_a_car_that_came_in_after_it_and_stands_in_its_way(
    scenario: Scenario,
) -> None:
    # CAV 1 creeps into x1 at 0.05 m/s past human car 3, who stands 5 cm short of x1's stretch
    # on loop b. As CAV 1 comes in, car 3's driver drives into x1 at 0.3 m/s and stops with its
    # tail still over loop a (0.3 m into its 0.38 m stretch) for 3.8 s, then drives on. CAV 1
    # came in first, but its way on runs into car 3's body: it stops short of it and waits.
    mf = make_core(scenario, {1: 0.5, 2: 4.5, 3: 0.0}, human=3)
    a0, b0 = x1_start(mf, 0), x1_start(mf, 1)
    stand = b0 - 0.05
    mf = make_core(scenario, {1: a0 - 0.4, 2: 4.5, 3: stand}, human=3, speeds={1: 0.05})
    sup = mf.supervisor
    assert sup is not None
    floor = Floor(mf, scenario, human=3)
    route_a, route_b = scenario.routes["a"], scenario.routes["b"]
    while floor.last[1] < a0:
        floor.tick(stand)
        assert floor.k < 2000
    assert floor.v[1] == pytest.approx(0.05, abs=1e-6)  # nothing held it: car 3 stood
    h = stand
    held_at = []
    for j in range(420):
        h = min(h + 0.3 * 0.02, b0 + 0.3) if j < 250 else h + 0.3 * 0.02
        floor.tick(h)
        one = corners(*route_a.pose_at(route_a.wrap(floor.last[1])))
        three = corners(*route_b.pose_at(route_b.wrap(h)))
        assert not rectangles_overlap(one, three)
        if 50 <= j < 250:
            held_at.append(floor.last[1])
    # It braked as car 3 came in, and stood short of car 3's way while car 3 stood in its way.
    assert max(held_at) < a0 + 0.02 and max(held_at) - min(held_at) < 1e-4
    assert floor.last[1] > a0 + 0.1  # car 3 out of x1: it went on
    holds = [e["what"] for e in mf.supervision()["events"] if e["vehicle_id"] == 1]  # type: ignore[union-attr]
    assert holds[0] == "zone x1: 3 stands in its way"
