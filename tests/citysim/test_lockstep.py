"""The lock-step closed loop on the two-loop fixture: the real cores track, the logs are the real
system's, runs are deterministic, and impairments show up where they should."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from citysim.freeflow import free_flow_profiles
from citysim.lockstep import SimOptions, run_lockstep
from citysim.netem import LinkModel
from citysim.summary import build_summary, count_stops, route_table
from cityspec.profiles import constant_profile, load_profiles
from cityspec.scenario import Scenario, load_scenario
from udssc.cli import main

FIXTURE = Path(__file__).parents[1] / "cityspec" / "data" / "two_loops.yaml"


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return load_scenario(FIXTURE)


@pytest.fixture(scope="module")
def clean_run(scenario: Scenario, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("clean")
    profiles = free_flow_profiles(scenario, 20.0)
    result = run_lockstep(scenario, profiles, SimOptions(duration=15.0, seed=3), out)
    return {"out": out, "result": result, "summary": build_summary(result), "profiles": profiles}


def test_cars_track_their_profiles_closely(clean_run: dict) -> None:
    s = clean_run["summary"]
    assert [v["id"] for v in s["vehicles"]] == [1, 2, 3]
    grid = np.arange(0.0, 15.0, 0.01)
    planned = {vid: count_stops(p.v_at(grid)) for vid, p in clean_run["profiles"].items()}
    assert planned == {1: 0, 2: 1, 3: 0}  # car 2 yields at a zone that car 3 holds
    for v in s["vehicles"]:
        assert v["lateral_rms_m"] < 0.005 and v["lateral_max_m"] < 0.02
        assert v["along_rms_m"] < 0.01 and v["along_max_m"] < 0.03
        assert v["stops"] == planned[v["id"]]
        prof = clean_run["profiles"][v["id"]]  # the true distance driven follows the plan's
        assert abs(v["distance_m"] - (float(prof.s_at([15.0])[0]) - prof.s0)) < 0.05
    assert s["collisions"] == []
    # free-flow profiles are not coordinated plans: car 2 brakes to yield (harder than u_min,
    # below v_min); the fleet supervisor keeps car 1 its gap behind it; nothing at the zone
    assert {x["id"] for x in s["violations"]} == {2}
    assert {x["what"] for x in s["violations"] if x["id"] == 2} == {"v_min", "u_min"}
    assert s["violation_counts"]["zone_overlap"] == 0 and s["violation_counts"]["v_max"] == 0
    assert s["min_separation_m"] > 0.2


def test_lockstep_runs_authenticated(clean_run: dict) -> None:
    """HMAC on by default: per-car keys and sessions; the only rejects are the handshake's."""
    c = clean_run["result"].counters
    assert c["cars_authenticated"] == 3
    assert c["status_accepted"] > 3 * 10 * 14  # 10 Hz for most of 15 s, every car
    assert c["status_rejected"] <= 3  # at most one status per car before the CAV binds
    assert c["packets_rejected_by_cars"] <= 3 * 6  # trajectories before the first status


def test_true_motion_follows_the_planned_distance(clean_run: dict, scenario: Scenario) -> None:
    # The true distance driven by t = 15 s matches the profile's s(15) - s0 within 3 cm.
    result, profiles = clean_run["result"], clean_run["profiles"]
    for tr in result.traces:
        prof = profiles[tr.vehicle_id]
        route = scenario.routes[tr.route]
        t = np.asarray(tr.t)
        k = int(np.searchsorted(t, 15.0))
        p = route.project(tr.x[k], tr.y[k], tr.theta[k])
        planned = route.wrap(float(prof.s_at(t[k])[0]))
        assert abs(route.delta(p.s, planned)) < 0.03
        assert p.distance < 0.01


def test_writes_the_real_logs(clean_run: dict) -> None:
    out: Path = clean_run["out"]
    lines = (out / "poses.csv").read_text().splitlines()
    assert lines[0] == "t,id,x,y,theta"
    ids = {int(line.split(",")[1]) for line in lines[1:]}
    assert ids == {1, 2, 3}
    # 100 Hz motion capture over the 15 s run (plus the 3 s tail) for 3 cars.
    assert 3 * 100 * 15 <= len(lines) - 1 <= 3 * 100 * 19
    logs = sorted(p.name for p in (out / "cav").iterdir())
    assert "cav-1-sim.csv" in logs and "cav-1-sim-events.csv" in logs
    events = (out / "cav" / "cav-2-sim-events.csv").read_text().splitlines()
    assert events[0] == "t,old,new,why,conditions"
    assert [e.split(",")[1:3] for e in events[1:]] == [
        ["IDLE", "TRACK"],
        ["TRACK", "STOPPING"],
        ["STOPPING", "HALT"],
    ]


