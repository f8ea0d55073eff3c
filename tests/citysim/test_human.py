"""Human-driven cars: the scenario key, the IDM driver, and the lock step on the merge fixture with
two human drivers: never sent a trajectory, kept clear of by the supervisor, no collision."""

from __future__ import annotations

import itertools
import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from citysim.freeflow import free_flow_profiles
from citysim.human import DriverModel, Traffic, draw_driver, idm_accel
from citysim.lockstep import STEP, TICKS_PER_CONTROL, SimOptions, run_lockstep
from citysim.summary import build_summary, collision_kind
from citysim.sweep import with_drivers
from citysim.sweep_spec import load_sweep
from cityspec.errors import UdsscError
from cityspec.scenario import Scenario, load_scenario, parse_scenario

MERGE = Path(__file__).parents[1] / "planner" / "data" / "merge.yaml"
TWO_LOOPS = Path(__file__).parents[1] / "cityspec" / "data" / "two_loops.yaml"


def human_merge(tmp: Path, ids: tuple[int, ...]) -> Path:
    lines = []
    for line in MERGE.read_text().splitlines():
        for vid in ids:
            if line.startswith(f"  - {{id: {vid}, "):
                line = line[:-1] + ", driver: human}"
        lines.append(line)
    f = tmp / "merge_human.yaml"
    f.write_text("\n".join(lines) + "\n")
    return f


def test_the_driver_key(tmp_path: Path) -> None:
    sc = load_scenario(human_merge(tmp_path, (1, 3)))
    assert [v.driver for v in sc.vehicles] == ["human", "cav", "human", "cav"]
    assert [v.human for v in sc.vehicles] == [True, False, True, False]
    bad = tmp_path / "bad.yaml"
    bad.write_text(MERGE.read_text().replace("s0: 1.0}", "s0: 1.0, driver: robot}", 1))
    with pytest.raises(UdsscError) as err:
        load_scenario(bad)
    assert "vehicles[1].driver" in str(err.value) and "robot" in str(err.value)


def test_idm_published_form() -> None:
    sc = load_scenario(MERGE)
    d = draw_driver(DriverModel(spread=0.0), sc, random.Random(0))
    k = sc.scale
    assert d.a_max == pytest.approx(0.73 / k) and d.b_comf == pytest.approx(1.67 / k)
    assert d.time_gap == 1.6 and d.jam_gap == pytest.approx(2.0 / k)
    assert d.v0 == pytest.approx(sc.limits.v_urban / k)
    assert idm_accel(d, 0.0, float("inf"), 0.0) == pytest.approx(d.a_max)  # free road, at rest
    assert idm_accel(d, d.v0, float("inf"), 0.0) == pytest.approx(0.0)  # at desired speed
    assert idm_accel(d, 0.0, d.jam_gap, 0.0) == pytest.approx(0.0)  # standing at the jam gap
    # at the desired gap s* behind a car at the same speed: a·(1 − (v/v0)^4 − 1)
    v = 0.5 * d.v0
    s_star = d.jam_gap + v * d.time_gap
    assert idm_accel(d, v, s_star, v) == pytest.approx(-d.a_max * 0.5**4)
    assert idm_accel(d, d.v0, 1e-3, 0.0) == -d.b_max  # capped


def test_drivers_vary_by_seed_within_the_spread() -> None:
    sc = load_scenario(MERGE)
    m = DriverModel()
    a = [draw_driver(m, sc, random.Random(f"driver:0:{i}")) for i in range(20)]
    again = [draw_driver(m, sc, random.Random(f"driver:0:{i}")) for i in range(20)]
    assert a == again and len({x.time_gap for x in a}) == 20
    assert all(1.6 * 0.8 <= x.time_gap <= 1.6 * 1.2 for x in a)
    assert all(0.9 <= x.v0 * sc.scale / sc.limits.v_urban <= 1.1 for x in a)


def test_a_minor_road_driver_stops_where_its_body_clears_the_merge() -> None:
    sc = load_scenario(MERGE)
    tr = Traffic(sc, [v.route for v in sc.vehicles], {}, DriverModel())
    assert tr.minor == [False, True] and tr.rivals == [[1], [0]]
    # the arcs into the merge converge: stopping 2 cm before the zone would touch the other road
    assert tr.clear[1] > 0.3


def test_drivers_see_every_green_window_of_their_route() -> None:
    tree = yaml.safe_load((TWO_LOOPS).read_text())
    tree["conflict_zones"][0]["signal"]["green"] = {"a": [[18, 3], [8, 12]], "b": [[4, 7]]}
    sc = parse_scenario(tree, "<two windows>")
    tr = Traffic(sc, [v.route for v in sc.vehicles], {}, DriverModel())
    at = {(sc.zones[tr.map.entries[p].zone].id, tr.map.route_ids[tr.map.entries[p].route]): p
          for p in range(len(tr.map.entries))}  # fmt: skip
    ta, tb = at[("x1", "a")], at[("x1", "b")]
    times = (19.0, 22.0, 24.5, 9.0, 13.0, 5.0, 45.0)  # cycle 20 s
    assert [tr.green(ta, t) for t in times] == [True, True, False, True, False, False, False]
    assert [tr.green(tb, t) for t in times] == [False, False, True, False, False, True, True]
    assert tr.green(at[("x2", "a")], 13.0) and tr.green(ta, None)  # x2 has no signal; standing
    del tree["conflict_zones"][0]["signal"]["green"]["b"]  # b has no window: always red
    tr = Traffic(parse_scenario(tree, "<no window>"), [v.route for v in sc.vehicles], {},
                 DriverModel())  # fmt: skip
    assert not any(tr.green(tb, t) for t in np.arange(0.0, 20.0, 0.5))


