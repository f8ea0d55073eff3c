"""Running a sweep: one lock-step run per task, a content-addressed cache, local or Dask workers.

``run_task`` is the whole unit of work: a plain function of picklable data (the run's
parameters and the scenario's text), so a process pool and a Dask worker on another machine run
exactly the same code and, the lock step being deterministic, give the same rows. Only the
submitting process touches the sweep directory: ``DIR/runs/<key>/run.json`` is written once a run
has finished (atomically), so a killed sweep resumes where it stopped.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from citysim.human import with_penetration
from citysim.sweep_spec import RunSpec, SweepSpec
from cityspec.scenario import Scenario

Task = tuple[RunSpec, str]
"""a run and its scenario file's text"""

RUN_FILE = "run.json"


def run_task(task: Task) -> dict[str, Any]:
    """One lock-step run → ``{"rows": [one per vehicle], "run": run-level figures}``."""
    from citysim.cli import add_supervision
    from citysim.faults import parse_faults
    from citysim.freeflow import free_flow_profiles
    from citysim.lockstep import SimOptions, run_lockstep, trace_arrays
    from citysim.mocap import MocapModel
    from citysim.netem import LinkModel
    from citysim.summary import build_summary
    from cityspec.scenario import parse_scenario

    run, text = task
    scenario = with_drivers(parse_scenario(yaml.safe_load(text), file=run.scenario), run)
    if run.mode == "live":
        from mainframe.live import cruise_profiles

        profiles = cruise_profiles(scenario)
    else:
        profiles = free_flow_profiles(scenario, run.duration + 5.0)
    options = SimOptions(
        duration=run.duration,
        seed=run.seed,
        downlink=LinkModel(loss=run.downlink_loss, delay=run.delay, jitter=run.jitter),
        uplink=LinkModel(loss=run.uplink_loss, delay=run.delay, jitter=run.jitter),
        mocap=MocapModel(latency=run.mocap_latency, dropout=run.mocap_dropout),
        faults=tuple(parse_faults(run.faults, [v.id for v in scenario.vehicles])),
        supervise=run.supervise,
        live=run.mode == "live",
    )
    cpu0 = time.process_time()
    result = run_lockstep(scenario, profiles, options)
    cpu = time.process_time() - cpu0
    summary = build_summary(result)
    add_supervision(summary, result)
    params = run.params()
    key, cell = run.key(), run.cell_key()
    hits: dict[int, int] = {}
    for c in summary["collisions"] + summary["human_collisions"]:
        for vid in (c["a"], c["b"]):
            hits[vid] = hits.get(vid, 0) + 1
    broke: dict[int, int] = {}
    for x in summary["violations"]:
        if x.get("id") is not None:
            broke[x["id"]] = broke.get(x["id"], 0) + 1
    rows = []
    for v, tr in zip(summary["vehicles"], result.traces, strict=True):
        a = trace_arrays(tr)
        sel = (a["t"] >= 0.0) & (a["t"] <= run.duration)
        t, speed = a["t"][sel], a["v"][sel]
        dist = float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))) if t.size > 1 else 0.0
        rows.append(
            {
                **params,
                "cell": cell,
                "run": key,
                "vehicle_id": v["id"],
                "route": v["route"],
                "driver": v["driver"],
                "lateral_rms_m": v["lateral_rms_m"],
                "lateral_max_m": v["lateral_max_m"],
                "along_rms_m": v["along_rms_m"],
                "along_max_m": v["along_max_m"],
                "stops": v["stops"],
                "loop_time_s": v["loop_time_s"],
                "distance_m": round(dist, 6),
                "mean_speed_mps": round(dist / run.duration, 6),
                "interventions": v["interventions"],
                "replans": v["replans"],
                "collisions": hits.get(v["id"], 0),
                "violations": broke.get(v["id"], 0),
                "run_collisions": len(summary["collisions"]),
                "run_human_collisions": len(summary["human_collisions"]),
                "run_min_separation_m": summary["min_separation_m"],
            }
        )
    return {
        "rows": rows,
        "run": {
            "key": key,
            "cell": cell,
            "params": params,
            "counters": summary["counters"],
            "violation_counts": summary["violation_counts"],
            "collisions": summary["collisions"],
            "human_collisions": summary["human_collisions"],
            "cpu_s": round(cpu, 3),
        },
    }


