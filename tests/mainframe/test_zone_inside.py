"""The order of cars in a conflict zone together (mainframe.zone_inside) and the body spans it
judges them with (mainframe.zone_footprint.TouchSpans), on the two-loop map's crossing x1."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cityspec.scenario import load_scenario
from mainframe.fleet_rules import fleet_for
from mainframe.zone_inside import AFTER, BODY
from mainframe.zone_slots import ZoneSlots

TWO_LOOPS = Path(__file__).parents[1] / "cityspec" / "data" / "two_loops.yaml"


@pytest.fixture
def x1() -> tuple[ZoneSlots, int, int]:
    roadmap, rules = fleet_for(load_scenario(TWO_LOOPS))
    zones = ZoneSlots(roadmap, np.array([0, 1]), rules)  # car 0 on loop a, car 1 on loop b
    ea, eb = (
        next(k for k, e in enumerate(roadmap.entries) if e.zone_id == "x1" and e.route == r)
        for r in (0, 1)
    )
    return zones, ea, eb


def test_at_a_square_crossing_a_body_across_the_lane_blocks_the_whole_stretch(x1: tuple) -> None:
    zones, ea, eb = x1
    lo, spans = zones.order.lo, zones.order.spans
    length_a = float(zones.zone_len[ea, 0])
    for rel_b in (0.05, 0.19, 0.33):  # car 1 anywhere across loop a's lane
        got = spans.span(eb, ea, rel_b + lo[eb], rel_b + lo[eb])
        assert got is not None
        assert got[0] - lo[ea] == pytest.approx(0.0, abs=0.011)
        assert got[1] - lo[ea] == pytest.approx(length_a, abs=0.011)
    assert spans.span(eb, ea, -0.3 + lo[eb], -0.2 + lo[eb]) is None  # short of x1: nowhere


def step(
    zones: ZoneSlots, ea: int, eb: int, t: float, rel: tuple[float, float], let: tuple[bool, bool]
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """One step of the zone order with car 0 at ``rel[0]`` in x1 on a, car 1 at ``rel[1]`` on b
    (m from each widened start), ``let`` whether each had been let in; both standing."""
    n_e = len(zones.map.entries)
    inside = np.zeros((n_e, 2), dtype=bool)
    granted = np.zeros((n_e, 2), dtype=bool)
    r = np.full((n_e, 2), np.nan)
    for car, e in ((0, ea), (1, eb)):
        r[e, car] = rel[car]
        inside[e, car] = 0.0 <= rel[car] < zones.zone_len[e, 0]
        granted[e, car] = let[car]
    return zones.order.step(t, inside, granted, r, np.zeros(2))


def test_the_car_that_came_in_later_waits_where_it_stands(x1: tuple) -> None:
    zones, ea, eb = x1
    assert step(zones, ea, eb, 1.0, (0.25, -0.1), (True, False)) is None  # car 0 alone, let in
    # Car 1 comes in without being let in: it waits (its line is the zone's start, behind it)
    # for car 0, which is past the crossing and goes on.
    got = step(zones, ea, eb, 1.02, (0.26, 0.04), (True, False))
    assert got is not None
    lines, rivals, kinds = got
    assert (kinds[eb, 1], rivals[eb, 1], lines[eb, 1]) == (AFTER, 0, pytest.approx(-0.04))
    assert kinds[ea, 0] == 0
    # Car 0 short of the crossing instead: its way runs into car 1's body. It stops short of it
    # (its line: the start of that body's span, behind it here), and car 1, past its own middle
    # of the crossing, goes first.
    zones.order.reset()
    step(zones, ea, eb, 1.0, (0.05, -0.1), (True, False))
    lines, rivals, kinds = step(zones, ea, eb, 1.02, (0.05, 0.25), (True, False))
    assert (kinds[ea, 0], rivals[ea, 0]) == (BODY, 1) and lines[ea, 0] < 0.0
    assert kinds[eb, 1] == 0


def test_two_cars_come_in_unlet_at_once_the_one_farther_in_goes_first(x1: tuple) -> None:
    zones, ea, eb = x1
    got = step(zones, ea, eb, 1.0, (0.25, 0.03), (False, False))
    assert got is not None
    _, rivals, kinds = got
    assert (kinds[eb, 1], rivals[eb, 1]) == (AFTER, 0) and kinds[ea, 0] == 0
