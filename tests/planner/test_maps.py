"""The shipped example maps end to end: `udssc plan` in both modes (real SUMO) and a short
`udssc sim` of the optimal profiles, with no limit violated and no collision."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from udssc.cli import main

SCENARIOS = Path(__file__).parents[2] / "scenarios"
MAPS = ["single_intersection", "corridor", "ring_ramps"]


@pytest.mark.parametrize("name", MAPS)
def test_map_plans_and_simulates_within_every_limit(name: str, tmp_path: Path) -> None:
    scenario = str(SCENARIOS / f"{name}.yaml")
    rc = main(["plan", scenario, "--mode", "both", "-o", str(tmp_path / "plan"),
               "--duration", "60", "--no-figure"])  # fmt: skip
    assert rc == 0
    for mode in ("baseline", "optimal"):
        s = json.loads((tmp_path / "plan" / mode / "summary.json").read_text())
        assert s["collisions"] == 0 and s["sumo_collisions"] == 0
        assert set(s["violation_counts"]) >= {"v_min", "rear_end", "zone_overlap", "fifo"}
    opt = json.loads((tmp_path / "plan" / "optimal" / "summary.json").read_text())
    assert opt["violations"] == [] and set(opt["violation_counts"].values()) == {0}
    assert all(v["loop_time_s"] is not None for v in opt["vehicles"] if v["ego"])
    # the coordinators remove what the baseline's drivers do at signals and merges
    base = json.loads((tmp_path / "plan" / "baseline" / "summary.json").read_text())
    assert base["violation_counts"]["v_min"] > 0
    rc = main(["sim", scenario, "--profiles", str(tmp_path / "plan" / "optimal"),
               "-o", str(tmp_path / "run"), "--duration", "12"])  # fmt: skip
    assert rc == 0
    run = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert run["collisions"] == []
    assert run["violations"] == [] and set(run["violation_counts"].values()) == {0}


def test_small_grid_plans_and_simulates_within_every_limit(tmp_path: Path) -> None:
    """The benchmark's grid city in small: 2 x 2 loops, 16 signalized crossings, 40 cars."""
    from planner.grid import grid_yaml

    scenario = tmp_path / "grid.yaml"
    scenario.write_text(grid_yaml(2, 40))
    rc = main(["plan", str(scenario), "--mode", "optimal", "-o", str(tmp_path / "plan"),
               "--duration", "40", "--no-figure"])  # fmt: skip
    assert rc == 0
    opt = json.loads((tmp_path / "plan" / "summary.json").read_text())
    assert len(opt["vehicles"]) == 40
    assert opt["collisions"] == 0 and opt["sumo_collisions"] == 0
    assert opt["violations"] == [] and set(opt["violation_counts"].values()) == {0}
    rc = main(["sim", str(scenario), "--profiles", str(tmp_path / "plan"),
               "-o", str(tmp_path / "run"), "--duration", "15"])  # fmt: skip
    assert rc == 0
    run = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert run["collisions"] == [] and run["min_separation_m"] > 0.2
    assert run["violations"] == [] and set(run["violation_counts"].values()) == {0}
    # every car drove: no car was held at its start by the supervisor
    assert min(v["distance_m"] for v in run["vehicles"]) > 1.0
