"""The default city scenarios/udssc.yaml meets every constraint the docs give for it."""

from __future__ import annotations

import functools
import importlib.util
import itertools
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cityspec.scenario import ConflictZone, Scenario, load_scenario
from cityspec.track import Arc, Route

ROOT = Path(__file__).resolve().parents[2]
DEFAULT = ROOT / "scenarios" / "udssc.yaml"
EGO = {8: "north", 18: "north", 12: "east", 14: "east", 4: "south", 13: "south"}
EGO |= {2: "west", 5: "west", 17: "west"}
NEAR_M = 0.15  # m, two route points closer than this could touch (cars are 0.10 m wide)
DIVERGE_M = 0.6  # m, after a diverge the two roads take this long to separate
STEP_M = 0.005  # m, sampling step for the crossing check


@pytest.fixture(scope="module")
def sc() -> Scenario:
    return load_scenario(DEFAULT)


def in_zone(route: Route, s: np.ndarray, start: float, length: float) -> np.ndarray:
    return np.mod(s - start, route.length) < length


def shared_ids(sc: Scenario, a: str, b: str) -> set[str]:
    return {g.id for g in sc.routes[a].segments} & {g.id for g in sc.routes[b].segments}


def junctions(sc: Scenario, a: str, b: str) -> tuple[list[tuple[float, float]], list[tuple]]:
    """(merges, diverges) of routes a and b as (s on a, s on b): where a shared run of segments
    starts (the segments before differ) and where it ends (the segments after differ)."""
    ra, rb = sc.routes[a], sc.routes[b]
    ia = {g.id: i for i, g in enumerate(ra.segments)}
    ib = {g.id: i for i, g in enumerate(rb.segments)}
    merges, diverges = [], []
    for sid in shared_ids(sc, a, b):
        i, j = ia[sid], ib[sid]
        na, nb = len(ra.segments), len(rb.segments)
        if ra.segments[i - 1].id != rb.segments[j - 1].id:
            merges.append((ra.offsets[i], rb.offsets[j]))
        if ra.segments[(i + 1) % na].id != rb.segments[(j + 1) % nb].id:
            diverges.append((ra.offsets[i + 1] % ra.length, rb.offsets[j + 1] % rb.length))
    return merges, diverges


def test_floor_scale_and_limits(sc: Scenario) -> None:
    assert sc.floor == (6.1, 6.1)
    assert sc.scale == 25.0
    lim = sc.limits
    assert (lim.v_min, lim.v_max, lim.u_min, lim.u_max) == (2.0, 8.33, -3.0, 3.0)
    assert (lim.v_z, lim.v_urban) == (7.0, 7.0)
    assert lim.gamma >= 5.0 + 1.0  # a 5 m car plus a gap
    assert 0.5 <= lim.h <= 2.0
    for route in sc.routes.values():
        x, y = route.position(np.arange(0.0, route.length, 0.01))
        assert x.min() >= 0.0 and y.min() >= 0.0
        assert x.max() <= 6.1 and y.max() <= 6.1


def test_four_loops_of_10_to_16_m(sc: Scenario) -> None:
    assert set(sc.routes) == {"north", "east", "south", "west"}
    for route in sc.routes.values():
        assert route.closed
        assert 10.0 <= route.length <= 16.0, route


def test_every_route_is_g1_continuous(sc: Scenario) -> None:
    for route in sc.routes.values():
        assert route.g1_errors() == []
        segs = route.segments
        for a, b in zip(segs, segs[1:] + segs[:1], strict=True):
            assert math.dist(a.end_point, b.start_point) < 1e-6
            d = math.remainder(b.start_heading - a.end_heading, 2 * math.pi)
            assert abs(d) < 1e-6


def test_no_arc_tighter_than_0_3_m(sc: Scenario) -> None:
    arcs = [g for g in sc.segments.values() if isinstance(g, Arc)]
    assert arcs
    assert min(a.radius for a in arcs) >= 0.3
    assert sc.vehicle.min_radius == pytest.approx(0.11 / math.tan(math.radians(25)))
    assert sc.vehicle.min_radius < 0.3


