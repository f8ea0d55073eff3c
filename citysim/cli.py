"""``udssc sim``: the lock-step closed-loop emulation of a scenario."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from citysim.mocap import MocapModel
from citysim.netem import LinkModel
from cityspec.cliopts import EXIT_FAILURE, console, length_type, time_type
from cityspec.errors import UdsscError
from cityspec.profiles import SpeedProfile, load_profiles, write_profile
from cityspec.scenario import Scenario, load_scenario

if TYPE_CHECKING:
    from citysim.lockstep import CarTrace

PROGRESS_WALL_S = 2.0
"""s (wall), between progress lines when stderr is not a terminal"""


def profiles_for(
    scenario: Scenario, directory: str | None, duration: float
) -> dict[int, SpeedProfile]:
    """The profiles in ``directory``, or free-flow ones generated for the scenario."""
    if directory is None:
        from citysim.freeflow import free_flow_profiles

        return free_flow_profiles(scenario, duration + 5.0)
    profiles = load_profiles(directory, s0={v.id: v.s0 for v in scenario.vehicles})
    for v in scenario.vehicles:
        if v.id not in profiles:
            raise UdsscError(f"no profile for vehicle {v.id} (vehicle-{v.id}.csv)", file=directory)
        got = profiles[v.id].s0
        if abs(scenario.routes[v.route].delta(got, v.s0)) > 0.05:
            raise UdsscError(
                f"vehicle {v.id} starts at s = {got:.3f} in its profile but at s0 = {v.s0:.3f} "
                "in the scenario",
                file=str(Path(directory) / f"vehicle-{v.id}.csv"),
            )
    return profiles


def _fraction(text: str) -> float:
    pct = text.endswith("%")
    try:
        x = float(text[:-1] if pct else text) / (100.0 if pct else 1.0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 <= x <= 1.0:
        raise argparse.ArgumentTypeError(f"{text} is not a probability within 0..1")
    return x


positive_seconds = time_type(bare_seconds=True, minimum=0.0, allow_minimum=False)
"""argparse type: a run length > 0 (a bare number is seconds; or 90s, 1.5min)"""
_short_time = time_type()  # delays and latencies: the unit is required (20ms, 0.02s)


def add_link_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("UDP path (both directions)")
    g.add_argument("--loss", type=_fraction, default=0.0, help="drop probability (0.05 or 5%%)")
    g.add_argument("--delay", type=_short_time, default=0.0, help="extra delay, e.g. 20ms (0ms)")
    g.add_argument(
        "--jitter", type=_short_time, default=0.0, help="uniform extra delay 0..J, e.g. 5ms (0ms)"
    )
    g.add_argument("--dup", type=_fraction, default=0.0, help="duplication probability")
    m = p.add_argument_group("motion capture")
    m.add_argument(
        "--mocap-latency", type=_short_time, default=0.005, help="pose latency, e.g. 5ms (5ms)"
    )
    m.add_argument(
        "--mocap-noise", type=length_type(), default=0.0003, help="position noise sd (0.3mm)"
    )
    m.add_argument("--mocap-dropout", type=_fraction, default=0.0, help="missed-sample probability")


def link_model(args: argparse.Namespace) -> LinkModel:
    return LinkModel(loss=args.loss, delay=args.delay, jitter=args.jitter, duplicate=args.dup)


def mocap_model(args: argparse.Namespace) -> MocapModel:
    return MocapModel(
        latency=args.mocap_latency, noise_xy=args.mocap_noise, dropout=args.mocap_dropout
    )


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sim",
        help="lock-step closed-loop emulation of a scenario (virtual clock)",
        description="Emulate the testbed on a virtual clock: the mainframe, one client and one "
        "emulated Nano per car, bicycle-model cars and a simulated motion capture, stepped "
        "together as fast as the CPU allows. Writes poses.csv, the clients' logs and "
        "summary.json to the run directory. Exits 1 if no car tracked its trajectory.",
    )
    p.add_argument("scenario", help="scenario file (YAML)")
    p.add_argument("--profiles", metavar="DIR", help="speed profiles (default: free-flow)")
    p.add_argument("-o", "--out", metavar="RUN", help="run directory (default runs/sim-TIME)")
    p.add_argument(
        "--duration", type=positive_seconds, default=80.0, help="run length after the start (80s)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument(
        "--fcd", action="store_true", help="also write the run as SUMO FCD (RUN/fcd.xml)"
    )
    add_fault_option(p)
    p.add_argument(
        "--live",
        action="store_true",
        help="no plan: every car cruises and the mainframe coordinates the fleet live",
    )
    p.add_argument(
        "--no-supervisor",
        action="store_true",
        help="send every car its plan unchanged (no fleet supervisor)",
    )
    add_penetration_option(p)
    add_link_options(p)
    p.set_defaults(func=run)


def add_penetration_option(p: argparse.ArgumentParser) -> None:
    """``--penetration P``, the same in ``udssc sim`` and ``udssc demo`` (and a sweep's axis)."""
    p.add_argument(
        "--penetration",
        type=_fraction,
        metavar="P",
        help="share of CAVs, the others human-driven, chosen by --seed (0.5 or 50%%; "
        "default: the drivers the scenario marks)",
    )


def add_fault_option(p: argparse.ArgumentParser) -> None:
    """``--fault SPEC`` (repeatable), the same in ``udssc sim`` and ``udssc demo``."""
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="inject a fault (repeatable; T, D in experiment s): occlude:ID@T+D, stall:ID@T+D, "
        "slow:ID@T+D:F, radio:ID@T+D, serial:ID@T+D, remove:ID@T, mainframe-stall:T+D",
    )


