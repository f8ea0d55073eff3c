"""``udssc plan``: simulate, then write profiles (testbed scale), summary.json and the figure."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from cityspec.cliopts import console
from cityspec.coordination.coordinator import InfeasiblePlan, InfoSet
from cityspec.errors import UdsscError
from cityspec.profiles import SpeedProfile, write_profile
from cityspec.scenario import Scenario, load_scenario
from cityspec.violations import Tolerance, Track, check, counts
from planner.metrics import figures
from planner.sumo_sim import SimResult, simulate
from planner.table import ego_table, markdown_table


def profiles(sc: Scenario, res: SimResult) -> dict[int, SpeedProfile]:
    """Every vehicle's speed profile at testbed scale (speeds / scale, times unchanged)."""
    t = np.concatenate([[0.0], res.t])
    out = {}
    for vid, lg in res.logs.items():
        v = np.concatenate([[0.0], np.asarray(lg.v)]) / sc.scale
        out[vid] = SpeedProfile(vid, t, np.maximum(v, 0.0), lg.s0 / sc.scale)
    return out


def summary(sc: Scenario, res: SimResult, seed: int) -> dict[str, Any]:
    """summary.json content (docs/planner.md)."""
    vehicles = []
    for spec in sc.vehicles:
        lg = res.logs[spec.id]
        f = figures(res, lg, sc.limits)
        vehicles.append(
            {
                "id": spec.id,
                "route": spec.route,
                "ego": spec.ego,
                "loop_time_s": None if f.loop_time_s is None else round(f.loop_time_s, 3),
                "distance_m": round(float(lg.travel[-1]), 3) if lg.travel else 0.0,
                "stops": f.stops,
                "stops_in_control_zones": f.stops_in_control_zones,
                "energy": round(f.energy, 4),
                "constraint_activations": lg.activations,
                "control_zone_violations": f.control_zone_violations,
            }
        )
    gap = res.min_gap
    found = violations(sc, res)
    return {
        "scenario": sc.name,
        "mode": res.mode,
        "duration_s": round(float(res.t[-1]), 6),
        "step_s": res.dt,
        "seed": seed,
        "scale": sc.scale,
        "units": "full scale (m, m/s); profiles are written at testbed scale",
        "vehicles": vehicles,
        "min_gap_m": None if math.isnan(gap) else round(gap, 3),
        "collisions": len(res.collisions),
        "collision_events": [{"t": t, "ids": [a, b]} for t, a, b in res.collisions],
        "sumo_collisions": res.sumo_collisions,
        "plan_cases": _case_counts(vehicles),
        "violation_counts": counts(found),
        "violations": [x.as_dict() for x in found],
    }


def _case_counts(vehicles: list[dict[str, Any]]) -> dict[str, int]:
    """Solver case (and safety override) → how often it was used, over all vehicles."""
    out: dict[str, int] = {}
    for v in vehicles:
        for a in v["constraint_activations"]:
            out[a["case"]] = out.get(a["case"], 0) + 1
    return dict(sorted(out.items()))


PLAN_TOLERANCE = Tolerance(speed=1e-3, accel=1e-3, gap=1e-3)
"""Slack of the plan's limit check: numerical only (full scale)."""


def violations(sc: Scenario, res: SimResult):  # type: ignore[no-untyped-def]
    """Every limit violation of the run (cityspec.violations), full scale."""
    t = np.concatenate([[0.0], res.t])
    tracks = [
        Track(
            vid,
            lg.route,
            lg.s0,
            np.concatenate([[0.0], np.asarray(lg.travel)]),
            np.concatenate([[0.0], np.asarray(lg.v)]),
        )
        for vid, lg in sorted(res.logs.items())
    ]
    return check(sc, t, tracks, sc.limits, sc.scale, PLAN_TOLERANCE)


def _info_json(y: InfoSet) -> dict[str, Any]:
    return {
        "vehicle": y.vehicle,
        "i": y.index,
        "lane": y.lane,
        "t0": round(y.t0, 3),
        "p0": round(y.p0, 3),
        "v0": round(y.v0, 3),
        "L": list(y.same_lane),
        "C": list(y.conflicting),
        "t_m": round(y.t_m, 3),
        "t_m_recursion": round(y.t_m_recursion, 3),
        "case": y.case,
        "violations": list(y.violations),
    }


def plan(
    sc: Scenario,
    mode: str,
    out: Path,
    duration: float = 160.0,
    seed: int = 0,
    step: float = 0.1,
    figure: bool = True,
) -> dict[str, Any]:
    """Simulate one mode and write DIR/vehicle-<id>.csv, summary.json (and info_sets.json,
    speeds.png). Returns the summary."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        msg = f"cannot create the output directory: {err.strerror}"
        raise UdsscError(msg, file=str(out)) from err
    res = simulate(sc, mode, duration, seed, step)
    for vid, prof in profiles(sc, res).items():
        write_profile(
            out / f"vehicle-{vid}.csv",
            prof,
            comment=f"udssc plan {mode}: scenario {sc.name}, seed {seed}, step {step} s",
        )
    summ = summary(sc, res, seed)
    (out / "summary.json").write_text(json.dumps(summ, indent=2) + "\n")
    if res.info_sets:
        info = {zid: [_info_json(y) for y in ys] for zid, ys in res.info_sets.items()}
        (out / "info_sets.json").write_text(json.dumps(info, indent=1) + "\n")
    if figure:
        from planner.figure import speed_figure

        speed_figure(sc, res, out / "speeds.png")
    return summ


def run_command(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    if args.from_fcd or args.from_fzp:
        kind, src = ("fcd", args.from_fcd) if args.from_fcd else ("fzp", args.from_fzp)
        from planner.import_cmd import convert

        ids = convert(sc, src, kind, args.output, args)
        print(f"converted {len(ids)} profiles from {src} to {args.output}")
        return 0
    if args.duration <= 0:
        raise UdsscError(f"--duration must be > 0, got {args.duration}")
    modes = ("baseline", "optimal") if (args.mode == "both" or args.table) else (args.mode,)
    results = {}
    for mode in modes:
        out = args.output / mode if len(modes) > 1 else args.output
        console.info(f"udssc plan: {mode}, {args.duration:g} s simulated with SUMO ...")
        try:
            results[mode] = plan(
                sc, mode, out, args.duration, args.seed, args.step, figure=not args.no_figure
            )
        except InfeasiblePlan as err:
            print(f"udssc: error: {sc.path}: {err}", file=sys.stderr)
            return 1
        if args.fcd:
            from cityspec.profiles import load_profiles
            from planner.fcd_export import FCD_FILE, write_plan_fcd

            write_plan_fcd(sc, load_profiles(out), args.duration, out / FCD_FILE)
        s = results[mode]
        egos = [v for v in s["vehicles"] if v["ego"]]
        print(
            f"{mode}: {len(s['vehicles'])} vehicles, {len(egos)} ego; collisions "
            f"{s['collisions']}, min gap {s['min_gap_m']} m, violations "
            f"{len(s['violations'])}; written to {out}"
        )
    if args.table:
        rows = ego_table(results["baseline"], results["optimal"], args.duration)
        text = markdown_table(rows, args.duration)
        (args.output / "table.md").write_text(text)
        print(text, end="")
    return 0
