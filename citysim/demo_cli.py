"""udssc demo: the default city (or SCENARIO) in real time over UDP loopback sockets, with the
mainframe, the world and one client per car as separate processes; a table at the end and plots
of the tracking errors and the cars' paths. Exits 1, naming it, if any process crashed, exited
non-zero or a car went to FAULT."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from citysim.cli import add_fault_option, add_penetration_option, positive_seconds, profiles_for
from cityspec import cliopts
from cityspec.cliopts import EXIT_FAILURE, console
from cityspec.errors import UdsscError
from cityspec.scenario import Scenario, load_scenario

DEFAULT_SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "udssc.yaml"


def _scale(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.1 <= x <= 10.0:
        raise argparse.ArgumentTypeError(f"{text} is outside 0.1..10")
    return x


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the whole city in real time over UDP loopback, one process per car",
        description=__doc__,
    )
    p.add_argument(
        "scenario", nargs="?", default=str(DEFAULT_SCENARIO), help="scenario (default city)"
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--profiles", metavar="DIR", help="replay these speed profiles, one run")
    src.add_argument("--free-flow", action="store_true", help="free-flow profiles, one run")
    p.add_argument(
        "--duration", type=positive_seconds, default=80.0, help="experiment length (80s)"
    )
    p.add_argument("--time-scale", type=_scale, default=1.0, help="run this many times faster (1)")
    p.add_argument("-o", "--out", metavar="RUN", help="run directory (default runs/demo-TIME)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--desk-port",
        type=int,
        metavar="PORT",
        help="port of the control desk on 127.0.0.1 (default: a free one; 0: no desk)",
    )
    add_penetration_option(p)
    add_fault_option(p)
    p.set_defaults(func=run)


def with_drivers_file(scenario: Scenario, penetration: float, seed: int, out: Path) -> Scenario:
    """The scenario with a share ``penetration`` of CAVs (citysim.human.with_penetration),
    written to ``out/scenario.yaml`` and loaded from there: the mainframe, the clients and the
    world read the drivers from that file, as a lab's processes read theirs."""
    from citysim.human import with_penetration

    chosen = with_penetration(scenario, penetration, seed)
    driver = {v.id: v.driver for v in chosen.vehicles}
    data = yaml.safe_load(Path(scenario.path).read_text())
    for node in data["vehicles"]:
        node["driver"] = driver[node["id"]]
    path = out / "scenario.yaml"
    humans = ", ".join(str(v.id) for v in chosen.vehicles if v.human) or "none"
    path.write_text(
        f"# {Path(scenario.path).name} at {100 * penetration:g} % CAVs (seed {seed}); "
        f"human-driven: {humans}\n" + yaml.safe_dump(data, sort_keys=False)
    )
    return load_scenario(path)


def _planned(scenario: Scenario, out: Path, duration: float, seed: int) -> dict[str, Path] | None:
    """Baseline and optimal profiles from the planner (SUMO), or None if SUMO is missing."""
    try:
        from planner.run import plan
    except ImportError as err:
        console.info(
            f"  the planner needs Eclipse SUMO (pip install 'udssc[sim]'): {err}; using free flow"
        )
        return None
    dirs = {}
    for mode in ("baseline", "optimal"):
        d = out / "plan" / mode
        t0 = time.process_time()
        console.info(f"  planning {mode} on SUMO ...")
        summ = plan(scenario, mode, d, duration=duration + 10.0, seed=seed)
        console.info(
            f"  planned {mode} on SUMO in {time.process_time() - t0:.1f} s CPU:"
            f" {summ.get('collisions', 0)} collisions in the plan"
        )
        dirs[mode] = d
    return dirs


