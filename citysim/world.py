"""The physical city for a real-time demo: one process that is every car's Nano, body and the
motion-capture system.

Each car's Nano is an emulated Nano behind its own real pty, so each client opens its serial
device exactly as on a car. The world moves every car with its Nano's wheel speed and servo
angle, captures the poses at 100 Hz on a fixed grid with noise and latency, and sends them to the
mainframe as a real Vicon Tracker UDP object stream: fixed-size zero-padded datagrams
(``vicon_block_size`` 256, 512 or 1024 bytes; a frame that does not fit is split across several),
or with ``vicon_object_per_port`` one object per datagram, the i-th car's to port + i. With
``natnet`` instead of ``vicon`` as the destination it sends OptiTrack Motive's NatNet stream
(``natnet_version``, ``natnet_up_axis``; rigid body id = vehicle id), to a multicast group too.
It records the true motion to ``truth.csv``. The scenario's human-driven cars (``driver: human``)
have no Nano and no pty: the world drives them with the driver model of ``udssc sim``
(citysim.world_humans) and captures them like any other car.

Run as ``python -m citysim.world SPEC.json``: SPEC names the scenario, the cars (id, start pose,
start position ``s0`` on the route, ``human`` for a human-driven one),
the Vicon destination, the time scale and the output directory. It writes ``ptys.json``
(vehicle id → device path, and the monotonic time of world t = 0) once the ptys exist, then
serves until SIGTERM or SIGINT. ``truth.csv`` rows are stamped in world time.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import random
import select
import signal
import socket
import sys
import time
import tty
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arduino_proto.codec import FrameDecoder
from arduino_proto.emulator import EmulatedNano
from citysim.faults import START_FILE, FaultSet, apply_motor, parse_fault
from citysim.mocap import MocapModel, SimulatedMocap
from citysim.vehicle import BicycleCar, CarGeometry
from citysim.world_humans import HumanDrivers
from cityspec.scenario import load_scenario
from mainframe.natnet import encode_natnet, yaw_quaternion
from mainframe.vicon import encode_vicon_blocks, encode_vicon_per_port

_POLL_S = 0.002  # s (wall), longest wait for serial bytes
_TRUTH_EVERY = 1  # motion-capture frames per truth.csv row
_MAX_CATCH_UP_S = 0.5  # s (world), longest stall whose missed frames are still captured


@dataclass
class _Port:
    vehicle_id: int
    master: int
    path: str
    nano: EmulatedNano | None
    car: BicycleCar


def _open_pty() -> tuple[int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    os.close(slave)
    os.set_blocking(master, False)
    return master, path


def _read(fd: int) -> bytes | None:
    """Bytes from the client; None while no client holds the slave open (EIO)."""
    try:
        return os.read(fd, 4096)
    except BlockingIOError:
        return b""
    except OSError as err:
        if err.errno == errno.EIO:
            return None
        raise


class World:
    """The cars and the capture system, on a clock running ``scale`` times real time."""

    def __init__(self, spec: dict[str, Any]) -> None:
        self.scale = float(spec.get("time_scale", 1.0))
        self.out = Path(spec["out_dir"])
        g = spec.get("geometry", {})
        geo = CarGeometry(
            wheelbase=g.get("wheelbase", 0.11),
            ref_from_rear=g.get("ref_from_rear", 0.055),
            length=g.get("length", 0.2),
            width=g.get("width", 0.1),
        )
        rng = random.Random(spec.get("seed", 0))
        self.ports: list[_Port] = []
        self.humans: HumanDrivers | None = None
        if any(c.get("human") for c in spec["cars"]):
            scenario = load_scenario(spec["scenario"])
            s0 = {int(c["id"]): float(c["s0"]) for c in spec["cars"] if "s0" in c}
            self.humans = HumanDrivers(
                scenario,
                {v.id: s0.get(v.id, v.s0) for v in scenario.vehicles},
                int(spec.get("seed", 0)),
                float(spec.get("duration", float("inf"))),
            )
        for car in spec["cars"]:
            if car.get("human"):
                continue
            master, path = _open_pty()
            body = BicycleCar.at_point(geo, *car["start"])
            self.ports.append(_Port(int(car["id"]), master, path, None, body))
        self.mocap = SimulatedMocap(
            MocapModel(latency=spec.get("mocap_latency", 0.005)), random.Random(rng.random())
        )
        pattern = spec.get("name_pattern", "cav{id:02d}")
        self.ids = sorted(int(c["id"]) for c in spec["cars"])
        self.names = {vid: pattern.format(id=vid) for vid in self.ids}
        self.natnet = "vicon" not in spec
        host, port = spec["natnet"] if self.natnet else spec["vicon"]
        self.vicon_addr = (host, int(port))
        major, minor = str(spec.get("natnet_version", "4.1")).split(".")
        self.natnet_version = (int(major), int(minor))
        self.up = str(spec.get("natnet_up_axis", "y"))
        self.block_size = int(spec.get("vicon_block_size", 512))
        self.per_port = bool(spec.get("vicon_object_per_port", False))
        self.port_of = {vid: int(port) + i for i, vid in enumerate(self.ids)}
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if self.natnet and 224 <= int(host.split(".")[0]) <= 239:
            iface = socket.inet_aton(str(spec.get("natnet_interface", "127.0.0.1")))
            self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, iface)
            self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        self._seed = rng
        self.stop = False
        self.frames_sent = 0
        self.faults = FaultSet([parse_fault(f) for f in spec.get("faults", [])])
        self._t_start: float | None = None  # world time of the experiment start, once known
        self._next_look = 0.0
        self.removed: set[int] = set()
        # Capture → DRIVE latency trace (bench/bench_realtime.py), off unless asked for.
        trace_dir = os.environ.get("UDSSC_LATENCY_TRACE")
        self.trace_dir = Path(trace_dir) if trace_dir else None
        self._captures: list[tuple[int, int, float, float, float]] = []
        self._drives: list[tuple[int, int, float]] = []
        self._trace_dec = {p.vehicle_id: FrameDecoder() for p in self.ports}

    def experiment_time(self, now: float) -> float | None:
        """s since the experiment start (read from the demo's start file), or None."""
        if self._t_start is None and (self.faults or self.humans) and now >= self._next_look:
            self._next_look = now + 0.05
            with contextlib.suppress(OSError, ValueError, KeyError):
                self._t_start = float(json.loads((self.out / START_FILE).read_text())["t_world"])
        return None if self._t_start is None else now - self._t_start

    def close(self) -> None:
        if self.trace_dir is not None:
            self._write_trace(self.trace_dir)
        for p in self.ports:
            with contextlib.suppress(OSError):
                os.close(p.master)
        self.sock.close()

    def now(self) -> float:
        """s, world time: real time × scale since the world started."""
        return (time.monotonic() - self._t0) * self.scale

    def run(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        tmp = self.out / "ptys.json.tmp"
        self._t0 = time.monotonic()
        ptys = {str(p.vehicle_id): p.path for p in self.ports}
        tmp.write_text(json.dumps({"t0_monotonic": self._t0, "ptys": ptys}))
        tmp.replace(self.out / "ptys.json")  # readers never see a partial file
        last = 0.0
        masters = {p.master: p for p in self.ports}
        with open(self.out / "truth.csv", "w") as truth:
            truth.write("t,id,x,y,theta,v\n")
            while not self.stop:
                # A pty no client holds open reads as ready (EIO) at once: those are polled
                # once per pass instead of selected, or the world would spin.
                live = [m for m, p in masters.items() if p.nano is not None]
                ready, _, _ = select.select(live, [], [], _POLL_S)
                now = self.now()
                t_exp = self.experiment_time(now)
                for p in self.ports:
                    data = _read(p.master) if p.master in ready or p.nano is None else b""
                    if self.faults and data and self.faults.car("serial", p.vehicle_id, t_exp):
                        data = b""  # the Nano's link is silent both ways
                    if data is None:
                        p.nano = None  # unplugged: a new one boots on the next open
                        continue
                    if p.nano is None:
                        if not data:
                            continue
                        p.nano = EmulatedNano(now, seed=self._seed.randrange(1 << 30))
                    if data:
                        p.nano.receive(data, now)
                        if self.trace_dir is not None:
                            self._trace_drives(p.vehicle_id, data)
                    if self.faults:
                        apply_motor(p.nano, self.faults.speed_factor(p.vehicle_id, t_exp))
                    out = p.nano.advance(now)
                    if out and self.faults.car("serial", p.vehicle_id, t_exp):
                        out = b""
                    if out:
                        with contextlib.suppress(BlockingIOError):
                            os.write(p.master, out)
                if now - self.mocap.next_capture > _MAX_CATCH_UP_S:
                    self.mocap.skip(now - _MAX_CATCH_UP_S)
                # Step the bodies to each capture instant on the grid, so a frame holds the
                # poses at its own time, then on to now. Removed and occluded cars are not seen.
                while self.mocap.next_capture <= now:
                    tc = max(self.mocap.next_capture, last)
                    self._step(tc - last, t_exp)
                    last = tc
                    poses = {p.vehicle_id: p.car.pose() for p in self.ports}
                    speeds = {p.vehicle_id: p.car.v for p in self.ports}
                    if self.humans is not None:
                        poses.update(self.humans.poses())
                        speeds.update(self.humans.speeds())
                    seen = {
                        v: pose
                        for v, pose in poses.items()
                        if v not in self.removed and not self.faults.car("occlude", v, t_exp)
                    }
                    self.mocap.capture(tc, seen)
                    if self.mocap.frame % _TRUTH_EVERY == 0:
                        for vid, (x, y, th) in poses.items():
                            if vid in self.removed:  # far off the floor
                                x, y = -100.0 - 10.0 * vid, -100.0
                            truth.write(
                                f"{tc:.4f},{vid},{x:.5f},{y:.5f},{th:.5f},{speeds[vid]:.4f}\n"
                            )
                self._step(now - last, t_exp)
                last = now
                self._send_due(now)
        self.close()

    def _step(self, dt: float, t_exp: float | None) -> None:
        if dt <= 0.0:
            return
        for p in self.ports:
            if self.faults and self.faults.removed(p.vehicle_id, t_exp):
                self.removed.add(p.vehicle_id)  # lifted off the floor for good
            if p.nano is not None and p.vehicle_id not in self.removed:
                p.car.step(dt, p.nano.wheel_speed, p.nano.steer_angle)
        if self.humans is not None:
            if self.faults:
                for vid in self.humans.cars:
                    if self.faults.removed(vid, t_exp):
                        self.removed.add(vid)
            cavs = {p.vehicle_id: (*p.car.pose()[:2], p.car.v) for p in self.ports}
            self.humans.advance(self.now(), dt, t_exp, cavs, self.removed)

    def _send_due(self, now: float) -> None:
        samples = self.mocap.due(now)
        frames: dict[int, list[Any]] = {}
        for s in samples:  # several frames are due at once after a stall
            frames.setdefault(s.frame, []).append(s)
        host = self.vicon_addr[0]
        if self.trace_dir is not None:
            t0, scale = self._t0, self.scale
            self._captures += [(s.vehicle_id, s.frame, t0 + s.t / scale, s.x, s.y) for s in samples]
        for frame, group in frames.items():
            if self.natnet:
                self._send_natnet(frame, group)
                continue
            objects = [
                (self.names[s.vehicle_id], s.x * 1000.0, s.y * 1000.0, 0.0, 0.0, 0.0, s.theta)
                for s in group
            ]
            if self.per_port:
                datagrams = encode_vicon_per_port(frame, objects, self.block_size)
                addrs = [(host, self.port_of[s.vehicle_id]) for s in group]
            else:
                datagrams = encode_vicon_blocks(frame, objects, self.block_size)
                addrs = [self.vicon_addr] * len(datagrams)
            for data, addr in zip(datagrams, addrs, strict=True):
                with contextlib.suppress(OSError):
                    self.sock.sendto(data, addr)
            self.frames_sent += 1

    def _send_natnet(self, frame: int, group: list[Any]) -> None:
        bodies = []
        for s in group:
            pos = (s.x, s.y, 0.0) if self.up == "z" else (s.x, 0.0, -s.y)
            bodies.append((s.vehicle_id, *pos, *yaw_quaternion(s.theta, self.up), True))
        data = encode_natnet(frame, bodies, self.natnet_version, timestamp=group[0].t)
        with contextlib.suppress(OSError):
            self.sock.sendto(data, self.vicon_addr)
        self.frames_sent += 1

    def _trace_drives(self, vehicle_id: int, data: bytes) -> None:
        t = time.monotonic()
        for f in self._trace_dec[vehicle_id].feed(data):
            self._drives.append((vehicle_id, f.seq, t))

    def _write_trace(self, d: Path) -> None:
        """captures.csv (capture instants, CLOCK_MONOTONIC s) and drives.csv (when each Nano
        received each frame from its client)."""
        d.mkdir(parents=True, exist_ok=True)
        with (d / "captures.csv").open("w") as f:
            f.write("id,frame,t_capture,x,y\n")
            f.writelines(f"{v},{n},{t:.6f},{x:.6f},{y:.6f}\n" for v, n, t, x, y in self._captures)
        with (d / "drives.csv").open("w") as f:
            f.write("id,seq,t_receive\n")
            f.writelines(f"{v},{s},{t:.6f}\n" for v, s, t in self._drives)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m citysim.world SPEC.json", file=sys.stderr)
        return 2
    world = World(json.loads(Path(args[0]).read_text()))

    def _stop(signum: int, frame: object) -> None:
        world.stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    world.run()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
