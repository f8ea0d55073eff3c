"""Configs for a real-time demo run: free loopback ports, then the mainframe's YAML, one client
YAML per car and the world's JSON spec, all in ``RUN/config``. They are the same files a lab
writes by hand (examples/), so the demo exercises the real config loaders."""

from __future__ import annotations

import json
import math
import socket
import tempfile
from dataclasses import dataclass
from pathlib import Path

import yaml

from cityspec.profiles import SpeedProfile, write_profile
from cityspec.scenario import Scenario
from cityspec.wire_auth import write_key

LOOPBACK = "127.0.0.1"


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct UDP ports on 127.0.0.1 that were free a moment ago."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((LOOPBACK, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@dataclass(frozen=True)
class DemoLayout:
    """Where everything of one demo run lives."""

    run_dir: Path
    """RUN"""
    config_dir: Path
    """RUN/config: the generated configs"""
    profile_dir: Path
    """RUN/profiles: the speed profiles replayed"""
    mainframe_config: Path
    """RUN/config/mainframe.yaml"""
    mainframe_logs: Path
    """RUN/mainframe: poses.csv, status.csv, mainframe.jsonl"""
    cav_configs: dict[int, Path]
    """vehicle id → RUN/config/cav-ID.yaml (the CAVs only: a human-driven car has no client)"""
    cav_logs: Path
    """RUN/cav: the clients' CSV logs"""
    world_spec: Path
    """RUN/config/world.json"""
    world_dir: Path
    """RUN/world: ptys.json and truth.csv"""
    control_socket: Path
    """the mainframe's control socket"""
    process_logs: Path
    """RUN/proc: each process's stdout and stderr"""


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the control desk's)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        port: int = s.getsockname()[1]
        return port