def test_five_zones_by_type_with_1_8_m_control_zones(sc: Scenario) -> None:
    types = sorted(z.type for z in sc.zones)
    assert types == ["intersection", "merge", "merge", "merge", "roundabout"]
    for z in sc.zones:
        assert z.control_length == pytest.approx(45.0 / 25.0)
        assert len(z.crossings) >= 2
        for c in z.crossings:
            assert c.control_length == pytest.approx(1.8)
            assert 0.3 <= c.length <= 1.0
    (inter,) = (z for z in sc.zones if z.type == "intersection")
    assert inter.signal is not None
    assert set(inter.signal.green) == {c.route for c in inter.crossings}
    windows = sorted(w for ws in inter.signal.green.values() for w in ws)
    assert len(windows) == 2 and windows[0][1] <= windows[1][0]  # phases never overlap


def test_control_zones_do_not_overlap_other_zones(sc: Scenario) -> None:
    for rid, route in sc.routes.items():
        zs = sc.zones_on(rid)
        for (_, c1), (_, c2) in itertools.combinations(zs, 2):
            for first, second in ((c1, c2), (c2, c1)):
                room = (second.s - (first.s + first.length)) % route.length
                assert room >= second.control_length - 1e-9, (rid, first, second)


def test_vehicles_ids_ego_and_routes(sc: Scenario) -> None:
    ids = sorted(v.id for v in sc.vehicles)
    assert ids == list(range(1, 20))
    ego = {v.id: v.route for v in sc.vehicles if v.ego}
    assert ego == EGO


def test_vehicles_spaced_by_gamma_and_outside_zones(sc: Scenario) -> None:
    gap = sc.limits.gamma / sc.scale
    pos = {v.id: sc.routes[v.route].pose_at(v.s0)[:2] for v in sc.vehicles}
    for a, b in itertools.combinations(pos, 2):
        assert math.dist(pos[a], pos[b]) >= gap, (a, b)
    for v in sc.vehicles:
        route = sc.routes[v.route]
        s = np.array([v.s0])
        for _, c in sc.zones_on(v.route):
            assert not in_zone(route, s, c.s - c.control_length, c.control_length + c.length)[0]


def test_south_light_others_cross_zones(sc: Scenario) -> None:
    count = {r: sum(v.route == r for v in sc.vehicles) for r in sc.routes}
    density = {r: count[r] / sc.routes[r].length for r in sc.routes}
    assert count["south"] <= 3
    assert count["south"] == min(count.values())
    assert density["south"] == min(density.values())
    south_zones = sc.zones_on("south")
    assert len(south_zones) <= 1
    for z, _ in south_zones:
        # The one zone it touches is a merge of two routes, and the least used zone.
        assert z.type == "merge" and len(z.crossings) == 2
        use = {y.id: sum(count[c.route] for c in y.crossings) for y in sc.zones}
        assert use[z.id] == min(use.values())
    for rid in ("north", "east", "west"):
        assert len(sc.zones_on(rid)) >= 2, rid


def test_intersection_roads_truly_cross(sc: Scenario) -> None:
    (inter,) = (z for z in sc.zones if z.type == "intersection")
    poses = [sc.routes[c.route].pose_at(c.s + c.length / 2) for c in inter.crossings]
    (xa, ya, ha), (xb, yb, hb) = poses
    assert math.hypot(xa - xb, ya - yb) < 2e-6  # s is written to 1e-6 m
    assert abs(math.sin(ha - hb)) > 0.99  # at right angles, not tangent
    # Each road crosses on its own segment, not on one they share.
    ra, rb = (sc.routes[c.route] for c in inter.crossings)
    ga = ra.segments[ra.locate(inter.crossings[0].s + inter.crossings[0].length / 2)[0]]
    gb = rb.segments[rb.locate(inter.crossings[1].s + inter.crossings[1].length / 2)[0]]
    assert ga.id != gb.id
    assert ga.id not in shared_ids(sc, ra.id, rb.id)


