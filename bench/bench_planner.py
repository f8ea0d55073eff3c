"""Planning time and plan quality.

Timing: the default scenario (both modes, goal <= 10 s together) and 1,000 vehicles on a
generated 10 x 10 grid city (63 m x 63 m testbed floor, 400 signalized intersections).

Quality, on the default city, each map in scenarios/ and the grid: limit violations by kind and
collisions of the plan (both modes) and of a closed-loop `udssc sim` of the optimal profiles
(60 s), the mean ego loop time per route in both modes (goal: optimal no more than 2 % worse on
any route) and the mean reduction per map (goal >= 25 % on the default city).

The grid's `udssc sim` (1,000 cars, 60 s) takes about 20 min of CPU and 3.1 GiB, so it runs
only with --grid-sim: the same figures, the ego cars' time per km in the sim against both plans
over the same 60 s, and its CPU time and peak memory.

Run with `make bench` or `.venv/bin/python bench/bench_planner.py [--quick] [--grid-sim]`
(--quick: no grid).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from citysim.lockstep import SimOptions, run_lockstep  # noqa: E402
from citysim.summary import build_summary  # noqa: E402
from cityspec.profiles import load_profiles  # noqa: E402
from cityspec.scenario import Scenario, load_scenario  # noqa: E402
from planner.grid import grid_scenario, grid_yaml  # noqa: E402
from planner.run import plan  # noqa: E402

SIM_S = 60.0  # s of closed loop per map
GRID_SIM_S = 60.0  # s of closed loop on the grid (--grid-sim)
MAPS = ["udssc", "single_intersection", "corridor", "ring_ramps"]


def timed(fn):  # type: ignore[no-untyped-def]
    """(result, wall s, CPU s of this process): CPU is what to compare on a loaded machine."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _kinds(counts: dict[str, int]) -> str:
    bad = {k: v for k, v in counts.items() if v}
    return "none" if not bad else ", ".join(f"{k} {v}" for k, v in bad.items())


def _cars(summ: dict, ids: set[int], route: str) -> list[dict]:  # type: ignore[type-arg]
    return [v for v in summ["vehicles"] if v["id"] in ids and v["route"] == route]


def _loop_or_pace(base: dict, opt: dict, ids: set[int], route: str) -> tuple[str, float, float]:  # type: ignore[type-arg]
    """(unit, baseline, optimal): the mean loop time (s) of the route's ego cars when all of
    them finished a loop in both modes, else their mean time per km driven over the run."""
    vb, vo = _cars(base, ids, route), _cars(opt, ids, route)
    if all(v["loop_time_s"] is not None for v in vb + vo):
        return "s loop", *(sum(v["loop_time_s"] for v in vs) / len(vs) for vs in (vb, vo))
    pace = [base["duration_s"] / (sum(v["distance_m"] for v in vs) / len(vs) / 1000.0)
            for vs in (vb, vo)]  # fmt: skip
    return "s per km", pace[0], pace[1]


def quality(name: str, sc: Scenario, tmp: Path, out: dict | None = None) -> None:  # type: ignore[type-arg]
    """Print the quality figures; plans both modes unless ``out`` holds their summaries."""
    sim = out is None
    if out is None:
        out = {
            m: plan(sc, m, tmp / name / m, 160.0, 0, 0.1, False) for m in ("baseline", "optimal")
        }
    for m, summ in out.items():
        print(f"{name}, plan {m}: collisions {summ['collisions']}, violations "
              f"{len(summ['violations'])} ({_kinds(summ['violation_counts'])})")  # fmt: skip
    if sim:
        res = run_lockstep(
            sc,
            load_profiles(tmp / name / "optimal"),
            SimOptions(duration=SIM_S),
            tmp / name / "sim",
        )
        s = build_summary(res)
        print(f"{name}, udssc sim optimal {SIM_S:.0f} s: collisions {len(s['collisions'])}, "
              f"violations {len(s['violations'])} ({_kinds(s['violation_counts'])}), "
              f"min separation {s['min_separation_m']} m")  # fmt: skip
    ids = {v["id"] for v in out["baseline"]["vehicles"] if v["ego"]}
    worst, b_sum, o_sum = -100.0, 0.0, 0.0
    for r in sorted({v["route"] for v in out["baseline"]["vehicles"] if v["id"] in ids}):
        unit, b, o = _loop_or_pace(out["baseline"], out["optimal"], ids, r)
        change = 100.0 * (o - b) / b
        worst = max(worst, change)
        n = len(_cars(out["baseline"], ids, r))
        b_sum, o_sum = b_sum + n * b, o_sum + n * o
        print(f"{name}, route {r}: mean ego {b:.2f} {unit} baseline, {o:.2f} optimal "
              f"({-change:.1f} % less)")  # fmt: skip
    mean_red = 100.0 * (b_sum - o_sum) / b_sum if b_sum else float("nan")
    verdict = "met" if worst <= 2.0 else "NOT met"
    print(f"{name}: mean reduction {mean_red:.1f} % over {len(ids)} ego cars; worst route "
          f"{worst:+.1f} % (goal <= +2 %: {verdict})")  # fmt: skip


