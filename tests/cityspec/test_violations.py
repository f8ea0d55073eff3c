"""The limit check shared by `udssc plan` and `udssc sim`, on hand-made tracks of a merge."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cityspec.scenario import load_scenario
from cityspec.violations import KINDS, Track, check, counts

SC = load_scenario(Path(__file__).parents[1] / "planner" / "data" / "merge.yaml")
K = SC.scale
LIM = SC.limits
T = np.arange(0.0, 30.0, 0.1)
ZONE_A = 6.141592653589793 * K  # m1 begins here on route a (full scale)
ZONE_B = 5.141592653589793 * K
L, S = 1.2 * K, 0.4 * K


def cruise(vid: int, route: str, zone: float, t_zone: float, v: float) -> Track:
    """A car at constant speed v whose centre reaches the zone start at t_zone."""
    s0 = zone - v * t_zone
    return Track(vid, route, s0, v * T, np.full_like(T, v))


def kinds(tracks: list[Track]) -> dict[str, int]:
    return counts(check(SC, T, tracks, LIM, K))


def test_separated_cars_break_no_limit() -> None:
    got = kinds([cruise(1, "a", ZONE_A, 8.0, 7.0), cruise(3, "b", ZONE_B, 14.0, 7.0)])
    assert got == dict.fromkeys(KINDS, 0)


def test_two_roads_in_the_zone_at_once_by_footprint() -> None:
    # b's nose enters 0.5 s after a's centre: a's tail (S + half a car later) is still inside
    found = check(
        SC, T, [cruise(1, "a", ZONE_A, 8.0, 7.0), cruise(3, "b", ZONE_B, 8.5, 7.0)], LIM, K
    )
    over = [x for x in found if x.what == "zone_overlap:m1"]
    assert len(over) == 1 and over[0].id == 3
    # a's tail leaves at 8 + (10 + 2.5)/7 s; b's nose enters at 8.5 - 2.5/7 s
    assert np.isclose(over[0].value, 8 + 12.5 / 7 - (8.5 - 2.5 / 7), atol=0.02)
    # b's nose entering just after a's tail has left is no overlap
    assert (
        kinds([cruise(1, "a", ZONE_A, 8.0, 7.0), cruise(3, "b", ZONE_B, 8 + 15.2 / 7, 7.0)])[
            "zone_overlap"
        ]
        == 0
    )


def test_speed_bounds_and_the_entry_speed_exemption() -> None:
    fast = check(SC, T, [cruise(1, "a", ZONE_A, 8.0, 9.0)], LIM, K)
    # 270 m in 30 s on a 178.5 m loop: two passes through the control zone, one run each
    assert [x.what for x in fast] == ["v_max", "v_max"] and fast[0].value == 9.0
    # entering below v_min (from rest) and never slower than on entry is allowed
    assert kinds([cruise(1, "a", ZONE_A, 20.0, 1.5)])["v_min"] == 0
    # entering at 5 m/s and dropping to 1 m/s inside the control zone is not
    v = np.where(T < 4.0, 5.0, 1.0)
    travel = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
    s0 = ZONE_A - L - 5.0 * 3.0  # enters the control zone at t = 3 s
    got = check(SC, T, [Track(1, "a", s0, travel, v)], LIM, K)
    low = [x for x in got if x.what == "v_min"]
    assert len(low) == 1 and low[0].value == 1.0 and low[0].limit == LIM.v_min
    assert [x.what for x in got if x.what.startswith("u_")] == ["u_min"]  # -40 m/s² at 4 s


def test_rear_end_gap_below_gamma_plus_h_v() -> None:
    lead, follow = cruise(1, "a", ZONE_A, 8.0, 7.0), cruise(2, "a", ZONE_A, 8.0 + 10.0 / 7, 7.0)
    found = [x for x in check(SC, T, [lead, follow], LIM, K) if x.what == "rear_end"]
    assert len(found) == 1 and found[0].id == 2
    assert np.isclose(found[0].value, 10.0 - (LIM.gamma + LIM.h * 7.0))
    far = cruise(2, "a", ZONE_A, 8.0 + 15.0 / 7, 7.0)
    assert kinds([lead, far])["rear_end"] == 0


def test_fifo_inversion() -> None:
    # b enters its control zone first (slow), a enters later (fast) and reaches m1 first
    slow_b = cruise(3, "b", ZONE_B, 12.0, 3.0)  # control-zone entry at 12 - 30/3 = 2 s
    fast_a = cruise(1, "a", ZONE_A, 8.0, 7.0)  # entry at 8 - 30/7 = 3.7 s
    found = [x for x in check(SC, T, [slow_b, fast_a], LIM, K) if x.what.startswith("fifo")]
    assert len(found) == 1 and found[0].id == 1 and found[0].what == "fifo:m1"
    assert np.isclose(found[0].value, 4.0, atol=0.05)


def test_a_speed_window_checks_the_mean_speed_not_single_samples() -> None:
    from cityspec.violations import Tolerance

    # cruising at 8.0 m/s (v_max 8.33) with one 0.1 s sample of drive noise at 8.6 m/s: the
    # distance hardly changes, so the mean speed over 0.5 s stays under v_max
    base = cruise(1, "a", ZONE_A, 8.0, 8.0)
    v = base.v.copy()
    v[70] = 8.6
    spike = Track(1, "a", base.s0, base.travel + np.where(np.arange(T.size) >= 70, 0.06, 0.0), v)
    assert kinds([spike])["v_max"] == 1
    windowed = Tolerance(speed_window=0.5)
    assert counts(check(SC, T, [spike], LIM, K, windowed))["v_max"] == 0
    # a real overshoot lasting a second is still found, with its mean speed as the value
    v2 = base.v.copy()
    fast = (T >= 6.0) & (T < 7.0)
    v2[fast] = 8.8
    travel = np.concatenate([[0.0], np.cumsum(0.5 * (v2[1:] + v2[:-1]) * np.diff(T))])
    over = [
        x
        for x in check(SC, T, [Track(1, "a", base.s0, travel, v2)], LIM, K, windowed)
        if x.what == "v_max"
    ]
    assert len(over) == 1 and 8.6 < over[0].value <= 8.8 + 1e-9