def write_configs(
    scenario: Scenario,
    profiles: dict[int, SpeedProfile],
    run_dir: Path,
    time_scale: float = 1.0,
    seed: int = 0,
    desk_port: int | None = None,
    duration: float = float("inf"),
) -> DemoLayout:
    """Write the profiles, the mainframe config and the world spec of a run. The client configs
    follow once the world has opened the ptys (``write_cav_configs``). The world drives the
    human-driven cars for ``duration`` s of experiment time, then brings them to rest."""
    run_dir = run_dir.resolve()
    cfg = run_dir / "config"
    prof_dir = run_dir / "profiles"
    for d in (cfg, prof_dir, run_dir / "proc", run_dir / "cav", run_dir / "world"):
        d.mkdir(parents=True, exist_ok=True)
    # Authenticated like a lab fleet: one fresh key per car (0600), in RUN/keys.
    key_dir = run_dir / "keys"
    key_dir.mkdir(mode=0o700, exist_ok=True)
    cavs = [v for v in scenario.vehicles if not v.human]
    for v in cavs:
        key = key_dir / f"cav-{v.id}.key"
        key.unlink(missing_ok=True)
        write_key(key)
    for vid, prof in profiles.items():
        write_profile(prof_dir / f"vehicle-{vid}.csv", prof)
    ids = [v.id for v in cavs]
    ports = free_udp_ports(len(ids) + 2)
    status_port, vicon_port, cav_ports = ports[0], ports[1], ports[2:]
    address = dict(zip(ids, cav_ports, strict=True))
    # AF_UNIX paths are limited to 107 bytes, so the socket lives in a private directory of this
    # user under /tmp (the daemon refuses a directory anyone else can write), not in RUN.
    sock = Path(tempfile.mkdtemp(prefix="udssc-demo-")) / "mainframe.sock"
    layout = DemoLayout(
        run_dir=run_dir,
        config_dir=cfg,
        profile_dir=prof_dir,
        mainframe_config=cfg / "mainframe.yaml",
        mainframe_logs=run_dir / "mainframe",
        cav_configs={vid: cfg / f"cav-{vid}.yaml" for vid in ids},
        cav_logs=run_dir / "cav",
        world_spec=cfg / "world.json",
        world_dir=run_dir / "world",
        control_socket=sock,
        process_logs=run_dir / "proc",
    )
    mainframe = {
        "scenario": str(Path(scenario.path).resolve()),
        "profiles": str(prof_dir),
        "end_of_profile": "hold_speed",
        # A 1 ms busy-wait before each tick absorbs epoll's whole-ms rounding; the demo runs the
        # mainframe at SCHED_FIFO where it may, so that is 5 % of a core, not a scheduling race.
        "spin_ms": 1,
        "key_dir": str(key_dir),
        "status_bind": f"{LOOPBACK}:{status_port}",
        "control_socket": str(sock),
        "log_dir": str(layout.mainframe_logs),
        # The world sends a Tracker-framed stream (512-byte blocks, 100 Hz, 5 ms latency).
        "pose_source": {
            "type": "vicon_udp",
            "bind": f"{LOOPBACK}:{vicon_port}",
            "sources": [LOOPBACK],
            "frame_rate_hz": 100,
            "latency_ms": 5,
        },
        # A human-driven car (driver: human in the scenario) is listed with no address: the
        # mainframe tracks it by motion capture and never sends it a packet.
        "cavs": [
            {"id": v.id, "address": f"{LOOPBACK}:{address[v.id]}"}
            if v.id in address
            else {"id": v.id}
            for v in scenario.vehicles
        ],
    }
    if desk_port is not None:
        mainframe["desk"] = {"bind": f"{LOOPBACK}:{desk_port}"}
    layout.mainframe_config.write_text(
        "# Generated by `udssc demo` for one run.\n" + yaml.safe_dump(mainframe, sort_keys=False)
    )
    world = {
        "out_dir": str(layout.world_dir),
        "scenario": str(Path(scenario.path).resolve()),
        "duration": duration,
        "time_scale": time_scale,
        "seed": seed,
        "vicon": [LOOPBACK, vicon_port],
        "vicon_block_size": 512,
        "geometry": {
            "wheelbase": scenario.vehicle.wheelbase,
            "ref_from_rear": scenario.vehicle.wheelbase / 2.0,
            "length": scenario.vehicle.length,
            "width": scenario.vehicle.width,
        },
        "cars": [
            {
                "id": v.id,
                "start": list(scenario.routes[v.route].pose_at(profiles[v.id].s0)),
                "s0": profiles[v.id].s0,
                **({"human": True} if v.human else {}),
            }
            for v in scenario.vehicles
        ],
    }
    layout.world_spec.write_text(json.dumps(world, indent=1))
    return layout


def write_cav_configs(scenario: Scenario, layout: DemoLayout, ptys: dict[int, str]) -> None:
    """One client config per car; ``ptys`` maps vehicle id → its Nano's serial device."""
    status_port, cav_ports = ports_of(layout)
    for v in scenario.vehicles:
        if v.human:
            continue
        cav = {
            "vehicle_id": v.id,
            "scenario": str(Path(scenario.path).resolve()),
            "mainframe": {"host": LOOPBACK, "port": status_port},
            "listen": {"host": LOOPBACK, "port": cav_ports[v.id]},
            "key_file": str(layout.run_dir / "keys" / f"cav-{v.id}.key"),
            "serial": {"url": ptys[v.id], "baudrate": 115200},
            "geometry": {
                "wheelbase": scenario.vehicle.wheelbase,
                "max_steer_deg": round(math.degrees(scenario.vehicle.max_steer), 6),
            },
            "log_dir": str(layout.cav_logs),
            # the emulated cars steer and measure exactly: nothing to calibrate (preflight)
            "calibrated": "emulated car",
        }
        layout.cav_configs[v.id].write_text(
            "# Generated by `udssc demo` for one run.\n" + yaml.safe_dump(cav, sort_keys=False)
        )


def ports_of(layout: DemoLayout) -> tuple[int, dict[int, int]]:
    """(status port, vehicle id → listen port) read back from the mainframe config."""
    data = yaml.safe_load(layout.mainframe_config.read_text())
    status = int(data["status_bind"].rsplit(":", 1)[1])
    return status, {
        int(c["id"]): int(c["address"].rsplit(":", 1)[1]) for c in data["cavs"] if "address" in c
    }
