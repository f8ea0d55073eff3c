"""The SUMO set-up: network geometry, signal programs, priorities, and real runs via libsumo.

These need Eclipse SUMO (the ``sim`` extra, installed by ``make test``); without it they fail
with the install hint, they are never skipped.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from cityspec.errors import UdsscError
from cityspec.profiles import load_profiles
from cityspec.scenario import load_scenario, parse_scenario
from planner.metrics import count_stops, figures, loop_time
from planner.network import build_network
from planner.run import plan
from planner.sumo_net import build_sumo_network, connections, signal_phases, sumo_home
from planner.sumo_sim import simulate

pytestmark = pytest.mark.sumo
DATA = Path(__file__).parent / "data"
TWO = load_scenario(DATA / "two_loops.yaml")
MERGE = load_scenario(DATA / "merge.yaml")
DEFAULT = load_scenario(Path(__file__).parents[2] / "scenarios" / "udssc.yaml")


def _net_xml(sc, mode: str, tmp_path: Path) -> ET.Element:  # type: ignore[no-untyped-def]
    path = build_sumo_network(sc, build_network(sc), mode, tmp_path)
    return ET.parse(path).getroot()


def test_sumo_is_installed() -> None:
    home = sumo_home()
    assert (home / "bin" / "sumo").exists() and (home / "bin" / "netconvert").exists()
    import libsumo

    assert libsumo.isLibsumo()


def test_missing_sumo_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SUMO_HOME", "/nonexistent")
    monkeypatch.setitem(sys.modules, "sumo", None)
    with pytest.raises(UdsscError, match=r"pip install 'udssc\[sim\]'"):
        sumo_home()


@pytest.mark.parametrize("sc", [TWO, MERGE, DEFAULT], ids=["two_loops", "merge", "default"])
def test_route_lengths_match_the_map(sc, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    net = build_network(sc)
    root = _net_xml(sc, "baseline", tmp_path)
    lane_len = {
        e.get("id"): float(e.find("lane").get("length"))  # type: ignore[union-attr]
        for e in root.iter("edge")
        if e.get("function") != "internal"
    }
    for rid, r in net.routes.items():
        want = sc.routes[rid].length * sc.scale
        sumo_len = sum(lane_len[e] for e in r.edges)
        assert sumo_len == pytest.approx(want, rel=5e-3)
        assert sumo_len == pytest.approx(want, abs=0.05)  # exact, up to SUMO's 2 decimals
        shape_len = 0.0
        for eid in r.edges:
            pts = np.asarray(net.edges[eid].shape)
            shape_len += float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))
        assert shape_len == pytest.approx(want, rel=5e-3)  # sampled arcs, drawn shape


def test_crossings_become_nodes() -> None:
    net = build_network(TWO)
    crossing = [n for n in net.nodes.values() if n.crossing]
    assert sorted((round(n.x, 6), round(n.y, 6)) for n in crossing) == [(37.5, 62.5), (62.5, 37.5)]
    assert {n.zone for n in crossing} == {"x1", "x2"}


def test_static_signal_from_the_scenario(tmp_path: Path) -> None:
    root = _net_xml(TWO, "baseline", tmp_path)
    (tl,) = list(root.iter("tlLogic"))
    assert tl.get("type") == "static"
    phases = [(float(p.get("duration")), p.get("state")) for p in tl.iter("phase")]  # type: ignore[arg-type]
    assert sum(d for d, _ in phases) == pytest.approx(20.0)  # cycle_s
    net = build_network(TWO)
    links = [c for c in connections(net) if net.edges[c.from_edge].to_node == tl.get("id")]
    idx = {c.routes[0]: i for i, c in enumerate(links)}
    # a: green [0, 9) with 3 s amber; b: green [10, 19)
    assert signal_phases(TWO.zones[0].signal, links) == phases  # type: ignore[arg-type]
    t = 0.0
    for dur, state in phases:
        mid = t + dur / 2
        assert state[idx["a"]] == ("G" if mid < 6 else "y" if mid < 9 else "r")
        assert state[idx["b"]] == ("G" if 10 < mid < 16 else "y" if 16 < mid < 19 else "r")
        t += dur
    junction = next(j for j in root.iter("junction") if j.get("id") == tl.get("id"))
    assert junction.get("type") == "traffic_light"


def test_several_green_windows_in_the_static_program(tmp_path: Path) -> None:
    tree = yaml.safe_load((DATA / "two_loops.yaml").read_text())
    # cycle 20 s; a green twice, b twice, one of b's windows wrapping through the cycle end
    green = {"a": [[1, 7], [10, 14]], "b": [[15, 0], [7, 10]]}
    tree["conflict_zones"][0]["signal"]["green"] = green
    sc = parse_scenario(tree, "<two windows>")
    sig = sc.zones[0].signal
    assert sig is not None
    root = _net_xml(sc, "baseline", tmp_path)
    (tl,) = list(root.iter("tlLogic"))
    phases = [(float(p.get("duration")), p.get("state")) for p in tl.iter("phase")]  # type: ignore[arg-type]
    assert sum(d for d, _ in phases) == pytest.approx(20.0)
    net = build_network(sc)
    links = [c for c in connections(net) if net.edges[c.from_edge].to_node == tl.get("id")]
    idx = {c.routes[0]: i for i, c in enumerate(links)}
    # amber: the last min(3 s, a third) of each window
    want = {"a": [(1, 5, 7), (10, 12.6667, 14)], "b": [(15, 18, 20), (7, 9, 10)]}
    t = 0.0
    for dur, state in phases:
        mid = t + dur / 2
        for rid, wins in want.items():
            ch = "r"
            for a, y, b in wins:
                ch = "G" if a < mid < y else "y" if y < mid < b else ch
            assert state[idx[rid]] == ch, (rid, mid, state)
            assert (ch != "r") == sig.is_green(rid, mid)
        t += dur


def test_merge_priorities_and_optimal_junctions(tmp_path: Path) -> None:
    base = _net_xml(MERGE, "baseline", tmp_path / "b")
    net = build_network(MERGE)
    (merge,) = [n for n in net.nodes.values() if n.zone == "m1"]
    j = next(x for x in base.iter("junction") if x.get("id") == merge.id)
    assert j.get("type") == "priority"
    states = {
        (c.get("from"), c.get("to")): c.get("state")
        for c in base.iter("connection")
        if c.get("from") in {e.id for e in net.in_edges(merge.id)}
    }
    a_in = net.routes["a"].edges[0]
    b_in = net.routes["b"].edges[0]
    out = net.routes["a"].edges[1]
    assert states[(a_in, out)] == "M" and states[(b_in, out)] == "m"  # b yields to a
    opt = _net_xml(MERGE, "optimal", tmp_path / "o")
    j = next(x for x in opt.iter("junction") if x.get("id") == merge.id)
    assert j.get("type") == "unregulated"
    assert not list(_net_xml(TWO, "optimal", tmp_path / "t").iter("tlLogic"))


def test_metric_helpers() -> None:
    assert loop_time(np.array([0.0, 1.0, 2.0]), np.array([0.0, 4.0, 8.0]), 6.0) == 1.5
    assert loop_time(np.array([0.0, 1.0]), np.array([0.0, 4.0]), 6.0) is None
    v = np.array([0.0, 0.5, 2.0, 0.05, 0.0, 0.5, 3.0, 0.0])
    assert count_stops(v) == 2  # the start from rest is not a stop
    assert count_stops(v, np.array([False] * 4 + [True] * 4)) == 1


def test_baseline_stops_at_the_red_light_optimal_does_not() -> None:
    base = simulate(TWO, "baseline", duration=60.0, seed=1)
    opt = simulate(TWO, "optimal", duration=60.0, seed=1)
    fb = {vid: figures(base, lg, TWO.limits) for vid, lg in base.logs.items()}
    fo = {vid: figures(opt, lg, TWO.limits) for vid, lg in opt.logs.items()}
    assert sum(f.stops for f in fb.values()) >= 2
    assert all(f.stops_in_control_zones == 0 for f in fo.values())
    assert all(f.control_zone_violations == 0 for f in fo.values())
    assert opt.collisions == []
    for vid in (1, 3):  # the ego vehicles loop faster
        assert fo[vid].loop_time_s is not None and fb[vid].loop_time_s is not None
        assert fo[vid].loop_time_s < fb[vid].loop_time_s - 5.0
    # every vehicle went through the coordinators, in FIFO order with unique identities
    for zid, infos in opt.info_sets.items():
        assert [y.index for y in infos] == list(range(1, len(infos) + 1)), zid
        assert all(np.diff([y.t0 for y in infos]) >= 0)
        assert all(y.case == "unconstrained" or y.violations == () for y in infos)
    # crossing vehicles enter the zone at least g/v_z apart: S = 5 m is shorter than car
    # length + width (7.5 m), so g = 2 * 7.5 - 5 = 10 m
    S = 10.0
    for infos in opt.info_sets.values():
        for a, b in itertools.pairwise(infos):
            if a.lane != b.lane and b.t0 < a.t_m:
                assert b.t_m - a.t_m >= S / 7.0 - 1e-9
    assert base.dt == 0.1 and len(base.t) == 600


def test_merge_optimal_tracks_profiles_exactly() -> None:
    res = simulate(MERGE, "optimal", duration=40.0, seed=0)
    assert res.collisions == []
    assert res.sumo_collisions == 0
    assert res.min_gap > 0
    infos = res.info_sets["m1"]
    assert len(infos) >= 4
    # the second queued vehicle conflicts with the first: C_i holds it
    assert infos[1].conflicting == (infos[0].vehicle,)
    # inside the control zone SUMO followed the closed-form profile
    y = infos[1]
    lg = res.logs[y.vehicle]
    t = res.t
    k0 = int(np.searchsorted(t, y.t0)) + 2
    k1 = int(np.searchsorted(t, y.t_m)) - 1
    from cityspec.coordination.optimal import solve

    bounds_plan = solve(y.v0, 1.2 * 25 - y.p0, y.t_m - y.t0, 7.0, _bounds(MERGE))
    want = bounds_plan.v(t[k0:k1] - y.t0)
    assert np.max(np.abs(np.asarray(lg.v[k0:k1]) - want)) < 0.05


def _bounds(sc):  # type: ignore[no-untyped-def]
    from cityspec.coordination.optimal import Bounds

    lim = sc.limits
    return Bounds(lim.v_min, lim.v_max, lim.u_min, lim.u_max, lim.gamma, lim.h)


def test_plan_writes_profiles_summary_figure(tmp_path: Path) -> None:
    s = plan(MERGE, "optimal", tmp_path, duration=30.0, seed=3)
    got = load_profiles(tmp_path)
    assert sorted(got) == [1, 2, 3, 4]
    summ = json.loads((tmp_path / "summary.json").read_text())
    assert summ == s
    assert [v["id"] for v in summ["vehicles"]] == [1, 2, 3, 4]
    v1 = summ["vehicles"][0]
    assert set(v1) >= {"id", "route", "ego", "loop_time_s", "stops", "energy",
                       "constraint_activations"}  # fmt: skip
    assert summ["collisions"] == 0 and summ["min_gap_m"] > 0
    # testbed scale: speeds / 25, s0 from the scenario, times unchanged
    p3 = got[3]
    assert p3.s0 == pytest.approx(3.2)
    assert p3.v.max() <= 8.33 / 25 + 1e-6
    assert p3.t[-1] == pytest.approx(30.0)
    assert (tmp_path / "speeds.png").stat().st_size > 10_000
    info = json.loads((tmp_path / "info_sets.json").read_text())
    assert {"vehicle", "i", "L", "C", "t_m", "p0", "v0"} <= set(info["m1"][0])
    assert math.isfinite(v1["energy"]) and v1["energy"] >= 0


def test_route_locate_wraps_into_the_first_edge() -> None:
    from planner.network import RouteEdges

    r = RouteEdges("w", ("e13", "e7", "e0"), (-153.0, 50.0, 70.0), 300.0)  # e0 ends at 147
    assert r.locate(10.0) == (0, pytest.approx(163.0))
    assert r.locate(60.0) == (1, pytest.approx(10.0))
    assert r.locate(100.0) == (2, pytest.approx(30.0))
    assert r.locate(200.0) == (0, pytest.approx(53.0))  # past e0: back on e13
    assert r.locate(-10.0) == (0, pytest.approx(143.0))


def test_default_roundabout_ring_has_priority(tmp_path: Path) -> None:
    net = build_network(DEFAULT)
    root = _net_xml(DEFAULT, "baseline", tmp_path)
    prio = {e.get("id"): int(e.get("priority")) for e in root.iter("edge")}  # type: ignore[arg-type]
    ring_nodes = {n.id for n in net.nodes.values() if n.zone == "roundabout"}
    assert len(ring_nodes) == 3
    for nid in ring_nodes:
        for e in net.in_edges(nid):
            on_ring = e.from_node in ring_nodes
            assert prio[e.id] == (3 if on_ring else 1), e.id


def test_default_scenario_goals() -> None:
    from cityspec.violations import counts
    from planner.run import violations

    """The optimal run of the default scenario: no collision, no stop and no limit violation
    inside control zones, every plan feasible, loops completed, less time than the baseline."""
    base = simulate(DEFAULT, "baseline", duration=160.0)
    opt = simulate(DEFAULT, "optimal", duration=160.0)
    assert opt.collisions == [] and opt.sumo_collisions == 0
    assert opt.min_gap > 0
    fb = {v: figures(base, lg, DEFAULT.limits) for v, lg in base.logs.items()}
    fo = {v: figures(opt, lg, DEFAULT.limits) for v, lg in opt.logs.items()}
    assert all(f.stops_in_control_zones == 0 for f in fo.values())
    assert all(f.control_zone_violations == 0 for f in fo.values())
    assert all(y.violations == () for ys in opt.info_sets.values() for y in ys)
    assert sum(len(ys) for ys in opt.info_sets.values()) > 60
    # every limit of every kind, on the run's tracks: none broken (the baseline breaks many)
    assert set(counts(violations(DEFAULT, opt)).values()) == {0}
    base_counts = counts(violations(DEFAULT, base))
    assert base_counts["v_min"] > 0 and base_counts["fifo"] > 0
    egos = [v.id for v in DEFAULT.vehicles if v.ego]
    assert all(fo[v].loop_time_s is not None for v in egos)
    b = sum(fb[v].loop_time_s or 160.0 for v in egos)
    o = sum(fo[v].loop_time_s for v in egos)  # type: ignore[misc]
    assert o < 0.85 * b


def test_start_inside_a_conflict_zone_is_reported() -> None:
    import dataclasses

    import yaml

    from cityspec.scenario import parse_scenario

    tree = yaml.safe_load((DATA / "merge.yaml").read_text())
    sc = parse_scenario(tree, "inside.yaml")
    # the scenario check refuses such a start; a scenario built in code may still have one
    inside = dataclasses.replace(sc.vehicles[0], s0=6.141592653589793 + 0.1)  # in merge m1
    sc = dataclasses.replace(sc, vehicles=(inside, *sc.vehicles[1:]))
    res = simulate(sc, "optimal", duration=5.0)
    acts = res.logs[1].activations
    assert acts and acts[0]["case"] == "uncoordinated_pass" and acts[0]["zone"] == "m1"


def test_loading_sumo_prints_nothing() -> None:
    # libsumo warns on stdout at import when pyarrow is not the Arrow it was built against;
    # every `udssc plan` would show that warning to the user.
    import subprocess

    out = subprocess.run(
        [sys.executable, "-c", "import libsumo, pyarrow.parquet"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert (out.stdout, out.stderr) == ("", "")
