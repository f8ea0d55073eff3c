"""``spread_vehicles``: N CAVs over a scenario's routes, in proportion to their lengths and
evenly spaced along each."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from citysim.freeflow import spread_vehicles
from cityspec.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


def test_a_hundred_cars_over_the_default_city() -> None:
    sc = load_scenario(ROOT / "scenarios" / "udssc.yaml")
    out = spread_vehicles(sc, 100)
    assert [v.id for v in out.vehicles] == list(range(1, 101))
    assert not any(v.human for v in out.vehicles)
    per = Counter(v.route for v in out.vehicles)
    assert set(per) == set(sc.routes) and sum(per.values()) == 100
    total = sum(r.length for r in sc.routes.values())
    for rid, k in per.items():
        assert abs(k - 100 * sc.routes[rid].length / total) <= len(sc.routes)
        s0 = sorted(v.s0 for v in out.vehicles if v.route == rid)
        assert s0[0] == 0.0
        gap = sc.routes[rid].length / k
        assert s0 == pytest.approx([j * gap for j in range(k)], abs=1e-12)
    assert out.routes is sc.routes and out.zones == sc.zones


def test_fewer_cars_than_routes_still_one_per_route_up_to_n() -> None:
    sc = load_scenario(ROOT / "scenarios" / "udssc.yaml")
    out = spread_vehicles(sc, 2)
    assert [v.id for v in out.vehicles] == [1, 2]
    assert [v.s0 for v in out.vehicles] == [0.0, 0.0]
