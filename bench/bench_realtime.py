"""Real-time path benchmark: the real processes (world, mainframe, udssc-cav) measured from
outside through /proc, and the end-to-end latency from motion capture to the Nano.

1. One car alone (tests/planner/data/merge.yaml, its first vehicle), the processes of
   ``udssc demo``: each daemon's CPU (% of one core, from the scheduler's ns count in
   /proc/PID/task/*/schedstat) and context switches per second while the car is idle, armed and
   tracking, with the client's Nano on a pty (as on a car: the world's emulated Nano) and with
   ``emu://`` (the emulated Nano inside the client process). Where the client is compiled
   (``make native``, docs/native.md) the pty run is made again from its Python sources; each
   title says which one ran (the client's ``started`` event).
2. The same tracking car with its client confined to one core and a 10 % CPU quota (cgroup v1
   cpu.cfs_quota_us; root only), as a stand-in for a Raspberry Pi 3B (about 10× slower per core
   for Python): its CPU share, overruns and worst step lateness beside the unconfined figures.
3. Where the client's CPU time goes: cProfile (process-time clock) switched on in the running
   client for the tracking window only, by signal; µs per 20 ms step by part.
4. A full ``udssc demo`` (default city, 19 cars, --free-flow, short): the mainframe's tick
   lateness from its log and the motion-capture rate the mainframe received.
5. Capture → DRIVE latency, p50/p99/max, in the full demo and for the car alone: from the
   instant the world captured a pose to the moment the car's Nano (on its pty) received the
   first DRIVE frame computed with that pose. The clients and the world write a trace only when
   UDSSC_LATENCY_TRACE is set (cav_client/latency_trace.py); the pose is matched to its capture
   by position (to 20 µm, unique).

Other work on the machine shares the cores: the load average is printed with the figures, which
are then upper bounds.

    .venv/bin/python bench/bench_realtime.py [--window 8] [--demo-duration 15]
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import json
import os
import pstats
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cav_client import native  # noqa: E402
from citysim.cli import profiles_for  # noqa: E402
from citysim.demo import Fleet  # noqa: E402
from citysim.demo_config import write_cav_configs, write_configs  # noqa: E402
from cityspec.errors import UdsscError  # noqa: E402
from cityspec.scenario import load_scenario  # noqa: E402
from mainframe.control import request  # noqa: E402

MERGE = ROOT / "tests" / "planner" / "data" / "merge.yaml"
TICK = os.sysconf("SC_CLK_TCK")
CGROUP = Path("/sys/fs/cgroup/cpu")
PI_QUOTA = 0.10  # of one core
PI_PERIOD_US = 10_000  # µs, the quota's accounting period
PROFILE_CODE = """
import cProfile, signal, sys, time
from cav_client.cli import main
prof = cProfile.Profile(time.process_time)
def _on(*_): prof.enable()
def _off(*_):
    prof.disable()
    prof.dump_stats(sys.argv.pop())
signal.signal(signal.SIGUSR1, _on)
signal.signal(signal.SIGUSR2, _off)
raise SystemExit(main(sys.argv[1:-1]))
"""


FLOOR_CODE = """
import asyncio, os, select, socket, sys, time
seconds = float(sys.argv[1])
async def loop():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setblocking(False)
    s.bind(("127.0.0.1", 0))
    m, sl = os.openpty()
    os.set_blocking(sl, False)
    t0 = os.times()
    d = time.monotonic()
    end = d + seconds
    while d < end:
        try:
            s.recvmsg(4096, 64)
        except BlockingIOError:
            pass
        try:
            os.read(sl, 4096)
        except BlockingIOError:
            pass
        os.write(sl, bytes(12))
        os.read(m, 100)
        d += 0.02
        await asyncio.sleep(max(0.0, d - time.monotonic()))
    t = os.times()
    return t.user - t0.user + t.system - t0.system
a = asyncio.run(loop())
def blocking(work):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setblocking(False)
    s.bind(("127.0.0.1", 0))
    p = select.poll()
    p.register(s.fileno(), select.POLLIN)
    m, sl = os.openpty()
    os.set_blocking(sl, False)
    t0 = os.times()
    d = time.monotonic()
    end = d + seconds
    while d < end:
        if work:
            p.poll(0)
            try:
                os.read(sl, 4096)
            except BlockingIOError:
                pass
            os.write(sl, bytes(12))
            os.read(m, 100)
        d += 0.02
        time.sleep(max(0.0, d - time.monotonic()))
    t = os.times()
    return t.user - t0.user + t.system - t0.system
