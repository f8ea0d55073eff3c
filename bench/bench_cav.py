"""CAV client benchmark: the cost of one 50 Hz control step and memory growth over 10^6 steps.

One step = decode one trajectory packet (41-sample horizon) + decode one Nano telemetry frame +
CavCore.step (pose estimate, projection, errors, both controllers, failsafe table, DRIVE frame
encode; status every 5th and log row every 2-3rd step). Packets are encoded outside the timed
region (that is the mainframe's cost). Goal: median ≤ 50 µs (a Pi 3B is about 10× slower and the
step budget is 20 ms); zero memory growth.

    .venv/bin/python bench/bench_cav.py [--steps 1000000]
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import math
import os
import socket
import statistics
import time
import tracemalloc
from pathlib import Path

from arduino_proto import Telemetry, encode_frame
from arduino_proto.emulator import EmulatedNano
from cav_client import native
from cav_client.core import CavCore
from cityspec.scenario import load_scenario
from cityspec.track import Arc, Line, Route
from cityspec.wire import Mode, Trajectory, encode_trajectory

ROOT = Path(__file__).resolve().parent.parent
SPEED = 0.28
PERIOD = 0.02


def _route() -> tuple[Route, str]:
    path = ROOT / "scenarios" / "udssc.yaml"
    if path.exists():
        sc = load_scenario(path)
        return sc.routes[sc.vehicle_by_id(2).route], f"{path.name} vehicle 2"
    segs = [
        Line("s", (1.5, 0.5), (3.5, 0.5)),
        Arc("e", (3.5, 1.5), 1.0, -math.pi / 2, math.pi),
        Line("n", (3.5, 2.5), (1.5, 2.5)),
        Arc("w", (1.5, 1.5), 1.0, math.pi / 2, math.pi),
    ]
    return Route("oval", segs), "a 10.3 m oval"


class Feed:
    """Packets and telemetry of a car that tracks perfectly at constant speed."""

    def __init__(self, route: Route) -> None:
        self.route = route
        self.seq = 0
        self.ds = tuple(SPEED * 0.05 * k for k in range(41))
        self.v = (SPEED,) * 41
        tel = Telemetry(1, 0, round(SPEED * 1000), 7800, 80, 0, 120, 3, 0, 0, 0)
        self.telemetry = encode_frame(tel, 1)

    def packet(self, t: float) -> bytes:
        self.seq += 1
        s = 0.3 + SPEED * t
        x, y, th = self.route.pose_at(s - SPEED * 0.01)
        msg = Trajectory(
            vehicle_id=2, seq=self.seq, tx_us=int(t * 1e6) + 1, t_us=int(t * 1e6), epoch=1,
            mode=Mode.RUN, pose_valid=True, x=x, y=y, theta=th, pose_age_us=10_000,
            route=self.route.id, s=s, v=SPEED, start_x=0.0, start_y=0.0, start_theta=0.0,
            period_us=50_000, horizon_ds=self.ds, horizon_v=self.v,
        )  # fmt: skip
        return encode_trajectory(msg)


def _rss_kib() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


def run(steps: int) -> None:
    route, where = _route()
    core = CavCore(2, route)
    feed = Feed(route)
    # The link-up handshake (HELLO, VERSION, CONFIGURE, ACK) with an emulated Nano.
    nano = EmulatedNano(0.0)
    nano.receive(core.link_up(0.0), 0.0)
    core.serial_in(nano.advance(0.005), 0.005)
    nano.receive(core.step(0.01).serial, 0.01)
    core.serial_in(nano.advance(0.015), 0.015)
    assert core.nano_link.ready
    ns = time.perf_counter_ns
    cpu_ns = time.thread_time_ns
    t = 0.0
    cpu: list[int] = []

    step_only: list[int] = []

    def one(record: list[int] | None) -> None:
        nonlocal t
        t += PERIOD
        pkt = feed.packet(t)
        # The CPU clock (a ~0.5 µs system call here) is read outside the wall-clock window.
        c0, t0 = cpu_ns(), ns()
        core.packet(pkt, t)
        t1 = ns()
        core.serial_in(feed.telemetry, t)
        t2 = ns()
        core.step(t)
        if record is not None:
            t3, c1 = ns(), cpu_ns()
            record.append(t3 - t0)
            cpu.append(c1 - c0)
            step_only.append(t1 - t0 + t3 - t2)  # the step: packet decode … frame encode

    for _ in range(2000):  # warm up, reach TRACK
        one(None)
    assert core.state.name == "TRACK", core.state
    gc.collect()
    samples: list[int] = []
    for _ in range(50_000):
        one(samples)
    samples.sort()
    cpu.sort()
    med = statistics.median(samples) / 1000
    p99 = samples[int(0.99 * len(samples))] / 1000
    load = os.getloadavg()[0]
    print(f"route: {where}; state after warm-up: {core.state.name}; "
          f"load average {load:.1f} on {os.cpu_count()} CPUs")  # fmt: skip
    print(f"client: {native.describe()}")
    step_only.sort()
    s_med = statistics.median(step_only) / 1000
    s_p99 = step_only[int(0.99 * len(step_only))] / 1000
    print(f"control step (packet decode, errors, both controllers, failsafes, frame encode), "
          f"wall: median {s_med:.1f} µs, p99 {s_p99:.1f} µs  (goal: median ≤ 50 µs)")  # fmt: skip
    print(f"the same + telemetry decode, wall: median {med:.1f} µs, "
          f"p99 {p99:.1f} µs, max {samples[-1] / 1000:.1f} µs")  # fmt: skip
    print(f"the same + telemetry decode, CPU: median {statistics.median(cpu) / 1000:.1f} µs, "
          f"p99 {cpu[int(0.99 * len(cpu))] / 1000:.1f} µs")  # fmt: skip
    parts = _parts(core, feed, t)
    print("  of which: " + ", ".join(f"{k} {v:.1f} µs" for k, v in parts.items()))

    # tracemalloc over 10^5 steps: bytes still allocated afterwards
    gc.collect()
    tracemalloc.start()
    for _ in range(1000):
        one(None)
    gc.collect()
    before, _ = tracemalloc.get_traced_memory()
    for _ in range(100_000):
        one(None)
    gc.collect()
    after, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"tracemalloc over 100000 steps: {after - before:+d} bytes retained "
          f"(peak {peak / 1024:.0f} KiB)")  # fmt: skip

    gc.collect()
    rss0 = _rss_kib()
    start = time.process_time()
    for _ in range(steps):
        one(None)
    cpu = time.process_time() - start
    gc.collect()
    rss1 = _rss_kib()
    print(f"RSS over {steps} steps: {rss0} KiB → {rss1} KiB ({rss1 - rss0:+d} KiB); "
          f"{cpu / steps * 1e6:.1f} µs CPU per step incl. packet encode; "
          f"state {core.state.name}, lateral {core.lateral * 1e3:.3f} mm")  # fmt: skip
    print(f"reference, bare Python sendto of 400 bytes in this run: {_sendto_us():.2f} µs "
          "(about 2 µs on an idle machine of this kind)")  # fmt: skip


def _sendto_us() -> float:
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx,
    ):
        rx.bind(("127.0.0.1", 0))
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 16)
        addr = rx.getsockname()
        data = bytes(400)
        xs = []
        for _ in range(20):
            t0 = time.perf_counter()
            for _ in range(500):
                tx.sendto(data, addr)
            xs.append((time.perf_counter() - t0) / 500 * 1e6)
            rx.setblocking(False)
            with contextlib.suppress(BlockingIOError):
                while True:
                    rx.recv(2048)
        return statistics.median(xs)


def _parts(core: CavCore, feed: Feed, t: float) -> dict[str, float]:
    """Median wall time of each part, measured separately on the same core."""
    ns = time.perf_counter_ns
    out: dict[str, list[int]] = {"packet decode": [], "telemetry decode": [], "core.step": []}
    for _ in range(20_000):
        t += PERIOD
        pkt = feed.packet(t)
        a = ns()
        core.packet(pkt, t)
        b = ns()
        core.serial_in(feed.telemetry, t)
        c = ns()
        core.step(t)
        d = ns()
        out["packet decode"].append(b - a)
        out["telemetry decode"].append(c - b)
        out["core.step"].append(d - c)
    return {k: statistics.median(v) / 1000 for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    run(ap.parse_args().steps)


if __name__ == "__main__":
    main()