def run(args: argparse.Namespace) -> int:
    from citysim.faults import parse_faults
    from citysim.lockstep import SimOptions, run_lockstep
    from citysim.summary import build_summary, route_table, write_summary

    scenario = load_scenario(args.scenario)
    if args.penetration is not None:
        from citysim.human import with_penetration

        scenario = with_penetration(scenario, args.penetration, args.seed)
    faults = parse_faults(args.fault, [v.id for v in scenario.vehicles])
    if args.live and (args.profiles or args.no_supervisor):
        raise UdsscError("--live takes no --profiles and needs the supervisor")
    if args.live:
        from mainframe.live import cruise_profiles

        profiles = cruise_profiles(scenario)
    else:
        profiles = profiles_for(scenario, args.profiles, args.duration)
    out = Path(args.out or f"runs/sim-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "profiles").mkdir(exist_ok=True)
    except OSError as err:
        raise UdsscError(
            f"cannot create the run directory: {err.strerror}", file=str(out)
        ) from None
    for vid, prof in profiles.items():
        write_profile(out / "profiles" / f"vehicle-{vid}.csv", prof)
    print(f"udssc sim: {scenario.name}, run directory {out}")
    link = link_model(args)
    options = SimOptions(
        duration=args.duration,
        seed=args.seed,
        downlink=link,
        uplink=link,
        mocap=mocap_model(args),
        faults=tuple(faults),
        supervise=not args.no_supervisor,
        live=args.live,
    )

    n = len(scenario.vehicles)
    console.info(f"udssc sim: {scenario.name}, {n} vehicles, {args.duration:g} s, into {out}")
    live = sys.stderr.isatty() and console.level >= 0
    next_line = time.monotonic() + PROGRESS_WALL_S

    def progress(t: float) -> None:
        nonlocal next_line
        if live:
            print(f"\r  t = {t:5.1f} / {args.duration:.0f} s", end="", file=sys.stderr, flush=True)
        elif time.monotonic() >= next_line:  # a log file: one line every few seconds
            next_line = time.monotonic() + PROGRESS_WALL_S
            console.info(f"  t = {t:5.1f} / {args.duration:.0f} s")

    cpu0 = time.process_time()
    result = run_lockstep(scenario, profiles, options, out, progress)
    cpu = time.process_time() - cpu0
    if live:
        print(file=sys.stderr)
    summary = build_summary(result)
    add_supervision(summary, result)
    summary["cpu_s"] = round(cpu, 2)
    write_summary(summary, out / "summary.json")
    if args.fcd:
        write_run_fcd(scenario, result.traces, args.duration, out)
    print(f"{scenario.name}: {n} vehicles, {args.duration:g} s in {cpu:.1f} s CPU")
    print(route_table(summary))
    print(f"wrote {out / 'summary.json'}, {out / 'poses.csv'}, {out / 'cav'}/")
    if not any(v["lateral_rms_m"] is not None for v in summary["vehicles"]):
        print(
            f"udssc sim: error: no car tracked a trajectory in this run; the cars' events say "
            f"why ({out / 'cav'}/*-events.csv)",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    return 0


def write_run_fcd(scenario: Scenario, traces: list[CarTrace], duration: float, out: Path) -> None:
    """RUN/fcd.xml: the cars' true paths as SUMO FCD (full scale)."""
    import numpy as np

    from planner.fcd_export import FCD_FILE, Trace, write_trace_fcd

    arrays = [
        Trace(
            tr.vehicle_id,
            tr.route,
            *(np.asarray(getattr(tr, k)) for k in ("t", "x", "y", "theta", "v")),
        )
        for tr in traces
    ]
    write_trace_fcd(scenario, arrays, duration, out / FCD_FILE)


def add_supervision(summary: dict[str, Any], result: Any) -> None:
    """The faults and, per vehicle, the supervisor's interventions and re-plans."""
    summary["faults"] = [f.to_json() for f in result.options.faults]
    sup = result.supervision
    per = sup.get("vehicles", {}) if sup else {}
    for v in summary["vehicles"]:
        got = per.get(str(v["id"]), {})
        v["interventions"] = got.get("interventions", 0)
        v["replans"] = got.get("replans", 0)
    summary["supervisor"] = (
        {
            "released": sup.get("released", []),
            "profiles": sup.get("profiles", {}),
            "events_total": sup.get("events_total", 0),
            "events": sup.get("events", []),
        }
        if sup
        else None
    )
