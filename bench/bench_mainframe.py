"""Mainframe benchmark: CAVs served per core at 50 Hz, cost per packet against a bare sendto, and
tick lateness of the real asyncio runner.

1. Core + socket, back to back, in CPU time: per tick, ``MainframeCore.tick`` (profiles
   integrated for every CAV, packets filled, HMAC-SHA256 tags) plus one ``sendto`` per packet;
   compared with a loop of bare ``sendto`` of the same bytes to the same addresses in the same
   run.
2. The real daemon (``MainframeDaemon``: asyncio scheduler, UDP socket, control socket, logs) at
   100 CAVs and at 2,000 CAVs with HMAC, paced at 50 Hz: packets/s sent and tick lateness.

Run: ``.venv/bin/python bench/bench_mainframe.py [--quick]``.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cityspec.profiles import SpeedProfile, write_profile
from cityspec.track import Arc, Route
from mainframe.config import load_config
from mainframe.core import CavSpec, MainframeCore
from mainframe.runner import MainframeDaemon

sys.path.insert(0, str(Path(__file__).resolve().parent))
from supervisor_cost import supervisor_cost

RING = Route("ring", [Arc("c", (3.0, 3.0), 2.5, -math.pi / 2, 2 * math.pi)])
KEY = bytes(range(32))
# CPU time of this process (user + system, so sendto's kernel work counts): on a shared machine
# wall time would also count the time other processes held the core.
cpu = time.process_time
SINKS = 4  # receiving sockets the CAV addresses are spread over (nobody reads them)


def profile(vid: int, rng: np.random.Generator) -> SpeedProfile:
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 4.0, 40))])
    v = rng.uniform(0.05, 0.3, t.size)
    v[0] = 0.0
    return SpeedProfile(vid, t, v, float(rng.uniform(0.0, RING.length)))


def sinks() -> list[socket.socket]:
    out = []
    for _ in range(SINKS):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        out.append(s)
    return out


def bench_core(n: int, ticks: int, key: bytes | None) -> dict[str, float]:
    rng = np.random.default_rng(1)
    rx = sinks()
    try:
        addrs = [s.getsockname() for s in rx]
        cavs = [
            CavSpec(i, "ring", RING, addrs[i % SINKS], profile(i, rng), key)
            for i in range(1, n + 1)
        ]
        core = MainframeCore(cavs)
        core.command(0.0, "arm")
        core.command(0.0, "start")
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.setblocking(False)
        tx.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
        sendto = tx.sendto
        poses = rng.uniform(0.0, 6.0, (n, 3))
        daemon_s = bare_s = pose_s = 0.0
        dropped = 0
        for k in range(ticks):
            now = 10.0 + 0.02 * k
            tp = cpu()
            for i in range(n):  # one motion-capture pose per CAV per tick (timed apart)
                core.on_pose(now, i + 1, poses[i, 0], poses[i, 1], poses[i, 2])
            t0 = cpu()
            out = core.tick(now, 1_765_000_000_000_000 + k * 20_000)
            for pkt, addr in zip(out.packets, out.addresses, strict=True):
                try:
                    sendto(pkt, addr)
                except BlockingIOError:
                    dropped += 1
            t1 = cpu()
            frozen = [bytes(p) for p in out.packets]  # the same bytes, for the bare loop
            t2 = cpu()
            for pkt, addr in zip(frozen, out.addresses, strict=True):
                try:
                    sendto(pkt, addr)
                except BlockingIOError:
                    dropped += 1
            t3 = cpu()
            if k >= 5:  # warm-up
                pose_s += t0 - tp
                daemon_s += t1 - t0
                bare_s += t3 - t2
        tx.close()
    finally:
        for s in rx:
            s.close()
    m = ticks - 5
    per_daemon = daemon_s / (m * n)
    per_bare = bare_s / (m * n)
    return {
        "n": n,
        "tick_ms": daemon_s / m * 1e3,
        "daemon_us": per_daemon * 1e6,
        "bare_us": per_bare * 1e6,
        "ratio": per_daemon / per_bare,
        "pps_capacity": 1.0 / per_daemon,
        "cavs_at_50hz": 0.02 / (daemon_s / m) * n,
        "dropped": dropped,
        "pose_us": pose_s / (m * n) * 1e6,
    }


def write_config(tmp: Path, n: int, key: bool) -> Path:
    rng = np.random.default_rng(2)
    scen = {
        "format": 1,
        "name": "bench-ring",
        "scale": 25,
        "floor": [6.0, 6.0],
        "limits": {
            "v_min": 2.0,
            "v_max": 8.33,
            "u_min": -3.0,
            "u_max": 3.0,
            "gamma": 2.5,
            "h": 0.5,
            "v_z": 7.0,
            "v_urban": 7.0,
        },
        "segments": [
            {
                "id": "c",
                "type": "arc",
                "center": [3.0, 3.0],
                "radius": 2.5,
                "start_deg": -90,
                "sweep_deg": 360,
            }
        ],
        "routes": [{"id": "ring", "segments": ["c"]}],
        "conflict_zones": [],
        "vehicles": [{"id": 1, "route": "ring", "s0": 0.0, "ego": False}],
    }
    (tmp / "ring.yaml").write_text(yaml.safe_dump(scen))
    (tmp / "profiles").mkdir()
    for i in range(1, n + 1):
        write_profile(tmp / "profiles" / f"vehicle-{i}.csv", profile(i, rng))
    if key:
        (tmp / "exp.key").write_text(KEY.hex())
        (tmp / "exp.key").chmod(0o600)
    return tmp / "ring.yaml"


async def bench_daemon(n: int, seconds: float, key: bool) -> dict[str, float]:
    rx = sinks()
    try:
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            write_config(tmp, n, key)
            cfg = {
                "scenario": "ring.yaml",
                "profiles": "profiles",
                "status_bind": "127.0.0.1:0",
                "control_socket": str(tmp / "ctl.sock"),
                "log_dir": "logs",
                "pose_source": {"type": "simulated"},
                "cavs": [
                    {
                        "id": i,
                        "route": "ring",
                        "address": f"127.0.0.1:{rx[i % SINKS].getsockname()[1]}",
                    }
                    for i in range(1, n + 1)
                ],
            }
            if key:
                cfg["key_file"] = "exp.key"
            else:
                cfg["insecure"] = True  # the unsigned figure, for comparison
            (tmp / "mainframe.yaml").write_text(yaml.safe_dump(cfg))
            daemon = MainframeDaemon(load_config(tmp / "mainframe.yaml"), echo_logs=False)
            task = asyncio.create_task(daemon.run())
            await daemon.ready.wait()
            daemon.core.command(time.monotonic(), "arm")
            daemon.core.command(time.monotonic(), "start")
            await asyncio.sleep(1.0)  # settle
            sent0, t0 = daemon.send_counts["sent"], time.monotonic()
            await asyncio.sleep(seconds)
            sent1, t1 = daemon.send_counts["sent"], time.monotonic()
            lat = daemon.lateness.samples()[-int(seconds * 50) :]
            daemon.request_stop()
            await task
    finally:
        for s in rx:
            s.close()
    p50, p99 = np.percentile(lat, [50, 99]) * 1e3
    return {
        "n": n,
        "pps": (sent1 - sent0) / (t1 - t0),
        "p50_ms": p50,
        "p99_ms": p99,
        "max_ms": float(lat.max() * 1e3),
        "skipped": daemon.lateness.skipped,
        "dropped": daemon.send_counts["dropped_buffer_full"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument(
        "--nice",
        type=int,
        default=0,
        help="niceness increment for the real-daemon runs (the systemd unit uses -10)",
    )
    args = ap.parse_args()
    ticks = 60 if args.quick else 250
    secs = 3.0 if args.quick else 10.0
    load = os.getloadavg()[0]
    print(f"mainframe benchmark ({os.cpu_count()} CPUs, load average {load:.2f} at start)")
    print("mainframe: core tick + sendto vs bare sendto (same bytes, same run), CPU time, HMAC on")
    print(
        f"{'CAVs':>6} {'tick ms':>8} {'µs/pkt':>7} {'bare µs':>8} {'ratio':>6} "
        f"{'pkts/s':>9} {'CAVs@50Hz':>10}"
    )
    for n in (100, 2000):
        r = bench_core(n, ticks, KEY)
        print(
            f"{n:>6} {r['tick_ms']:>8.2f} {r['daemon_us']:>7.2f} {r['bare_us']:>8.2f} "
            f"{r['ratio']:>6.2f} {r['pps_capacity']:>9.0f} {r['cavs_at_50hz']:>10.0f}"
        )
    print(f"  pose ingestion (core.on_pose): {r['pose_us']:.2f} µs per pose, not in µs/pkt")
    r = bench_core(2000, ticks, None)
    print(
        f"  (no HMAC, 2000 CAVs: {r['daemon_us']:.2f} µs/pkt, ratio {r['ratio']:.2f}, "
        f"{r['cavs_at_50hz']:.0f} CAVs at 50 Hz)"
    )
    print("mainframe: fleet supervisor per tick (CPU ms beyond the plain tick), live city")
    for n in (19, 100):
        r = supervisor_cost(n, 150 if args.quick else 500)
        print(
            f"{n:>6} CAVs: median {r['median_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms; ticks with "
            f"re-plans ({r['replan_ticks']:.0f} ticks, {r['replans']:.0f} re-plans): median "
            f"{r['replan_ms']:.3f} ms, worst {r['replan_max_ms']:.3f} ms"
        )
        print(
            f"{'':>6}       re-planning: {r['events']:.0f} events ({r['cars_per_event']:.1f} cars "
            f"each), median {r['event_ms']:.3f} ms per event, worst {r['event_max_ms']:.3f} ms; "
            f"{r['profiles']:.0f} closed-form profiles, {r['kept']:.0f} followed to their end"
        )
    if args.nice:
        os.nice(args.nice)
    print(f"mainframe: real asyncio daemon paced at 50 Hz for {secs:.0f} s, nice {os.nice(0)}")
    print(
        f"{'CAVs':>6} {'HMAC':>5} {'pkts/s':>9} {'late p50 ms':>12} {'p99 ms':>7} "
        f"{'max ms':>7} {'skipped':>8}"
    )
    # Three runs at 100 CAVs: on a shared machine one run's tail says more about the neighbours.
    for n, key in ((100, True), (100, True), (100, True), (2000, True)):
        d = asyncio.run(bench_daemon(n, secs, key))
        print(
            f"{n:>6} {'on' if key else 'off':>5} {d['pps']:>9.0f} {d['p50_ms']:>12.3f} "
            f"{d['p99_ms']:>7.3f} {d['max_ms']:>7.3f} {d['skipped']:>8}"
        )


if __name__ == "__main__":
    main()
