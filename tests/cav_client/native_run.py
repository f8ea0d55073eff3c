"""A recorded closed-loop run for the compiled/pure equivalence test.

``python native_run.py OUT_DIR`` runs the lock-step city (merge.yaml, every car, a fixed seed, a
lossy downlink, a serial loss and an occluded marker, so that the handshake, the failsafes and
the recoveries run) and prints one JSON line: which client modules ran and the SHA-256 of all
the clients produced (their CSV logs and events, and the cars' recorded motion, which every
DRIVE frame moved, with every status packet behind the mainframe's plans)."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from cav_client import native
from citysim.cli import profiles_for
from citysim.faults import parse_fault
from citysim.lockstep import SimOptions, run_lockstep
from citysim.netem import LinkModel
from cityspec.scenario import load_scenario

MERGE = Path(__file__).resolve().parents[1] / "planner" / "data" / "merge.yaml"


def main(out: Path) -> None:
    scenario = load_scenario(MERGE)
    options = SimOptions(
        duration=6.0,
        seed=7,
        downlink=LinkModel(loss=0.05),
        faults=(
            parse_fault(f"serial:{scenario.vehicles[0].id}@2+0.5"),
            parse_fault(f"occlude:{scenario.vehicles[-1].id}@3+0.5"),
        ),
    )
    res = run_lockstep(scenario, profiles_for(scenario, None, 6.0), options, out)
    h = hashlib.sha256()
    for tr in res.traces:
        for name in ("t", "x", "y", "theta", "v", "lateral", "along"):
            h.update(repr(getattr(tr, name)).encode())
    logs = sorted(out.rglob("cav-*.csv"), key=lambda p: p.name)
    for path in logs:
        h.update(path.read_bytes())
    print(json.dumps({
        "running": native.running(),
        "describe": native.describe(),
        "logs": len(logs),
        "rows": sum(len(tr.t) for tr in res.traces),
        "changes": sum(len(v) for v in res.state_changes.values()),
        "sha256": h.hexdigest(),
    }))  # fmt: skip


if __name__ == "__main__":
    main(Path(sys.argv[1]))