b = blocking(True)
c = blocking(False)
print(100 * a / seconds, 100 * b / seconds, 100 * c / seconds)
"""


def floor(seconds: float) -> tuple[float, float, float]:
    """CPU % of a 50 Hz loop doing only the client's syscalls, on asyncio and blocking in
    time.sleep (as the client does), and of a bare time.sleep 50 Hz loop: what any Python process
    waking at 50 Hz costs on this machine."""
    out = subprocess.run([sys.executable, "-c", FLOOR_CODE, str(seconds)], capture_output=True,
                         text=True, check=True).stdout.split()  # fmt: skip
    return float(out[0]), float(out[1]), float(out[2])


def load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} {b:.2f} {c:.2f} on {os.cpu_count()} cores"


def cpu_s(pid: int) -> float:
    """s, CPU time of a process so far, all its threads: the scheduler's own count in ns
    (/proc/PID/task/*/schedstat), where /proc/PID/stat counts 10 ms ticks, too coarse for a
    process using 2 % of a core over a few seconds. Falls back to stat's user + system."""
    total = 0
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            with contextlib.suppress(FileNotFoundError, ProcessLookupError):
                total += int((task / "schedstat").read_text().split()[0])
    except OSError:
        total = 0
    if total:
        return total * 1e-9
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def switches(pid: int) -> int:
    """Context switches (voluntary + involuntary) of a process so far, all its threads."""
    n = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):
            for line in (task / "status").read_text().splitlines():
                if line.endswith("ctxt_switches:") or "ctxt_switches" in line:
                    n += int(line.split()[1])
    return n


def window(pids: dict[str, int], seconds: float) -> dict[str, tuple[float, float]]:
    """name → (CPU % of one core, context switches per second) over ``seconds``."""
    t0 = time.monotonic()
    c0 = {n: cpu_s(p) for n, p in pids.items()}
    s0 = {n: switches(p) for n, p in pids.items()}
    time.sleep(seconds)
    dt = time.monotonic() - t0
    return {
        n: (100.0 * (cpu_s(p) - c0[n]) / dt, (switches(p) - s0[n]) / dt) for n, p in pids.items()
    }


def _wait(what: str, check: Any, fleet: Fleet, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        with contextlib.suppress(UdsscError, OSError, KeyError):
            if check():
                return
        fleet.check_alive()
        if time.monotonic() > deadline:
            raise SystemExit(f"bench_realtime: timed out waiting for {what}")
        time.sleep(0.1)


class PiCgroup:
    """A cgroup v1 cpu group with a quota of PI_QUOTA of one core; None where not permitted."""

    def __init__(self) -> None:
        self.path = CGROUP / f"udssc-bench-pi-{os.getpid()}"
        self.path.mkdir()
        # A short period, so the quota acts like a slow core (at most 9 ms throttled at a time)
        # rather than a fast one that stops for most of 100 ms.
        (self.path / "cpu.cfs_period_us").write_text(str(PI_PERIOD_US))
        (self.path / "cpu.cfs_quota_us").write_text(str(int(PI_PERIOD_US * PI_QUOTA)))

    def add(self, pid: int) -> None:
        (self.path / "cgroup.procs").write_text(str(pid))
        os.sched_setaffinity(pid, {max(os.sched_getaffinity(0))})

    def close(self) -> None:
        with contextlib.suppress(OSError):
            for pid in (self.path / "cgroup.procs").read_text().split():
                (CGROUP / "cgroup.procs").write_text(pid)
            self.path.rmdir()

    @classmethod
    def make(cls) -> PiCgroup | None:
        try:
            return cls()
        except OSError:
            return None


def one_car(
    serial: str,
    seconds: float,
    *,
    pi: PiCgroup | None = None,
    profile: Path | None = None,
    pure: bool = False,
) -> dict[str, Any]:
    """The first vehicle of merge.yaml alone: CPU by phase, its client's step record, latency.
    ``pure``: the client runs its Python sources even where a compiled build is present."""
    full = load_scenario(MERGE)
    scenario = dataclasses.replace(full, vehicles=full.vehicles[:1])
    profiles = profiles_for(scenario, None, 4 * seconds + 20.0)
    run = Path(tempfile.mkdtemp(prefix="bench-realtime-"))
    trace = run / "trace"
    layout = write_configs(scenario, profiles, run)
    fleet = Fleet(layout, 1.0)
    fleet.env["UDSSC_LATENCY_TRACE"] = str(trace)
    fleet.env.pop(native.ENV, None)
    if pure:
        fleet.env[native.ENV] = "1"
    vid = scenario.vehicles[0].id
    out: dict[str, Any] = {}
    try:
        fleet.start("world", "from citysim.world import main; raise SystemExit(main())",
                    str(layout.world_spec))  # fmt: skip
        ptys_file = layout.world_dir / "ptys.json"
        _wait("the world's ptys", ptys_file.exists, fleet)
        ptys = {int(k): v for k, v in json.loads(ptys_file.read_text())["ptys"].items()}
        write_cav_configs(scenario, layout, ptys)
        if serial == "emu":
            cfg_path = layout.cav_configs[vid]
            cfg = yaml.safe_load(cfg_path.read_text())
            cfg["serial"]["url"] = "emu://"
            cfg_path.write_text(yaml.safe_dump(cfg, sort_keys=False))
        fleet.start("mainframe", "from mainframe.cli import main; raise SystemExit(main())",
                    "--config", str(layout.mainframe_config))  # fmt: skip
        sock = layout.control_socket
        _wait("the mainframe", lambda: request(sock, "status", timeout_s=2.0), fleet)
        args = ["--config", str(layout.cav_configs[vid])]
        if profile is not None:
            fleet.start("cav", PROFILE_CODE, *args, str(profile))
        else:
            fleet.start("cav", "from cav_client.cli import main; raise SystemExit(main())", *args)
        if pi is not None:
            pi.add(fleet.procs["cav"].pid)

        def up() -> bool:
            st = request(sock, "status", timeout_s=2.0)
            return all(r["link"] == "up" for r in st["fleet"])

        _wait("the car's status link", up, fleet)
        _wait("preflight", lambda: request(sock, "preflight", timeout_s=2.0)["ok"], fleet)
        pids = {n: p.pid for n, p in fleet.procs.items()}
        out["idle"] = window(pids, seconds)
        request(sock, "arm")
        time.sleep(1.0)
        out["armed"] = window(pids, seconds)
        request(sock, "start")
        time.sleep(1.0)
        t_track = time.monotonic()
        if profile is not None:
            os.kill(pids["cav"], signal.SIGUSR1)
        out["tracking"] = window(pids, seconds)
        if profile is not None:
            os.kill(pids["cav"], signal.SIGUSR2)
        out["steps_profiled"] = seconds / 0.02
        request(sock, "stop")
        time.sleep(1.0)
    finally:
        fleet.close([["cav"], ["mainframe"], ["world"]])
        with contextlib.suppress(OSError):
            layout.control_socket.parent.rmdir()
    out["stopped"] = _stopped_event(layout.process_logs / "cav.log")
    out["native"] = _stopped_event(layout.process_logs / "cav.log", "started").get("native", "?")
    out["latency"] = latency(trace, after=t_track) if serial == "pty" else None
    return out


def _stopped_event(path: Path, event: str = "stopped") -> dict[str, Any]:
    for line in reversed(path.read_text(errors="replace").splitlines()):
        with contextlib.suppress(ValueError):
            ev = json.loads(line)
            if ev.get("event") == event:
                return dict(ev)
    return {}


def latency(trace: Path, after: float = 0.0) -> np.ndarray:
    """s, capture → Nano receive of the first DRIVE that used each matched pose."""
    caps: dict[int, list[tuple[float, float, float]]] = {}
    with (trace / "captures.csv").open() as f:
        for r in csv.DictReader(f):
            caps.setdefault(int(r["id"]), []).append(
                (float(r["t_capture"]), float(r["x"]), float(r["y"]))
            )
    recv: dict[tuple[int, int], list[float]] = {}
    with (trace / "drives.csv").open() as f:
        for r in csv.DictReader(f):
            recv.setdefault((int(r["id"]), int(r["seq"])), []).append(float(r["t_receive"]))
    lat: list[float] = []
    for path in sorted(trace.glob("cav-*.csv")):
        vid = int(path.stem.split("-")[1])
        if vid not in caps:
            continue
        c = np.array(caps[vid])
        with path.open() as f:
            for r in csv.DictReader(f):
                tw = float(r["t_write"])
                if tw < after:
                    continue
                sel = (c[:, 0] <= tw) & (c[:, 0] > tw - 1.0)
                if not sel.any():
                    continue
                cand = c[sel]
                d = np.hypot(cand[:, 1] - float(r["x"]), cand[:, 2] - float(r["y"]))
                order = np.argsort(d)
                if d[order[0]] > 2e-5 or (d.size > 1 and d[order[1]] < 1e-4):
                    continue  # no capture, or not one alone, at that position
                got = [t for t in recv.get((vid, int(r["seq"])), []) if t >= tw]
                if got:
                    lat.append(min(got) - cand[order[0], 0])
    return np.array(lat)


def lat_text(lat: np.ndarray | None) -> str:
    if lat is None or lat.size == 0:
        return "no matched samples"
    p50, p99 = np.percentile(lat, [50, 99]) * 1e3
    return f"p50 {p50:.1f} ms  p99 {p99:.1f} ms  max {lat.max() * 1e3:.1f} ms  (n = {lat.size})"


def demo(duration: float) -> dict[str, Any]:
    """A full ``udssc demo --free-flow``: its mainframe's tick lateness, mocap rate, latency."""
    run = Path(tempfile.mkdtemp(prefix="bench-realtime-demo-"))
    trace = run / "trace"
    env = dict(os.environ, UDSSC_LATENCY_TRACE=str(trace))
    cmd = [str(Path(sys.executable).parent / "udssc"), "demo", "--free-flow", "--duration",
           f"{duration:g}", "-o", str(run / "demo")]  # fmt: skip
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT, check=False)
    log = run / "demo" / "mainframe" / "mainframe.jsonl"
    events = [json.loads(x) for x in log.open()] if log.exists() else []
    stopped = next((e for e in reversed(events) if e.get("event") == "stopped"), {})
    said = proc.stdout.splitlines() + proc.stderr.splitlines()
    tail = [ln for ln in said if "timekeeping" in ln or "priorities" in ln]
    return {
        "rc": proc.returncode,
        "stopped": stopped,
        "latency": latency(trace) if (trace / "captures.csv").exists() else None,
        "said": tail,
        "stderr": proc.stderr[-600:],
    }


def print_cpu(title: str, res: dict[str, Any]) -> None:
    print(title)
    print(f"  {'phase':<9} {'process':<10} {'CPU % core':>10} {'switches/s':>11}")
    for phase in ("idle", "armed", "tracking"):
        for name, (cpu, sw) in res[phase].items():
            print(f"  {phase:<9} {name:<10} {cpu:>10.2f} {sw:>11.0f}")


PARTS = (
    ("control step (core, estimator, controllers)", ("cav_client/core", "cav_client/estimator",
     "cav_client/lateral", "cav_client/longitudinal", "cav_client/failsafe",
     "cav_client/trajectory", "cav_client/tracker", "cav_client/nano_link")),
    ("packets: decode, status encode", ("cityspec/wire", "cityspec/auth", "cityspec/hmac")),
    ("serial: pyserial read/write", ("serial/", "termios", "posix.read", "posix.write")),
    ("Nano frames: codec", ("arduino_proto/codec",)),
    ("CSV log", ("cav_client/csvlog", "cav_client/report")),
    ("journal logging", ("structlog", "logging/", "json/")),
    ("sleep, wakeups, sockets", ("asyncio/", "selectors", "socket", "select.epoll",
     "select.poll", "time.sleep", "heapq", "_asyncio", "sendto", "cityspec/timebase",
     "cityspec/sdnotify")),
    ("runner loop", ("cav_client/runner",)),
)  # fmt: skip


SERIAL_LINK = ("poll", "write", "drain", "maintain", "is_open", "_service_serial", "_read_ready")


def print_profile(path: Path, steps: float) -> None:
    st = pstats.Stats(str(path))
    totals: dict[str, float] = {}
    raw = st.stats  # type: ignore[attr-defined]
    for (fname, _line, func), (_cc, _nc, tt, _ct, _callers) in raw.items():
        key = f"{fname}:{func}"
        part = next((label for label, pats in PARTS if any(p in key for p in pats)), "other")
        if fname.endswith("runner.py") and func in SERIAL_LINK:
            part = PARTS[2][0]
        totals[part] = totals.get(part, 0.0) + tt
    total = sum(totals.values())
    print(f"  cProfile of the tracking client over {steps:.0f} steps (process CPU; cProfile's")
    print("  own overhead inflates every part, small calls most):")
    for part, tt in sorted(totals.items(), key=lambda kv: -kv[1]):
        print(f"    {part:<46} {1e6 * tt / steps:7.1f} µs/step  {100 * tt / total:5.1f} %")
    print(f"    {'total':<46} {1e6 * total / steps:7.1f} µs/step")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--window", type=float, default=8.0, help="s per measured phase (8)")
    ap.add_argument("--demo-duration", type=float, default=15.0, help="s of the full demo (15)")
    args = ap.parse_args()
    print(f"bench_realtime: {load()}; other work on the machine makes these upper bounds")
    pty = one_car("pty", args.window)
    print_cpu(f"\none car alone, Nano on a pty, client {pty['native']} ({load()}):", pty)
    pure = None
    if pty["native"].startswith("compiled"):
        pure = one_car("pty", args.window, pure=True)
        print_cpu(f"\nthe same, client {pure['native']} ({load()}):", pure)
    emu = one_car("emu", args.window)
    print_cpu(f"\none car alone, Nano emu:// inside the client, client {emu['native']}"
              f" ({load()}):", emu)  # fmt: skip
    fl = floor(args.window)
    print(f"  floor ({load()}): a 50 Hz loop doing only the client's syscalls {fl[0]:.2f} %"
          f" on asyncio, {fl[1]:.2f} % blocking in time.sleep; a bare time.sleep 50 Hz loop"
          f" {fl[2]:.2f} % of a core")  # fmt: skip
    for label, res in (("pty", pty), ("emu://", emu)):
        s = res["stopped"]
        print(f"  client ({label}): {s.get('steps')} steps, {s.get('overruns')} overruns,"
              f" worst step lateness {s.get('late_max_ms')} ms")  # fmt: skip

    pi = PiCgroup.make()
    if pi is None:
        print("\nslowed core: not measured (cannot create a cgroup v1 cpu group; needs root)")
    else:
        try:
            slow = one_car("pty", args.window, pi=pi)
        finally:
            pi.close()
        s = slow["stopped"]
        print(f"\nPi 3B stand-in: the client on one core with a {PI_QUOTA:.0%} CPU quota"
              f" (cgroup v1 cpu.cfs_quota_us {int(PI_PERIOD_US * PI_QUOTA)} µs per"
              f" {PI_PERIOD_US} µs) ({load()}):")  # fmt: skip
        print(f"  {'phase':<9} {'raw CPU %':>10} {'µs/step':>8} {'slowed CPU %':>13}"
              f" {'raw sw/s':>9} {'slowed sw/s':>12} {'Pi 3B est. % (10x raw)':>23}")  # fmt: skip
        for phase in ("idle", "armed", "tracking"):
            r, q = pty[phase]["cav"], slow[phase]["cav"]
            print(f"  {phase:<9} {r[0]:>10.2f} {r[0] * 200:>8.0f} {q[0]:>13.2f} {r[1]:>9.0f}"
                  f" {q[1]:>12.0f} {10 * r[0]:>23.1f}")  # fmt: skip
        print(f"  tracking client: {pty['tracking']['cav'][0]:.2f} % of a core raw,"
              f" {slow['tracking']['cav'][0]:.2f} % slowed (goal <= 1 % raw); client"
              f" {pty['native']} raw, {slow['native']} slowed")  # fmt: skip
        if pure is not None:
            print(f"  the same client from its Python sources: {pure['tracking']['cav'][0]:.2f} %"
                  " of a core raw")  # fmt: skip
        r = pty["stopped"]
        print(f"  steps {r.get('steps')} raw / {s.get('steps')} slowed; overruns"
              f" {r.get('overruns')} raw / {s.get('overruns')} slowed; worst step lateness"
              f" {r.get('late_max_ms')} ms raw / {s.get('late_max_ms')} ms slowed")  # fmt: skip

    prof_path = Path(tempfile.mkdtemp(prefix="bench-realtime-prof-")) / "cav.prof"
    # From the sources: cProfile sees no compiled function (their time would show as "other").
    prof = one_car("pty", args.window, profile=prof_path, pure=True)
    print(f"\nwhere the tracking client's time goes, client {prof['native']} ({load()}):")
    print(f"  (profiled run: client {prof['tracking']['cav'][0]:.2f} % of a core while profiled)")
    if prof_path.exists():
        print_profile(prof_path, prof["steps_profiled"])
    else:
        print("  no profile was written")

    print(f"\nfull demo: default city, 19 cars, --free-flow, {args.demo_duration:g} s ({load()}):")
    d = demo(args.demo_duration)
    st = d["stopped"]
    if not st:
        print(f"  the demo left no mainframe 'stopped' event (exit {d['rc']}): {d['stderr']}")
    else:
        print(f"  mainframe tick lateness: p50 {st.get('p50_ms')} ms  p99 {st.get('p99_ms')} ms"
              f"  max {st.get('max_ms')} ms  ({st.get('ticks')} ticks, {st.get('skipped')}"
              f" skipped)")  # fmt: skip
    for line in d["said"]:
        print(f"  demo said: {line.strip()}")
    print("\ncapture → DRIVE at the Nano:")
    print(f"  full demo (19 cars):  {lat_text(d['latency'])}")
    print(f"  one car alone:        {lat_text(pty['latency'])}")
    print(f"\nbench_realtime: done; {load()}")


if __name__ == "__main__":
    main()