def _one_run(
    scenario: Scenario, profiles: dict[int, Any], out: Path, label: str, args: argparse.Namespace
) -> list[str]:
    """One experiment; what went wrong in it (crashed, non-zero or faulted processes), empty
    when nothing did. Whatever the run logged is summarised and written either way."""
    from citysim.demo import SUPERVISION_FILE, run_realtime
    from citysim.demo_results import faults, summarise
    from citysim.demo_timing import timekeeping
    from citysim.plots import plot_paths, plot_tracking
    from citysim.summary import route_table

    say = console.info
    say(f"\n{label}: {len(scenario.vehicles)} cars, {args.duration:g} s at {args.time_scale:g}x")
    layout, start_world, problems = run_realtime(
        scenario,
        profiles,
        out,
        args.duration,
        args.time_scale,
        args.seed,
        say,
        args.desk_port,
        args.faults,
    )
    timing, _kept = timekeeping(layout.mainframe_logs, len(scenario.vehicles))
    for line in timing:
        say(f"  {line}")
    during, bring_up = faults(layout.cav_logs)
    problems += during
    for line in bring_up:  # not hidden, but the car was not driving and recovered
        console.info(f"  warning: before the start, {line}")
    try:
        summary, traces, errors = summarise(scenario, layout, start_world, args.duration, args.seed)
    except (OSError, ValueError, IndexError, UdsscError) as err:
        problems.append(f"{label}: no summary, the run left too little to read ({err})")
        (out / "summary.json").write_text(
            json.dumps({"profiles": label, "problems": problems}, indent=2) + "\n"
        )
        return problems
    summary["profiles"] = label
    summary["problems"] = [p.splitlines()[0] for p in problems]
    summary["bring_up_faults"] = bring_up
    summary["faults"] = [f.to_json() for f in args.faults]
    sup_file = out / SUPERVISION_FILE
    if sup_file.exists():
        sup = json.loads(sup_file.read_text())
        for v in summary.get("vehicles", []):
            row = sup.get("vehicles", {}).get(str(v["id"]), {})
            v["interventions"] = row.get("interventions", 0)
            v["replans"] = row.get("replans", 0)
        summary["supervisor"] = sup
    summary["timekeeping"] = timing
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot_tracking(
        scenario, errors, out / "tracking.png", f"{scenario.name}: tracking errors, {label}"
    )
    plot_paths(scenario, traces, out / "paths.png", f"{scenario.name}: the cars' paths, {label}")
    print(route_table(summary))
    return problems


def _report(problems: list[str], rc: int = 0) -> int:
    """The exit code: 1 (and each problem named on stderr) if anything went wrong."""
    if not problems:
        return rc
    print(f"udssc demo: failed: {len(problems)} problem(s) in the run:", file=sys.stderr)
    for p in problems:
        print("  " + p.replace("\n", "\n    "), file=sys.stderr)
    return EXIT_FAILURE


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # SIGTERM ends the demo like Ctrl-C: its processes are ended too


def run(args: argparse.Namespace) -> int:
    from citysim.faults import FaultError, parse_faults

    signal.signal(signal.SIGTERM, _interrupt)

    scenario = load_scenario(args.scenario)
    args.faults = parse_faults(args.fault, [v.id for v in scenario.vehicles])
    radio = [f.spec() for f in args.faults if f.kind == "radio"]
    if radio:
        raise FaultError(
            f"--fault {radio[0]!r}: radio faults need the emulated links of `udssc sim` (the "
            "demo's datagrams go straight between real sockets)"
        )
    out = Path(args.out or f"runs/demo-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UdsscError(
            f"cannot create the run directory: {err.strerror}", file=str(out)
        ) from None
    if args.penetration is not None:
        scenario = with_drivers_file(scenario, args.penetration, args.seed, out)
        args.scenario = scenario.path  # the analysis reads the same file
    humans = [v.id for v in scenario.vehicles if v.human]
    driven = f" ({len(humans)} human-driven: {', '.join(map(str, humans))})" if humans else ""
    console.info(
        f"udssc demo: {scenario.name}, {len(scenario.vehicles)} cars{driven}, run directory {out}"
    )
    if args.desk_port is None:
        from citysim.demo_config import free_tcp_port

        args.desk_port = free_tcp_port()
    elif args.desk_port == 0:
        args.desk_port = None
    elif not 0 < args.desk_port < 65536:
        raise UdsscError(f"--desk-port: {args.desk_port} is not a TCP port")
    if args.profiles or args.free_flow:
        label = args.profiles or "free-flow profiles"
        problems = _one_run(
            scenario, profiles_for(scenario, args.profiles, args.duration), out, label, args
        )
        console.info(
            f"\nwrote {out}/summary.json, tracking.png, paths.png; logs in {out}/mainframe, cav"
        )
        return _report(problems)
    plans = _planned(scenario, out, args.duration, args.seed)
    if plans is None:
        return _report(
            _one_run(
                scenario,
                profiles_for(scenario, None, args.duration),
                out,
                "free-flow profiles",
                args,
            )
        )
    problems = []
    for mode, d in plans.items():
        problems += _one_run(
            scenario, profiles_for(scenario, str(d), args.duration), out / mode, mode, args
        )
    from udssc.cli import main as udssc_main

    print("\nTable 1 from the demo's own motion-capture logs (udssc analyze):")
    rc = udssc_main(
        [
            "analyze",
            str(out / "baseline" / "mainframe"),
            str(out / "optimal" / "mainframe"),
            "-o",
            str(out / "analysis"),
            "--scenario",
            args.scenario,
            "--ego-only",
            "--labels",
            "baseline,optimal",
            "--duration",
            f"{args.duration:g}",
            *(["-q"] if console.level < 0 else ["-v"] if console.level > 0 else []),
        ]
    )
    console.level = cliopts.verbosity(args)  # the analysis set it for itself
    console.info(
        f"wrote {out}/baseline and {out}/optimal (summary.json, tracking.png, paths.png, logs),"
        f" {out}/plan (profiles, SUMO summaries), {out}/analysis (Table 1, plots)"
    )
    return _report(problems, rc)
