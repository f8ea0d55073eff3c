"""Lock step on the maps whose ramps join the main road at a tangent (corridor, ring_ramps),
coordinated live, with faults: no collision and no conflict-zone overlap. Each run lasts until
just past where a ramp car used to drive into a car held on the main road (or the reverse)."""

from __future__ import annotations

from pathlib import Path

import pytest

from citysim.faults import parse_fault
from citysim.freeflow import free_flow_profiles
from citysim.overlaps import fault_run
from cityspec.scenario import load_scenario
from mainframe.live import cruise_profiles

SCENARIOS = Path(__file__).parents[2] / "scenarios"


@pytest.mark.parametrize(
    ("name", "plan", "faults", "run_s"),
    [
        # A ramp car's plan stops it next to the main road while it holds the first slot; the
        # car behind it on the main road is lost, stalls the mainframe and is lifted off.
        (
            "corridor",
            "free-flow",
            ("occlude:1@27.1+4.2", "mainframe-stall:15+3", "remove:1@28.5"),
            37.0,
        ),
        # Both ramps' cars wait next to the ring while a ring car stalls.
        ("ring_ramps", "free-flow", ("stall:1@7.3+4.5",), 31.0),
        # No plan at all: every car cruises; a ramp car is lifted off at 8 s.
        ("ring_ramps", "cruise", ("remove:5@8",), 41.0),
    ],
)
def test_live_merges_with_faults(
    name: str, plan: str, faults: tuple[str, ...], run_s: float
) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    prof = cruise_profiles(sc) if plan == "cruise" else free_flow_profiles(sc, run_s + 5.0)
    got = fault_run(sc, prof, tuple(parse_fault(f) for f in faults), run_s, live=True)
    assert got.collisions == 0
    assert got.overlaps == 0
    assert got.interventions > 0
