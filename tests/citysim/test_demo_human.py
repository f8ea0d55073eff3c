"""Human-driven cars in the real-time demo: a car marked ``driver: human`` has no client process,
no Nano, no key and no address; the world drives it with the lock step's driver model, motion
capture measures it like any other car, the mainframe never sends it a packet, and the summary
counts its collisions apart. ``--penetration`` makes the same seeded choice as ``udssc sweep``."""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import numpy as np
import pytest
import yaml

from citysim.demo_cli import with_drivers_file
from citysim.human import DriverModel, draw_driver, with_penetration
from cityspec.scenario import load_scenario
from udssc.cli import main

FIXTURE = Path(__file__).parents[1] / "cityspec" / "data" / "two_loops.yaml"
HUMAN = 2


def _with_human(tmp: Path) -> Path:
    data = yaml.safe_load(FIXTURE.read_text())
    for v in data["vehicles"]:
        if v["id"] == HUMAN:
            v["driver"] = "human"
    path = tmp / "two_loops_human.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_demo_with_a_human_driven_car(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    duration = 8.0
    rc = main(["demo", str(_with_human(tmp_path)), "--free-flow", "--duration", f"{duration:g}",
               "-o", str(out), "--desk-port", "0"])  # fmt: skip
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "2 CAVs and 1 human-driven (the world drives them)" in captured.err
    assert "human-driven cars: 2" in captured.out
    assert "collisions between a CAV and a human-driven car: 0" in captured.out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["problems"] == []
    drivers = {v["id"]: v["driver"] for v in summary["vehicles"]}
    assert drivers == {1: "cav", 2: "human", 3: "cav"}
    assert summary["collisions"] == [] and summary["human_collisions"] == []
    human = next(v for v in summary["vehicles"] if v["id"] == HUMAN)
    assert human["lateral_rms_m"] is None  # no client: no tracking errors of its own
    for v in summary["vehicles"]:
        if v["driver"] == "cav":
            assert v["lateral_rms_m"] is not None and v["lateral_rms_m"] < 0.01
    # No client, no Nano, no key, no address: only motion capture knows it.
    assert {p.name for p in (out / "proc").iterdir()} == {
        "world.log", "mainframe.log", "cav-1.log", "cav-3.log"}  # fmt: skip
    assert sorted(p.name for p in (out / "keys").iterdir()) == ["cav-1.key", "cav-3.key"]
    assert sorted(p.name for p in (out / "config").iterdir()) == [
        "cav-1.yaml", "cav-3.yaml", "mainframe.yaml", "world.json"]  # fmt: skip
    assert not list((out / "cav").glob(f"cav-{HUMAN}-*"))
    mf = yaml.safe_load((out / "config" / "mainframe.yaml").read_text())
    assert [c for c in mf["cavs"] if c["id"] == HUMAN] == [{"id": HUMAN}]
    ptys = json.loads((out / "world" / "ptys.json").read_text())["ptys"]
    assert sorted(ptys) == ["1", "3"]
    # The mainframe sent one packet a tick to each CAV and none to it.
    events = [json.loads(line) for line in (out / "mainframe" / "mainframe.jsonl").open()]
    ready = next(e for e in events if e["event"] == "ready")
    stopped = next(e for e in events if e["event"] == "stopped")
    assert ready["human"] == [HUMAN] and ready["cavs"] == 3
    assert stopped["sent"]["sent"] == 2 * stopped["ticks"]
    # Motion capture measured it like the others, and it drove (from rest, IDM's 0.73 m/s² at
    # 1:25) along its lane.
    poses = np.loadtxt(out / "mainframe" / "poses.csv", delimiter=",", skiprows=1)
    mine = poses[poses[:, 1] == HUMAN]
    other = poses[poses[:, 1] == 1]
    assert len(mine) > 0.9 * len(other) > 0
    run = mine[(mine[:, 0] >= 0.0) & (mine[:, 0] <= duration)]
    moved = math.hypot(run[-1, 2] - run[0, 2], run[-1, 3] - run[0, 3])
    assert moved > 0.2
    sc = load_scenario(FIXTURE)
    lane = sc.routes[sc.vehicle_by_id(HUMAN).route]
    assert max(abs(lane.project(x, y, th).lateral) for _, _, x, y, th in run) < 0.005
    # The world drove it with the seeded driver the lock step draws for this seed.
    truth = np.loadtxt(out / "world" / "truth.csv", delimiter=",", skiprows=1)
    v = truth[truth[:, 1] == HUMAN, 5]
    driver = draw_driver(DriverModel(), sc, random.Random(f"driver:0:{HUMAN}"))
    assert 0.0 < v.max() <= driver.v0 + 1e-9
    assert np.all(v >= 0.0)
    # The recording replays it as the live desk showed it: human, tracked, no plan drawn.
    from mainframe.desk.replay import Timeline

    timeline = Timeline(out / "mainframe" / "recording.mcap")
    series = timeline.poses[HUMAN]
    frame = timeline.frame(series.t[len(series.t) // 2])
    car = next(c for c in frame["cars"] if c["id"] == HUMAN)
    assert (car["link"], car["mode"], car["horizon"], car["desired"]) == (
        "none", "tracked", [], None)  # fmt: skip
    row = next(r for r in frame["table"] if r["vehicle_id"] == HUMAN)
    assert row["driver"] == "human"
    cav = next(c for c in frame["cars"] if c["id"] == 1)
    assert cav["link"] == "up" and cav["horizon"]


def test_penetration_is_the_sweeps_seeded_choice_written_for_every_process(
    tmp_path: Path,
) -> None:
    sc = load_scenario(FIXTURE)
    chosen = with_drivers_file(sc, 1 / 3, 4, tmp_path)
    assert chosen.path == str(tmp_path / "scenario.yaml")
    expect = with_penetration(sc, 1 / 3, 4)
    assert [v.driver for v in chosen.vehicles] == [v.driver for v in expect.vehicles]
    assert sum(v.human for v in chosen.vehicles) == 2  # round(3 / 3) = 1 CAV
    # Nothing else of the scenario changed.
    assert chosen.routes.keys() == sc.routes.keys() and chosen.zones == sc.zones
    assert [(v.id, v.route, v.s0) for v in chosen.vehicles] == [
        (v.id, v.route, v.s0) for v in sc.vehicles
    ]
    head = (tmp_path / "scenario.yaml").read_text().splitlines()[0]
    humans = ", ".join(str(v.id) for v in expect.vehicles if v.human)
    assert head == f"# two_loops.yaml at 33.3333 % CAVs (seed 4); human-driven: {humans}"
    # 0 and 1: every car human, every car a CAV.
    assert all(v.human for v in with_penetration(sc, 0.0, 4).vehicles)
    assert not any(v.human for v in with_penetration(sc, 1.0, 4).vehicles)


def test_sim_takes_the_same_penetration_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sim"
    rc = main(["sim", str(FIXTURE), "--duration", "3", "--penetration", "34%", "--seed", "4",
               "-o", str(out)])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    expect = with_penetration(load_scenario(FIXTURE), 0.34, 4)
    assert [v["driver"] for v in summary["vehicles"]] == [v.driver for v in expect.vehicles]
    assert "human-driven cars:" in capsys.readouterr().out
    with pytest.raises(SystemExit) as bad:
        main(["sim", str(FIXTURE), "--penetration", "1.5"])
    assert bad.value.code == 2
    assert "--penetration: 1.5 is not a probability within 0..1" in capsys.readouterr().err
