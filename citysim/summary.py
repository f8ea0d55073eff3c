"""``summary.json`` of a closed-loop run, and the per-route table the CLI prints.

Tracking errors come from the clients' own 20 Hz log rows while the mainframe ordered RUN (what
the car believed); loop times, stops, separation and collisions come from the true car motion,
sampled at the motion-capture instants. Loop times use the paper's rule through the analysis
package (first return within 10 cm after a 5 s window).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from analysis.traveltime import LoopRule, travel_time
from citysim.lockstep import CarTrace, SimResult, trace_arrays
from citysim.metrics import fleet_contacts, max_abs, rms
from cityspec.violations import Tolerance, Track, Violation, check, counts

STOP_SPEED = 0.01
"""m/s, a car below this speed is stopped"""
MOVING_SPEED = 0.05
"""m/s, a car must exceed this before a new stop counts"""
CONTACT_STEP = 2
"""use every second motion-capture sample for contacts (50 Hz)"""


def count_stops(v: np.ndarray) -> int:
    """Stops in a speed trace: falls below STOP_SPEED after exceeding MOVING_SPEED."""
    stops, moving = 0, False
    for x in v.tolist():
        if x > MOVING_SPEED:
            moving = True
        elif moving and x < STOP_SPEED:
            stops += 1
            moving = False
    return stops


def _finite(x: float) -> float | None:
    return None if not math.isfinite(x) else round(x, 6)


def vehicle_summary(tr: CarTrace, duration: float) -> dict[str, Any]:
    a = trace_arrays(tr)
    run = (a["t"] >= 0.0) & (a["t"] <= duration)
    t, x, y = a["t"][run], a["x"][run], a["y"][run]
    loop = travel_time(tr.vehicle_id, t, x, y, LoopRule(start_s=0.0, duration_s=duration))
    lat, along = np.asarray(tr.lateral), np.asarray(tr.along)
    v = a["v"][run]
    dist = float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t))) if t.size > 1 else 0.0
    return {
        "id": tr.vehicle_id,
        "route": tr.route,
        "lateral_rms_m": _finite(rms(lat)),
        "lateral_max_m": _finite(max_abs(lat)),
        "along_rms_m": _finite(rms(along)),
        "along_max_m": _finite(max_abs(along)),
        "stops": count_stops(v),
        "distance_m": round(dist, 4),
        "loop_time_s": None if loop.time_s is None else round(loop.time_s, 3),
    }


def build_summary(result: SimResult) -> dict[str, Any]:
    sc, opt = result.scenario, result.options
    duration = opt.duration
    vehicles = [vehicle_summary(tr, duration) for tr in result.traces]
    arrays = [trace_arrays(tr) for tr in result.traces]
    n = min(a["t"].size for a in arrays)
    sl = slice(0, n, CONTACT_STEP)
    t = arrays[0]["t"][sl]
    centres = np.stack([np.stack([a["cx"][sl], a["cy"][sl]], axis=1) for a in arrays], axis=1)
    theta = np.stack([a["theta"][sl] for a in arrays], axis=1)
    ids = [tr.vehicle_id for tr in result.traces]
    in_run = (t >= 0.0) & (t <= duration)
    min_sep, hits = fleet_contacts(
        t[in_run], ids, centres[in_run], theta[in_run], sc.vehicle.length, sc.vehicle.width
    )
    # The planner's limits bind the commanded cars only: a person drives as a person does.
    human = {v.id for v in sc.vehicles if v.human}
    found = [x for x in run_violations(result, arrays) if x.id not in human]
    for v in vehicles:
        v["driver"] = "human" if v["id"] in human else "cav"
    collisions = [
        {"t": round(c.t, 3), "a": c.a, "b": c.b, "kind": collision_kind(c.a, c.b, human)}
        for c in hits
    ]
    return {
        "scenario": sc.name,
        "duration_s": duration,
        "seed": opt.seed,
        "links": {
            "downlink": _link(opt.downlink),
            "uplink": _link(opt.uplink),
        },
        "vehicles": vehicles,
        "min_separation_m": _finite(min_sep),
        "collisions": [c for c in collisions if c["kind"] != "human-human"],
        "human_collisions": [c for c in collisions if c["kind"] == "human-human"],
        "violation_counts": counts(found),
        "violations": [x.as_dict() for x in found],
        "counters": result.counters,
    }


def collision_kind(a: int, b: int, human: set[int]) -> str:
    """cav-cav, cav-human or human-human."""
    n = (a in human) + (b in human)
    return ("cav-cav", "cav-human", "human-human")[n]


SIM_TOLERANCE_SPEED = 0.02
"""fraction of v_max: slack on the speed limits, for tracking"""
SPEED_WINDOW = 0.5
"""s, the speed limits are checked on the mean speed over this window: the drive's own noise
(about 14 mm/s on the emulated motor, with a 0.1 s time constant) lifts single 50 ms samples
of a car cruising a few % under v_max above it, without the car going any faster"""
SIM_TOLERANCE_ACCEL = 0.1
"""fraction of u_max: slack on the acceleration, measured over ACCEL_WINDOW"""
ACCEL_WINDOW = 1.0
"""s, window of the acceleration estimate from the true wheel speed"""
SIM_TOLERANCE_GAP = 0.01
"""m (testbed), slack on the rear-end gap: the cars' along-track error"""
SIM_FIFO_TIE = 0.25
"""s, control-zone entries this close are one planner step (0.1 s) plus the cars' along-track
lag apart at most: simultaneous for the FIFO check"""
SAMPLE_STEP = 0.05
"""s, the violation check resamples every car's trace on this grid"""