def grid_sim(tmp: Path) -> None:
    """`udssc sim` of the grid's optimal plan (in tmp/goptimal) as its own process: figures,
    the ego cars' mean time per km against both plans over the same seconds, CPU and peak RSS."""
    (tmp / "grid.yaml").write_text(grid_yaml(10, 1000))
    cmd = [sys.executable, "-m", "udssc", "sim", str(tmp / "grid.yaml"),
           "--profiles", str(tmp / "goptimal"), "-o", str(tmp / "gsim"),
           "--duration", f"{GRID_SIM_S:g}"]  # fmt: skip
    t0 = time.perf_counter()
    rc = subprocess.call(cmd, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    if rc != 0:
        print(f"grid 10x10, udssc sim: exit {rc}")
        return
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20  # KiB -> GiB
    s = json.loads((tmp / "gsim" / "summary.json").read_text())
    print(f"grid 10x10, udssc sim optimal {GRID_SIM_S:.0f} s: collisions {len(s['collisions'])}, "
          f"violations {len(s['violations'])} ({_kinds(s['violation_counts'])}), "
          f"min separation {s['min_separation_m']} m; {wall:.0f} s wall, {s['cpu_s']:.0f} s "
          f"CPU in the lock step, peak RSS {peak:.2f} GiB")  # fmt: skip
    base, opt = load_profiles(tmp / "gbaseline"), load_profiles(tmp / "goptimal")
    ego = {v["id"] for v in json.loads((tmp / "goptimal" / "summary.json").read_text())["vehicles"]
           if v["ego"]}  # fmt: skip
    km = {"baseline plan": 0.0, "optimal plan": 0.0, "sim": 0.0}
    for v in s["vehicles"]:
        if v["id"] in ego:
            for name, p in (("baseline plan", base), ("optimal plan", opt)):
                km[name] += (float(p[v["id"]].s_at([GRID_SIM_S])[0]) - p[v["id"]].s0) / 1000.0
            km["sim"] += v["distance_m"] / 1000.0
    pace = {k: len(ego) * GRID_SIM_S / d for k, d in km.items()}  # s per km, testbed scale
    print(f"grid 10x10, first {GRID_SIM_S:.0f} s, {len(ego)} ego cars: "
          + ", ".join(f"{k} {p:.0f} s per km" for k, p in pace.items())
          + f"; sim {100.0 * (1 - pace['sim'] / pace['baseline plan']):.1f} % less time per km "
          f"than the baseline, {100.0 * (pace['sim'] / pace['optimal plan'] - 1):+.1f} % against "
          "the optimal plan")  # fmt: skip


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    with tempfile.TemporaryDirectory() as tmp:
        for name in MAPS:
            quality(name, load_scenario(ROOT / "scenarios" / f"{name}.yaml"), Path(tmp))
    if quick:
        return
    sc = load_scenario(ROOT / "scenarios" / "udssc.yaml")
    with tempfile.TemporaryDirectory() as tmp:
        total = cpu_total = 0.0
        for mode in ("baseline", "optimal"):
            summ, dt, cpu = timed(lambda m=mode: plan(sc, m, Path(tmp) / m, 160.0, 0, 0.1, False))
            total += dt
            cpu_total += cpu
            print(f"default scenario, {mode}: {dt:.2f} s wall, {cpu:.2f} s CPU for 19 vehicles "
                  f"x 160 s (collisions {summ['collisions']})")  # fmt: skip
        print(f"default scenario, both modes: {total:.2f} s wall, {cpu_total:.2f} s CPU "
              "(goal <= 10 s)")  # fmt: skip
        grid, dt, cpu = timed(lambda: grid_scenario(10, 1000))
        print(f"grid 10x10: generated and validated in {dt:.2f} s wall, {cpu:.2f} s CPU "
              f"({len(grid.vehicles)} vehicles, {len(grid.zones)} zones, "
              f"{grid.floor[0]:.0f} m x {grid.floor[1]:.0f} m)")  # fmt: skip
        grid_out = {}
        for mode in ("baseline", "optimal"):
            summ, dt, cpu = timed(
                lambda m=mode: plan(grid, m, Path(tmp) / f"g{m}", 160.0, 0, 0.1, False)
            )
            grid_out[mode] = summ
            stops = sum(v["stops"] for v in summ["vehicles"])
            print(f"grid 10x10, {mode}: {dt:.1f} s wall, {cpu:.1f} s CPU for 1000 vehicles x "
                  f"160 s ({stops} stops, collisions {summ['collisions']})")  # fmt: skip

        quality("grid 10x10", grid, Path(tmp), grid_out)
        if "--grid-sim" in sys.argv[1:]:
            grid_sim(Path(tmp))


if __name__ == "__main__":
    main()
