"""Every fault kind against the fleet supervisor, in lock step, on the default city (its optimal
plan) and on the two-loop map (free-flow profiles), and both maps coordinated live: no
collision, no conflict-zone overlap, and the faulted car completes its loop after recovering."""

from __future__ import annotations

from pathlib import Path

import pytest

from citysim.faults import parse_fault
from citysim.freeflow import free_flow_profiles
from citysim.lockstep import SimOptions, run_lockstep
from citysim.overlaps import fault_run, zone_overlaps
from citysim.summary import build_summary
from cityspec.profiles import SpeedProfile, load_profiles
from cityspec.scenario import Scenario, load_scenario
from mainframe.live import cruise_profiles

ROOT = Path(__file__).parents[2]
TWO_LOOPS = ROOT / "tests" / "cityspec" / "data" / "two_loops.yaml"
KIND_SPECS = [
    "occlude:{id}@4+4",
    "stall:{id}@4+4",
    "slow:{id}@4+6:0.5",
    "radio:{id}@4+4",
    "serial:{id}@4+3",
    "remove:{id}@4",
    "mainframe-stall:4+3",
]


@pytest.fixture(scope="module")
def city(tmp_path_factory: pytest.TempPathFactory) -> tuple[Scenario, dict[int, SpeedProfile]]:
    from planner.run import plan

    sc = load_scenario(ROOT / "scenarios" / "udssc.yaml")
    out = tmp_path_factory.mktemp("plan")
    plan(sc, "optimal", out, duration=90.0, figure=False)
    return sc, load_profiles(out)


@pytest.fixture(scope="module")
def loops() -> tuple[Scenario, dict[int, SpeedProfile]]:
    sc = load_scenario(TWO_LOOPS)
    return sc, free_flow_profiles(sc, 45.0)


def _check(sc: Scenario, prof: dict[int, SpeedProfile], spec: str, vid: int, run_s: float) -> None:
    fault = parse_fault(spec.format(id=vid))
    got = fault_run(sc, prof, (fault,), run_s)
    assert got.collisions == 0
    assert got.overlaps == 0
    assert got.min_separation_m > 0.2  # bodies 0.2 m long never touched
    if fault.kind != "remove":
        assert got.loops[vid] is not None  # it recovered and completed its loop
    else:
        assert got.loops[vid] is None  # lifted off the floor
    if fault.kind != "mainframe-stall":
        assert got.interventions > 0  # the supervisor held someone


@pytest.mark.parametrize("spec", KIND_SPECS)
def test_default_city_every_fault_kind(city: tuple, spec: str) -> None:
    _check(*city, spec, 8, 52.0)


@pytest.mark.parametrize("spec", KIND_SPECS)
def test_two_loops_every_fault_kind(loops: tuple, spec: str) -> None:
    _check(*loops, spec, 2, 40.0)


@pytest.mark.parametrize(
    ("path", "run_s"), [(ROOT / "scenarios" / "udssc.yaml", 80.0), (TWO_LOOPS, 40.0)]
)
def test_live_coordination_without_a_plan(path: Path, run_s: float) -> None:
    sc = load_scenario(path)
    got = fault_run(sc, cruise_profiles(sc), (), run_s, live=True)
    assert got.collisions == 0 and got.overlaps == 0
    assert all(lt is not None for lt in got.loops.values())


def _resumes_with_a_profile(
    sc: Scenario, prof: dict[int, SpeedProfile], spec: str, vid: int, run_s: float
) -> None:
    """The car stopped by ``spec`` is re-planned with a closed-form profile when it may go
    again, and nothing touches."""
    res = run_lockstep(sc, prof, SimOptions(duration=run_s, faults=(parse_fault(spec),)))
    assert build_summary(res)["collisions"] == []
    assert zone_overlaps(sc, res.traces, run_s) == []
    events = res.supervision["events"]
    assert isinstance(events, list)
    mine = [e for e in events if e["kind"] == "replan" and e["vehicle_id"] == vid]
    assert any(" at t = " in str(e["what"]) for e in mine)  # a profile, not a catch-up
    profiles = res.supervision["profiles"]
    assert isinstance(profiles, dict) and profiles["replans_with_profile"] >= 1


@pytest.mark.parametrize("spec", ["stall:2@6+6", "occlude:2@6+5"])
def test_two_loops_a_stopped_car_resumes_with_a_profile(loops: tuple, spec: str) -> None:
    _resumes_with_a_profile(*loops, spec, 2, 40.0)


@pytest.mark.parametrize("spec", ["stall:8@20+6", "occlude:8@20+5"])
def test_default_city_a_stopped_car_resumes_with_a_profile(city: tuple, spec: str) -> None:
    _resumes_with_a_profile(*city, spec, 8, 52.0)