def test_same_seed_same_run(scenario: Scenario) -> None:
    profiles = {
        v.id: constant_profile(v.id, 0.25, 10.0, s0=v.s0, ramp=1.0) for v in scenario.vehicles
    }
    opts = SimOptions(duration=4.0, seed=11, downlink=LinkModel(loss=0.1, jitter=0.01))
    a = build_summary(run_lockstep(scenario, profiles, opts))
    b = build_summary(run_lockstep(scenario, profiles, opts))
    assert a == b
    c = build_summary(
        run_lockstep(scenario, profiles, SimOptions(duration=4.0, seed=12, downlink=opts.downlink))
    )
    assert c["vehicles"] != a["vehicles"]


def test_impairments_are_applied_and_counted(scenario: Scenario) -> None:
    profiles = {
        v.id: constant_profile(v.id, 0.25, 10.0, s0=v.s0, ramp=1.0) for v in scenario.vehicles
    }
    lossy = LinkModel(loss=0.3, delay=0.05, duplicate=0.1)
    result = run_lockstep(
        scenario, profiles, SimOptions(duration=4.0, seed=1, downlink=lossy, uplink=lossy)
    )
    c = result.counters
    assert c["downlink_dropped"] / c["downlink_sent"] == pytest.approx(0.3, abs=0.05)
    assert c["uplink_dropped"] > 0
    assert c["status_accepted"] < c["uplink_sent"]
    # Duplicated trajectory packets are recognised by sequence, not tracked twice, and the cars
    # still track: 30 % loss is within what the 2 s horizon absorbs.
    s = build_summary(result)
    assert all(v["lateral_max_m"] < 0.03 for v in s["vehicles"])


def test_count_stops() -> None:
    assert count_stops(np.array([0.0, 0.1, 0.2, 0.005, 0.0, 0.2, 0.0])) == 2
    assert count_stops(np.array([0.0, 0.04, 0.0])) == 0


def test_cli_run_writes_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    rc = main(
        ["sim", str(FIXTURE), "-o", str(out), "--duration", "3", "--loss", "5%", "--delay", "20ms"]
    )
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["links"]["downlink"] == {
        "loss": 0.05,
        "delay_s": 0.02,
        "jitter_s": 0.0,
        "duplicate": 0.0,
    }
    keys = {
        "id",
        "route",
        "lateral_rms_m",
        "lateral_max_m",
        "along_rms_m",
        "along_max_m",
        "stops",
        "distance_m",
        "loop_time_s",
        "interventions",
        "replans",
        "driver",
    }
    assert all(set(v) == keys for v in summary["vehicles"])
    assert summary["faults"] == [] and summary["supervisor"]["events_total"] >= 0
    assert all(v["loop_time_s"] is None for v in summary["vehicles"])  # 3 s is no loop
    assert {"min_separation_m", "collisions", "violations", "violation_counts"} <= set(summary)
    assert sorted(load_profiles(out / "profiles")) == [1, 2, 3]
    printed = capsys.readouterr().out
    assert "route" in printed and "collisions: 0" in printed


def test_cli_profiles_must_match_the_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cityspec.profiles import write_profile

    prof = tmp_path / "profiles"
    prof.mkdir()
    write_profile(prof / "vehicle-1.csv", constant_profile(1, 0.2, 5.0))
    rc = main(["sim", str(FIXTURE), "--profiles", str(prof), "-o", str(tmp_path / "r")])
    assert rc == 2
    assert f"{prof}: no profile for vehicle 2" in capsys.readouterr().err
    for v in (2, 3):
        write_profile(prof / f"vehicle-{v}.csv", constant_profile(v, 0.2, 5.0, s0=0.0))
    rc = main(["sim", str(FIXTURE), "--profiles", str(prof), "-o", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and "vehicle-2.csv: vehicle 2 starts at s = 0.000 in its profile" in err


def test_cli_rejects_bad_numbers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["sim", str(FIXTURE), "-o", str(tmp_path), "--loss", "150%"])
    assert info.value.code == 2
    assert "not a probability within 0..1" in capsys.readouterr().err


def test_route_table_formats(clean_run: dict) -> None:
    table = route_table(clean_run["summary"])
    lines = table.splitlines()
    assert lines[0].startswith("route") and lines[1].startswith("a ") and lines[2].startswith("b ")
    assert not math.isnan(float(lines[1].split()[4]))


def test_cli_without_out_writes_a_timestamped_run_that_analyze_reads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["sim", str(FIXTURE), "--duration", "2"]) == 0
    (run,) = (tmp_path / "runs").iterdir()
    assert run.name.startswith("sim-")
    printed = capsys.readouterr().out
    assert printed.splitlines()[0] == f"udssc sim: two-loops, run directory runs/{run.name}"
    assert (run / "poses.csv").is_file() and (run / "summary.json").is_file()
    assert main(["analyze", f"runs/{run.name}", "-o", "out", "--no-plots", "--duration", "2"]) == 0
    rows = (tmp_path / "out" / "travel_times.csv").read_text().splitlines()
    assert rows[0] == "id,travel_time_s,completed,bound_s"
    assert sorted(r.split(",")[0] for r in rows[1:]) == ["1", "2", "3"]