def _zone_pairs(z: ConflictZone) -> list[tuple[str, str]]:
    return list(itertools.combinations([c.route for c in z.crossings], 2))


def test_merges_are_real_merges_and_diverges_are_not_zones(sc: Scenario) -> None:
    for z in (z for z in sc.zones if z.type == "merge"):
        for a, b in _zone_pairs(z):
            merges, diverges = junctions(sc, a, b)
            assert merges and diverges, (z.id, a, b)
            ca, cb = z.crossing(a), z.crossing(b)
            assert ca is not None and cb is not None
            ra, rb = sc.routes[a], sc.routes[b]
            inside = [
                (sa, sb)
                for sa, sb in merges
                if in_zone(ra, np.array([sa]), ca.s, ca.length)[0]
                and in_zone(rb, np.array([sb]), cb.s, cb.length)[0]
            ]
            assert len(inside) == 1, z.id  # the zone holds exactly one join ...
            for sa, sb in diverges:  # ... and no split
                assert not in_zone(ra, np.array([sa]), ca.s, ca.length)[0]
                assert not in_zone(rb, np.array([sb]), cb.s, cb.length)[0]
            # The join is tangential: same point, same heading on both routes.
            sa, sb = inside[0]
            pa, pb = ra.pose_at(sa), rb.pose_at(sb)
            assert math.dist(pa[:2], pb[:2]) < 1e-9
            assert abs(math.remainder(pa[2] - pb[2], 2 * math.pi)) < 1e-9


def test_roundabout_is_a_closed_ring_shared_by_its_routes(sc: Scenario) -> None:
    (rb,) = (z for z in sc.zones if z.type == "roundabout")
    routes = [c.route for c in rb.crossings]
    by_circle: dict[tuple[float, float, float], list[Arc]] = {}
    for g in sc.segments.values():
        if isinstance(g, Arc):
            key = (round(g.center[0], 6), round(g.center[1], 6), round(g.radius, 6))
            by_circle.setdefault(key, []).append(g)
    rings = [
        arcs
        for arcs in by_circle.values()
        if math.isclose(sum(abs(a.sweep) for a in arcs), 2 * math.pi, abs_tol=1e-9)
    ]
    assert len(rings) == 1
    ring = {a.id for a in rings[0]}
    assert all(a.sweep > 0 for a in rings[0])  # one way round, counter-clockwise
    for rid in routes:
        route = sc.routes[rid]
        c = rb.crossing(rid)
        assert c is not None
        on_ring = [i for i, g in enumerate(route.segments) if g.id in ring]
        assert on_ring, rid
        # Where the flows meet on the ring (segments shared with another route), the zone holds.
        for i in on_ring:
            g = route.segments[i]
            if any(g.id in shared_ids(sc, rid, o) for o in routes if o != rid):
                s = np.array([route.offsets[i] + 1e-6, route.offsets[i + 1] - 1e-6])
                assert in_zone(route, s, c.s, c.length).all(), (rid, g.id)
        # Entered from and left to a segment off the ring (G1 makes both tangential).
        assert route.segments[on_ring[0] - 1].id not in ring
        assert route.segments[(on_ring[-1] + 1) % len(route.segments)].id not in ring
    for a, b in itertools.combinations(routes, 2):
        assert shared_ids(sc, a, b) & ring


