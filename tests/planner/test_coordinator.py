"""The per-zone coordinator: FIFO identities, L_i / C_i, the t^m recursion, Y_i."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cityspec.coordination.coordinator import Coordinator, InfeasiblePlan, ZoneGeometry, spacing
from cityspec.coordination.optimal import Bounds, minimum_time

B = Bounds(v_min=2.0, v_max=8.33, u_min=-3.0, u_max=3.0, gamma=6.0, h=0.5)
ZONE = ZoneGeometry("x", 45.0, {"north": 12.0, "east": 12.0})


def test_entry_time_is_the_earliest_feasible_and_continuous_in_entry_speed() -> None:
    def t_m(v0: float) -> float:
        c = Coordinator(ZONE, B, v_z=7.0)
        ((y, plan),) = c.admit(0.0, [(1, "north", 0.0, v0)])
        assert plan.feasible and y.t_m == pytest.approx(plan.T)
        return y.t_m

    speeds = np.linspace(0.5, 8.3, 80)
    times = np.array([t_m(v) for v in speeds])
    # never earlier than the bang-bang minimum time, and within 0.6 s of it
    floor = np.array(
        [minimum_time(v, 45.0, 7.0, replace(B, v_min=min(B.v_min, v))) for v in speeds]
    )
    assert np.all(times >= floor - 1e-9) and np.all(times - floor < 0.6)
    # faster entry, earlier arrival; no jump anywhere (the old rule jumped by 14 s at v_min)
    assert np.all(np.diff(times) < 1e-3)
    assert np.max(np.abs(np.diff(times))) < 0.1
    assert abs(t_m(1.99) - t_m(2.01)) < 0.01


def test_spacing_uses_the_leaders_occupancy() -> None:
    zone = ZoneGeometry("x", 45.0, {"north": 12.0, "east": 20.0}, "intersection", 5.0)
    assert spacing(zone, "east", "north", 6.0, 0.5, 7.0) == 25.0  # leader's S + car length
    assert spacing(zone, "north", "east", 6.0, 0.5, 7.0) == 17.0
    assert spacing(zone, "north", "north", 6.0, 0.5, 7.0) == 9.5  # same lane: delta
    merge = replace(zone, kind="merge", lengths={"north": 2.0, "east": 2.0})
    assert spacing(merge, "east", "north", 6.0, 0.5, 7.0) == 9.5  # shared road after: >= delta


def test_no_feasible_plan_names_vehicle_zone_and_reason() -> None:
    c = Coordinator(ZONE, B, v_z=2.0)
    with pytest.raises(InfeasiblePlan) as err:  # 8 m/s to 2 m/s at 3 m/s^2 needs 10 m
        c.admit(3.0, [(7, "north", 40.0, 8.0)])
    assert err.value.vehicle == 7 and err.value.zone == "x"
    assert "braking from 8.00 to 2.00 m/s" in str(err.value) and "5.00 m" in str(err.value)


def test_fifo_identities_and_sets() -> None:
    c = Coordinator(ZONE, B, v_z=7.0, seed=1)
    ((y1, p1),) = c.admit(0.0, [(8, "north", 0.0, 7.0)])
    ((y2, p2),) = c.admit(1.0, [(12, "east", 0.0, 7.0)])
    ((y3, p3),) = c.admit(2.5, [(18, "north", 0.0, 7.0)])
    assert [y.index for y in (y1, y2, y3)] == [1, 2, 3]
    assert y1.same_lane == () and y1.conflicting == ()
    assert y2.same_lane == () and y2.conflicting == (8,)
    assert y3.same_lane == (8,) and y3.conflicting == (12,)
    assert y1.t_m < 45 / 7  # earliest feasible: faster than cruising at 7 m/s
    assert y2.t_m == pytest.approx(y1.t_m + 12 / 7, abs=0.01)  # conflicting: S_{i-1}/v^z
    assert y3.t_m == pytest.approx(y2.t_m + 12 / 7, abs=0.01)
    assert all(p.feasible for p in (p1, p2, p3))
    assert [h.vehicle for h in c.history] == [8, 12, 18]
    c.leave(8)
    ((y4, _),) = c.admit(3.0, [(2, "east", 0.0, 7.0)])
    assert y4.index == 4  # identities are never reused
    assert y4.same_lane == (12,) and y4.conflicting == (18,)


def test_ties_broken_at_random_with_seed() -> None:
    def order(seed: int) -> list[int]:
        c = Coordinator(ZONE, B, v_z=7.0, seed=seed)
        got = c.admit(0.0, [(1, "north", 0.0, 7.0), (2, "east", 0.0, 7.0), (3, "west", 0, 7.0)])
        return [y.vehicle for y, _ in got]

    orders = {tuple(order(s)) for s in range(20)}
    assert len(orders) > 1  # the seed changes the order
    assert order(5) == order(5)  # and the same seed repeats it
    assert all(sorted(o) == [1, 2, 3] for o in orders)


def test_same_lane_follower_keeps_rear_end_gap() -> None:
    c = Coordinator(ZONE, B, v_z=7.0, seed=0)
    c.admit(0.0, [(1, "north", 0.0, 4.0)])  # slow leader
    ((y, plan),) = c.admit(5.0, [(2, "north", 0.0, 8.0)])
    assert y.same_lane == (1,)
    assert plan.feasible
    lead = c.queue[0].plan
    t = np.linspace(0, plan.T, 300)
    gap = lead.p(t + 5.0) - plan.p(t)
    assert np.all(gap >= B.gamma + B.h * plan.v(t) - 1e-6)
