"""Faults against the fleet supervisor, in lock step: every car × fault kind × start time ×
duration on the default city (its optimal plan) and on the two-loop map (free-flow profiles),
with the supervisor on. Prints per map and kind the runs, collisions, conflict-zone overlaps,
faulted cars that did not complete their loop, and the delay of every other car's loop against
the fault-free run (mean, worst).

Default: a sample that finishes in minutes on 2 cores (on the default city car 8 at 10 s for 5 s;
on the two-loop map every car at 10 s for 3 s and 10 s); ``--full`` sweeps every car, starts
10/20/30 s and durations 1/3/5/10 s on both maps; ``--wide`` is ``--full`` on the two-loop map
and every car at 20 s for 5 s on the default city. ``--workers N`` runs N lock-step runs at
once; ``--maps`` and ``--kinds`` pick a part. A bad run is named (``kind:car@start+duration``),
so it can be replayed with ``udssc sim --fault``.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from citysim.faults import KINDS, Fault  # noqa: E402
from citysim.freeflow import free_flow_profiles  # noqa: E402
from citysim.overlaps import FaultRun, fault_run  # noqa: E402
from cityspec.profiles import SpeedProfile, load_profiles  # noqa: E402
from cityspec.scenario import Scenario, load_scenario  # noqa: E402

TWO_LOOPS = ROOT / "tests" / "cityspec" / "data" / "two_loops.yaml"


def faults_for(kind: str, vid: int, t: float, d: float) -> tuple[Fault, ...]:
    if kind == "mainframe-stall":
        return (Fault(kind, None, t, d),)
    if kind == "remove":
        return (Fault(kind, vid, t, float("inf")),)
    return (Fault(kind, vid, t, d, 0.5 if kind == "slow" else 1.0),)


def _one(
    job: tuple[Scenario, dict[int, SpeedProfile], tuple[Fault, ...], float, bool],
) -> tuple[FaultRun, float]:
    t0 = time.process_time()
    sc, prof, faults, run_s, live = job
    got = fault_run(sc, prof, faults, run_s, live=live)
    return got, time.process_time() - t0


def sweep(
    name: str,
    sc: Scenario,
    prof: dict[int, SpeedProfile],
    plan: tuple[list[int], list[float], list[float], float],
    kinds: list[str],
    pool: Pool | None,
    live: bool,
) -> int:
    """Prints one line per kind; returns the collisions + overlaps over every run."""
    cars, starts, durations, run_s = plan
    ref = fault_run(sc, prof, (), run_s, live=live)
    print(
        f"{name}: fault-free run: collisions {ref.collisions}, overlaps {ref.overlaps}, "
        f"min separation {ref.min_separation_m:.3f} m",
        flush=True,
    )
    bad = 0
    for kind in kinds:
        ids = [0] if kind == "mainframe-stall" else cars
        durs = [0.0] if kind == "remove" else durations
        cases = list(itertools.product(ids, starts, durs))
        jobs = [(sc, prof, faults_for(kind, vid, t, d), run_s, live) for vid, t, d in cases]
        runs = pool.imap(_one, jobs) if pool is not None else map(_one, jobs)
        n = hits = over = unfinished = 0
        cpu_s = 0.0
        delays: list[float] = []
        worst_case = ""
        for (vid, t, d), (got, c) in zip(cases, runs, strict=True):
            n += 1
            cpu_s += c
            hits += got.collisions
            over += got.overlaps
            if got.collisions or got.overlaps:
                worst_case = worst_case or f"{kind}:{vid}@{t:g}+{d:g}"
            if kind != "remove" and vid and got.loops.get(vid) is None:
                unfinished += 1
            for other, lt in got.loops.items():
                base = ref.loops.get(other)
                if other != vid and lt is not None and base is not None:
                    delays.append(lt - base)
        mean = f"{np.mean(delays):.2f}" if delays else "-"
        worst = f"{np.max(delays):.2f}" if delays else "-"
        first_bad = f"  first bad run {worst_case}" if worst_case else ""
        print(
            f"  {kind:<16} runs {n:>4}  collisions {hits:>3}  overlaps {over:>3}  "
            f"faulted car without loop {unfinished:>3}  delay to others mean {mean} s, "
            f"worst {worst} s  ({cpu_s:.0f} s CPU){first_bad}",
            flush=True,
        )
        bad += hits + over
    return bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    size = ap.add_mutually_exclusive_group()
    size.add_argument("--full", action="store_true", help="every car, start and duration")
    size.add_argument(
        "--wide", action="store_true", help="every car and kind, at 20 s for 5 s (default city)"
    )
    ap.add_argument("--workers", type=int, default=1, help="processes (1)")
    ap.add_argument("--maps", default="loops,city", help="comma list of loops, city (both)")
    ap.add_argument(
        "--live", action="store_true", help="no plan: the fleet coordinated live from the map"
    )
    ap.add_argument("--kinds", default=",".join(KINDS), help="comma list (every kind)")
    args = ap.parse_args()
    maps = args.maps.split(",")
    kinds = args.kinds.split(",")
    for k in kinds:
        if k not in KINDS:
            ap.error(f"--kinds: unknown kind {k!r} (one of {', '.join(KINDS)})")
    for m in maps:
        if m not in ("loops", "city"):
            ap.error(f"--maps: unknown map {m!r} (loops, city)")
    city = load_scenario(ROOT / "scenarios" / "udssc.yaml")
    loops = load_scenario(TWO_LOOPS)
    if args.full:
        starts, durations = [10.0, 20.0, 30.0], [1.0, 3.0, 5.0, 10.0]
        city_plan = ([v.id for v in city.vehicles], starts, durations, 80.0)
        loops_plan = ([v.id for v in loops.vehicles], starts, durations, 60.0)
    elif args.wide:
        city_plan = ([v.id for v in city.vehicles], [20.0], [5.0], 70.0)
        loops_plan = (
            [v.id for v in loops.vehicles],
            [10.0, 20.0, 30.0],
            [1.0, 3.0, 5.0, 10.0],
            60.0,
        )
    else:
        city_plan = ([8], [10.0], [5.0], 60.0)
        loops_plan = ([v.id for v in loops.vehicles], [10.0], [3.0, 10.0], 45.0)
    todo = []
    if "loops" in maps:
        todo.append(
            ("two loops", loops, free_flow_profiles(loops, loops_plan[3] + 5.0), loops_plan)
        )
    if "city" in maps:
        with tempfile.TemporaryDirectory() as tmp:
            from planner.run import plan

            plan(city, "optimal", Path(tmp), duration=120.0, figure=False)
            todo.append(("default city", city, load_profiles(tmp), city_plan))
    total = 0
    pool = Pool(args.workers) if args.workers > 1 else None
    try:
        for name, sc, prof, p in todo:
            total += sweep(
                name + (" (live)" if args.live else ""), sc, prof, p, kinds, pool, args.live
            )
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    print(f"collisions + overlaps over every run: {total}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
