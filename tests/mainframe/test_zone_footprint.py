"""The zone rule keeps bodies apart, not only route positions: each crossing's stretch reaches
over every position at which a car's body can touch one on a conflicting road (merges at any
angle, zones of any length)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from citysim.metrics import rectangles_overlap  # the sim's collision test, not the supervisor's
from cityspec.scenario import ConflictZone, Crossing
from cityspec.track import Arc, Line, Route
from mainframe.cars_ahead import split_look_back
from mainframe.roadmap import RoadMap
from mainframe.zone_footprint import body_extents

LENGTH, WIDTH, GAMMA = 0.2, 0.1, 0.3


def corners(x: float, y: float, th: float) -> np.ndarray:
    """A body's corners (4, 2), centred on its motion-capture point, along the path."""
    c, s = math.cos(th), math.sin(th)
    hl, hw = 0.5 * LENGTH, 0.5 * WIDTH
    return np.array(
        [
            (x + u * c - v * s, y + u * s + v * c)
            for u, v in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))
        ]
    )


def merge_map(alpha: float, radius: float, d_main: float, d_ramp: float, extra: float) -> RoadMap:
    """A main road and a ramp that joins it tangentially after an arc of ``radius`` turning
    ``alpha``; the zone begins ``d_main`` / ``d_ramp`` before the merge point and reaches
    ``extra`` past it on both."""
    shared = Line("sh", (0.0, 0.0), (4.0, 0.0))
    main = Route(
        "m", [Line("m0", (-8.0, 0.0), (0.0, 0.0)), shared, Line("m2", (4.0, 0.0), (8.0, 0.0))]
    )
    arc = Arc("r1", (0.0, -radius), radius, math.pi / 2 + alpha, -alpha)
    x0, y0 = arc.start_point
    lead = Line("r0", (x0 - 6.0 * math.cos(alpha), y0 - 6.0 * math.sin(alpha)), (x0, y0))
    ramp = Route("r", [lead, arc, shared, Line("r2", (4.0, 0.0), (6.0, 3.0))])
    merge_r = 6.0 + arc.length
    zone = ConflictZone(
        "M",
        "merge",
        0.75,
        1.8,
        (
            Crossing("m", 8.0 - d_main, d_main + extra, 1.8),
            Crossing("r", merge_r - d_ramp, d_ramp + extra, 1.8),
        ),
    )
    return RoadMap({"m": main, "r": ramp}, [zone])


def assert_bodies_apart(m: RoadMap, lo: np.ndarray, hi: np.ndarray) -> int:
    """Every pair of positions at which the two bodies touch has both cars inside their widened
    stretches, except pairs the gap rule keeps apart (one on the shared road less than γ ahead
    of the other). Returns how many touching pairs were found."""
    e_m, e_r = m.entries
    merge = {e_m.route: 8.0, e_r.route: float(m.routes[e_r.route].offsets[2])}
    grid = {}
    for e, a, b in ((e_m, lo[0], hi[0]), (e_r, lo[1], hi[1])):
        s = np.arange(e.s + a - 1.0, e.s + b + 0.6, 0.01)
        x, y, th = m.routes[e.route].poses(s)
        inside = (s >= e.s + a) & (s < e.s + b)
        grid[e.route] = (s, x, y, th, inside)
    sm, xm, ym, thm, in_m = grid[e_m.route]
    sr, xr, yr, thr, in_r = grid[e_r.route]
    near = np.hypot(xm[:, None] - xr[None, :], ym[:, None] - yr[None, :]) < 0.25
    touching = 0
    for i, j in zip(*np.nonzero(near), strict=True):
        if in_m[i] and in_r[j]:
            continue  # the zone rule never lets both in at once
        # On the shared road each is where the other would be the same distance past the merge.
        past_m, past_r = sm[i] - merge[e_m.route], sr[j] - merge[e_r.route]
        if (past_m >= 0 and 0 <= past_m - past_r < GAMMA) or (
            past_r >= 0 and 0 <= past_r - past_m < GAMMA
        ):
            continue  # the follower keeps γ to the car ahead
        if rectangles_overlap(corners(xm[i], ym[i], thm[i]), corners(xr[j], yr[j], thr[j])):
            touching += 1
            pytest.fail(f"bodies touch at m {sm[i]:.3f} (inside {in_m[i]}), r {sr[j]:.3f}")
    return touching


def extents(m: RoadMap) -> tuple[np.ndarray, np.ndarray]:
    return body_extents(m, GAMMA, LENGTH, WIDTH, split_look_back(m, GAMMA, LENGTH, WIDTH))


def test_a_tangent_ramp_stretch_widens_to_where_the_bodies_part() -> None:
    # The corridor's ramp geometry: a quarter circle of 0.5 m, the zone 0.3 m before the merge.
    m = merge_map(math.pi / 2, 0.5, 0.3, 0.3, 0.45)
    lo, hi = extents(m)
    # 0.3 m before the merge the ramp runs only 9 cm off the main road's centre line: both
    # stretches reach back until a body on one is clear of a body on the other.
    assert lo[0] == pytest.approx(-0.21, abs=0.02)
    assert lo[1] == pytest.approx(-0.17, abs=0.02)
    assert hi == pytest.approx([0.75, 0.75])  # down the shared road the gap rule holds them
    assert_bodies_apart(m, lo, hi)
    # The zone's own stretches let a body waiting before one touch a body inside the other.
    with pytest.raises(pytest.fail.Exception):
        assert_bodies_apart(m, np.zeros(2), hi)


def test_a_merge_zone_that_begins_at_the_merge_point_still_coordinates_both_roads() -> None:
    # Both crossings start where the roads join: on the shared segment at the same place, but
    # they are two roads into the zone, and their cars meet just before it.
    m = merge_map(math.pi / 2, 0.5, 0.0, 0.0, 0.45)
    assert m.conflict[0, 1] and m.conflict[1, 0]
    lo, hi = extents(m)
    assert np.all(lo < -0.4)
    assert_bodies_apart(m, lo, hi)


def test_a_very_shallow_merge_is_sampled_as_far_as_the_bodies_touch() -> None:
    # 5° on a 30 m arc: the ramp is within a body's width of the main road for some 3 m.
    m = merge_map(math.radians(5), 30.0, 0.3, 0.3, 0.45)
    lo, hi = extents(m)
    assert np.all(lo < -1.8)  # beyond the 1.8 m control zone
    assert_bodies_apart(m, lo, hi)


@settings(max_examples=40, deadline=None)
@given(
    alpha=st.floats(math.radians(5), math.radians(100)),
    radius=st.floats(0.4, 3.0),
    d_main=st.floats(0.0, 0.6),
    d_ramp=st.floats(0.0, 0.6),
    extra=st.floats(0.05, 0.8),
)
def test_merges_at_any_angle_keep_bodies_apart(
    alpha: float, radius: float, d_main: float, d_ramp: float, extra: float
) -> None:
    m = merge_map(alpha, radius, d_main, d_ramp, extra)
    lo, hi = extents(m)
    assert np.all(lo <= 0.0) and np.all(hi >= [e.length for e in m.entries])
    assert_bodies_apart(m, lo, hi)