def with_drivers(scenario: Scenario, run: RunSpec) -> Scenario:
    """The scenario with the run's share of CAVs (citysim.human.with_penetration)."""
    if run.penetration is None:
        return scenario
    return with_penetration(scenario, run.penetration, run.seed)


def tasks(spec: SweepSpec) -> list[Task]:
    """Every run of the sweep with its scenario's text (read once per file)."""
    texts: dict[str, str] = {}
    out = []
    for r in spec.runs:
        if r.scenario not in texts:
            texts[r.scenario] = Path(r.scenario).read_text()
        out.append((r, texts[r.scenario]))
    return out


def cached(out: Path, run: RunSpec) -> dict[str, Any] | None:
    """The finished run's record in ``out``, or None (missing or cut short)."""
    f = out / "runs" / run.key() / RUN_FILE
    try:
        rec: dict[str, Any] = json.loads(f.read_text())
    except (OSError, ValueError):
        return None
    return rec if rec.get("run", {}).get("key") == run.key() else None


def store(out: Path, rec: dict[str, Any]) -> None:
    """Write a finished run's record; the rename makes it all-or-nothing."""
    d = out / "runs" / rec["run"]["key"]
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f".{RUN_FILE}.{os.getpid()}"
    tmp.write_text(json.dumps(rec, indent=1) + "\n")
    tmp.replace(d / RUN_FILE)


def run_local(todo: list[Task], jobs: int) -> Iterator[dict[str, Any]]:
    """Results in completion order from a pool of ``jobs`` processes (1: in this process)."""
    if jobs <= 1:
        for t in todo:
            yield run_task(t)
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(run_task, t) for t in todo]
        try:
            for f in as_completed(futures):
                yield f.result()
        finally:
            for f in futures:
                f.cancel()


def run_cluster(todo: list[Task], address: str) -> Iterator[dict[str, Any]]:
    """Results in completion order from the Dask distributed scheduler at ``address``."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        from cityspec.errors import UdsscError

        raise UdsscError(
            "--cluster needs Dask: pip install 'udssc[cluster]' (dask and distributed)"
        ) from None
    from cityspec.cliopts import RuntimeFailure

    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError) as err:
        raise RuntimeFailure(f"cannot reach the Dask scheduler at {address}: {err}") from None
    with client:
        # pure=False: the runs are already de-duplicated; a resubmitted key must run again
        futures = client.map(run_task, todo, pure=False)
        try:
            for f in dask_completed(futures):
                yield f.result()
        finally:
            client.cancel(futures)


class Progress:
    """A progress bar on stderr: redrawn in place on a terminal, a line every few s otherwise."""

    def __init__(self, total: int, done: int, stream: Any = None) -> None:
        self.total, self.done, self.cached = total, done, done
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self.next_line = self.t0
        self.draw()

    def step(self) -> None:
        self.done += 1
        self.draw()

    def draw(self) -> None:
        now = time.monotonic()
        ran = self.done - self.cached
        left = self.total - self.done
        eta = f"{(now - self.t0) / ran * left:5.0f} s left" if ran else "     "
        width = 30
        fill = round(width * self.done / self.total) if self.total else width
        line = f"[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} runs, {eta}"
        if self.tty:
            end = "\n" if self.done == self.total else ""
            print(f"\r{line}", end=end, file=self.stream, flush=True)
        elif now >= self.next_line or self.done == self.total:
            self.next_line = now + 5.0
            print(line, file=self.stream, flush=True)


def execute(
    spec: SweepSpec,
    out: Path,
    runner: Callable[[list[Task]], Iterable[dict[str, Any]]],
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Run what is not cached yet; every run's record, in the sweep's order."""
    out.mkdir(parents=True, exist_ok=True)
    all_tasks = tasks(spec)
    have = {t[0].key(): rec for t in all_tasks if (rec := cached(out, t[0])) is not None}
    todo = [t for t in all_tasks if t[0].key() not in have]
    todo = list({t[0].key(): t for t in todo}.values())  # identical runs: once
    bar = Progress(len(have) + len(todo), len(have)) if progress else None
    if todo:
        for rec in runner(todo):
            store(out, rec)
            have[rec["run"]["key"]] = rec
            if bar is not None:
                bar.step()
    return [have[r.key()] for r in spec.runs]