@functools.lru_cache(maxsize=8)
def _samples(route: Route) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(s, x, y, segment id) every STEP_M along a route."""
    s = np.arange(0.0, route.length, STEP_M)
    x, y = route.position(s)
    seg = np.searchsorted(np.asarray(route.offsets), s, side="right") - 1
    ids = np.array([g.id for g in route.segments])[seg]
    return s, x, y, ids


def undeclared_contacts(sc: Scenario) -> tuple[list[tuple[str, float, str, float]], int]:
    """Pairs of route points closer than NEAR_M where some point is neither in a zone both
    routes declare, nor on a segment both share, nor just after a point where they split; and
    how many close pairs were looked at."""
    samples = {rid: _samples(route) for rid, route in sc.routes.items()}
    bad: list[tuple[str, float, str, float]] = []
    checked = 0
    for a, b in itertools.combinations(sorted(sc.routes), 2):
        sa, xa, ya, ida = samples[a]
        sb, xb, yb, idb = samples[b]
        d = np.hypot(xa[:, None] - xb[None, :], ya[:, None] - yb[None, :])
        ia, ib = np.nonzero(d < NEAR_M)
        if ia.size == 0:
            continue
        pa, pb = sa[ia], sb[ib]
        both = shared_ids(sc, a, b)
        ok_a = np.isin(ida[ia], list(both))  # on road the two routes share
        ok_b = np.isin(idb[ib], list(both))
        for z in sc.zones:
            ca, cb = z.crossing(a), z.crossing(b)
            if ca and cb:  # in a zone both routes declare
                ok_a |= in_zone(sc.routes[a], pa, ca.s, ca.length)
                ok_b |= in_zone(sc.routes[b], pb, cb.s, cb.length)
        _, diverges = junctions(sc, a, b)
        for da, db in diverges:  # just after the two roads split
            ok_a |= np.mod(pa - da, sc.routes[a].length) < DIVERGE_M
            ok_b |= np.mod(pb - db, sc.routes[b].length) < DIVERGE_M
        ok = ok_a & ok_b
        bad += [(a, float(u), b, float(v)) for u, v in zip(pa[~ok], pb[~ok], strict=True)]
        checked += ia.size
    return bad, checked


def test_no_undeclared_crossings(sc: Scenario) -> None:
    bad, checked = undeclared_contacts(sc)
    assert not bad, bad[:5]
    assert checked > 1000  # the routes do meet: merges, the crossing, the ring


@pytest.mark.parametrize("drop", ["intersection", "roundabout", "merge_ne"])
def test_crossing_check_finds_a_missing_zone(sc: Scenario, drop: str) -> None:
    (gone,) = (z for z in sc.zones if z.id == drop)
    bad, _ = undeclared_contacts(replace(sc, zones=tuple(z for z in sc.zones if z.id != drop)))
    assert bad
    routes = {c.route for c in gone.crossings}
    for a, sa, b, sb in bad:  # every contact it reports is at the missing zone
        assert {a, b} == routes
        ca, cb = gone.crossing(a), gone.crossing(b)
        assert ca is not None and cb is not None
        near_a = np.mod(sa - ca.s + 0.2, sc.routes[a].length) < ca.length + 0.6
        near_b = np.mod(sb - cb.s + 0.2, sc.routes[b].length) < cb.length + 0.6
        assert near_a and near_b


def test_south_meets_no_one_outside_its_merge(sc: Scenario) -> None:
    others = {r for r in sc.routes if r != "south"}
    touching = {r for r in others if shared_ids(sc, "south", r)}
    assert touching == {c.route for z, _ in sc.zones_on("south") for c in z.crossings} - {"south"}


def test_generator_reproduces_the_committed_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    spec = importlib.util.spec_from_file_location("gen", ROOT / "tools" / "make_udssc_scenario.py")
    assert spec and spec.loader
    gen = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "gen", gen)  # dataclasses look their module up
    spec.loader.exec_module(gen)
    out = tmp_path / "udssc.yaml"
    assert gen.main(["-o", str(out)]) == 0
    assert out.read_text() == DEFAULT.read_text()


def test_readme_table_matches_the_scenario(sc: Scenario) -> None:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Default city", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] in sc.routes:
            rows[cells[0]] = cells
    assert set(rows) == set(sc.routes)
    for rid, cells in rows.items():
        assert cells[1] == f"{sc.routes[rid].length:.3f}"
        assert cells[2].split(" (")[0] == ", ".join(z.id for z, _ in sc.zones_on(rid))
        ego = sorted(v.id for v in sc.vehicles if v.route == rid and v.ego)
        n = sum(v.route == rid for v in sc.vehicles)
        assert cells[3] == f"{n} ({', '.join(map(str, ego))})"