def run_violations(result: SimResult, arrays: list[dict[str, np.ndarray]]) -> list[Violation]:
    """The planner's limit check (cityspec.violations) on the true motion, testbed scale.

    Each car's distance is the integral of its true wheel speed from its projected start
    position; samples on a common SAMPLE_STEP grid over [0, duration]."""
    sc, duration = result.scenario, result.options.duration
    lim = sc.testbed_limits()
    t = np.arange(0.0, duration + 1e-9, SAMPLE_STEP)
    tracks = []
    for tr, a in zip(result.traces, arrays, strict=True):
        run = a["t"] >= 0.0
        ta, v = a["t"][run], a["v"][run]
        if ta.size < 2:
            return []
        route = sc.routes[tr.route]
        s0 = route.project(
            float(a["cx"][run][0]), float(a["cy"][run][0]), float(a["theta"][run][0])
        ).s
        dist = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(ta))])
        tracks.append(
            Track(tr.vehicle_id, tr.route, s0, np.interp(t, ta, dist), np.interp(t, ta, v))
        )
    tol = Tolerance(
        speed=SIM_TOLERANCE_SPEED * lim.v_max,
        accel=SIM_TOLERANCE_ACCEL * lim.u_max,
        gap=SIM_TOLERANCE_GAP,
        accel_window=ACCEL_WINDOW,
        speed_window=SPEED_WINDOW,
        tie=SIM_FIFO_TIE,
    )
    return check(sc, t, tracks, lim, 1.0, tol)


def _link(m: Any) -> dict[str, float]:
    return {"loss": m.loss, "delay_s": m.delay, "jitter_s": m.jitter, "duplicate": m.duplicate}


def write_summary(summary: dict[str, Any], path: Path) -> None:
    path.write_text(json.dumps(summary, indent=2) + "\n")


def route_table(summary: dict[str, Any]) -> str:
    """Per route: cars, completed loops, mean loop time and tracking errors (mm)."""
    by_route: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for v in summary["vehicles"]:
        by_route[v["route"]].append(v)
    head = f"{'route':<8}{'cars':>5}{'loops':>7}{'loop [s]':>10}{'lat rms':>9}{'lat max':>9}"
    head += f"{'along rms':>11}{'along max':>11}   (errors in mm)"
    lines = [head]
    for route in sorted(by_route):
        vs = by_route[route]
        loops = [v["loop_time_s"] for v in vs if v["loop_time_s"] is not None]
        mean_loop = f"{np.mean(loops):.2f}" if loops else "-"

        def worst(key: str, agg: Any, vs: list[dict[str, Any]] = vs) -> str:
            vals = [v[key] for v in vs if v[key] is not None]
            return f"{1000 * agg(vals):.1f}" if vals else "-"

        lines.append(
            f"{route:<8}{len(vs):>5}{len(loops):>7}{mean_loop:>10}"
            f"{worst('lateral_rms_m', np.mean):>9}{worst('lateral_max_m', np.max):>9}"
            f"{worst('along_rms_m', np.mean):>11}{worst('along_max_m', np.max):>11}"
        )
    sep = summary["min_separation_m"]
    humans = [v["id"] for v in summary["vehicles"] if v.get("driver") == "human"]
    if humans:
        with_cav = sum(c["kind"] == "cav-human" for c in summary["collisions"])
        lines.append(
            f"human-driven cars: {', '.join(map(str, humans))} (no tracking errors: never"
            f" commanded)   collisions between a CAV and a human-driven car: {with_cav}"
        )
    between_humans = summary.get("human_collisions", [])
    if between_humans:
        lines.append(f"collisions between two human-driven cars: {len(between_humans)}")
    lines.append(
        f"collisions: {len(summary['collisions'])}   min separation: "
        f"{'-' if sep is None else f'{sep:.3f} m'}   violations: {len(summary['violations'])}"
    )
    return "\n".join(lines)