@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    sc = load_scenario(human_merge(tmp_path_factory.mktemp("h"), (1, 3)))
    opt = SimOptions(duration=20.0, seed=0)
    result = run_lockstep(sc, free_flow_profiles(sc, 25.0), opt)
    return {"sc": sc, "result": result, "summary": build_summary(result)}


def test_human_cars_are_never_commanded(mixed: dict[str, Any]) -> None:
    result, opt = mixed["result"], mixed["result"].options
    n_steps = round((0.1 + opt.arm_s + opt.duration + opt.tail_s) / STEP)
    ticks = len(range(0, n_steps + 1, TICKS_PER_CONTROL))
    assert result.counters["downlink_sent"] == 2 * ticks  # the two CAVs only
    by_id = {tr.vehicle_id: tr for tr in result.traces}
    assert by_id[1].lateral == [] and by_id[3].lateral == []  # no client ran them
    assert len(by_id[2].lateral) > 300
    sup = result.supervision
    assert sup["vehicles"]["1"]["interventions"] == 0 and sup["vehicles"]["3"]["replans"] == 0
    assert not [e for e in sup["events"] if e["vehicle_id"] in (1, 3)]


def test_mixed_traffic_without_collision(mixed: dict[str, Any]) -> None:
    s = mixed["summary"]
    assert s["collisions"] == [] and s["human_collisions"] == []
    assert s["min_separation_m"] > 0.2
    drivers = {v["id"]: v["driver"] for v in s["vehicles"]}
    assert drivers == {1: "human", 2: "cav", 3: "human", 4: "cav"}
    by_id = {tr.vehicle_id: tr for tr in mixed["result"].traces}
    # the main-road driver: from rest to about its desired speed, over 3 m in 20 s, and it
    # brakes when the experiment stops
    t, v = np.array(by_id[1].t), np.array(by_id[1].v)
    run = (t >= 0.0) & (t <= 20.0)
    assert np.trapezoid(v[run], t[run]) > 3.0 and v.max() > 0.2
    assert v[0] == 0.0 and v[-1] < v[np.searchsorted(t, 20.0)] - 0.1
    # the minor-road driver waits for CAV 2 on the main road, standing where its body is clear
    # of the other arm of the merge (the IDM stands its jam gap short of the line)
    tr, sc = by_id[3], mixed["sc"]
    t, v = np.array(tr.t), np.array(tr.v)
    wait = (t >= 16.0) & (t <= 19.0)
    assert v[wait].max() < 0.01
    route = sc.routes["b"]
    stand = route.project(tr.x[-1], tr.y[-1], tr.theta[-1]).s
    tf = Traffic(sc, [x.route for x in sc.vehicles], {}, DriverModel())
    line = 5.14 - tf.clear[1]
    assert line - 2.0 / sc.scale - 0.02 < stand < line
    # the planner's limits are checked on the CAVs only
    assert {x["id"] for x in s["violations"]} <= {2, 4}
    # the CAV behind a human driver is held back for it
    events = mixed["result"].supervision["events"]
    assert any(e["vehicle_id"] in (2, 4) and e["what"] in ("gap to 1", "gap to 3") for e in events)


def test_collision_kinds() -> None:
    human = {3, 4}
    assert collision_kind(1, 2, human) == "cav-cav"
    assert collision_kind(1, 3, human) == "cav-human"
    assert collision_kind(4, 3, human) == "human-human"


def test_penetration_is_a_nested_seeded_choice(tmp_path: Path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(
        f"scenarios: [{MERGE}]\nseeds: 3\ngrid:\n  penetration: [0, 25%, 50%, 75%, 100%]\n"
    )
    spec = load_sweep(f)
    sc: Scenario = load_scenario(MERGE)
    for seed in range(3):
        runs = sorted(
            (r for r in spec.runs if r.seed == seed),
            key=lambda r: r.penetration or 0.0,
        )
        cavs = [{v.id for v in with_drivers(sc, r).vehicles if not v.human} for r in runs]
        assert [len(c) for c in cavs] == [0, 1, 2, 3, 4]
        assert all(a <= b for a, b in itertools.pairwise(cavs))
    firsts = {
        frozenset(v.id for v in with_drivers(sc, r).vehicles if not v.human)
        for r in spec.runs
        if r.penetration == 0.5
    }
    assert len(firsts) > 1  # the seeds choose different cars
