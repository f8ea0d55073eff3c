"""The daemon's YAML config (examples/mainframe.yaml). Relative paths are relative to the config
file's directory. Every problem raises ConfigError naming the file and the key."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cityspec.errors import ConfigError
from cityspec.profiles import load_profiles
from cityspec.scenario import DRIVERS, Scenario, VehicleSpec, load_scenario
from cityspec.wire_auth import load_key
from mainframe.control import SUN_PATH_MAX
from mainframe.core import CavSpec, CoreSettings
from mainframe.live import cruise_profiles
from mainframe.natnet import DEFAULT_PORT as NATNET_PORT
from mainframe.pose_config import MOCAP_KEYS, MocapSettings, parse_mocap, parse_pose_checks
from mainframe.vicon import DEFAULT_PORT

POSE_SOURCES = ("vicon_udp", "natnet", "simulated", "datastream")
END_OF_PROFILE = {"hold_speed": "hold", "stop": "stop"}
DEFAULT_CONTROL_SOCKET = "/run/udssc/mainframe.sock"
_TOP = {
    "scenario",
    "profiles",
    "end_of_profile",
    "stop_decel",
    "rate_hz",
    "horizon_s",
    "sample_period_ms",
    "pose_max_age_ms",
    "link_timeout_ms",
    "key_file",
    "key_dir",
    "insecure",
    "status_bind",
    "control_socket",
    "log_dir",
    "pose_source",
    "cavs",
    "stop_burst",
    "spin_ms",
    "record",
    "desk",
    "foxglove",
    "pose_checks",
    "supervisor",
}
_REQUIRED = {"scenario", "status_bind", "log_dir", "cavs"}


@dataclass(frozen=True)
class PoseSourceConfig:
    """Where poses come from."""

    type: str
    """'vicon_udp' (Tracker UDP object stream), 'natnet' (OptiTrack Motive), 'simulated'
    (pushed in-process), 'datastream' (Vicon DataStream SDK)"""
    bind: tuple[str, int] = ("0.0.0.0", DEFAULT_PORT)
    """(host, port) the vicon_udp listener binds"""
    server: str = "localhost:801"
    """host:port of the Vicon DataStream server (datastream)"""
    objects: dict[str, int] = field(default_factory=dict)
    """Vicon object name → vehicle id (names not listed fall back to ``name_pattern``)"""
    name_pattern: str = "cav{id:02d}"
    """str.format pattern giving each configured vehicle's object name"""
    mocap: MocapSettings = field(default_factory=MocapSettings)
    """UDP motion capture: sender addresses, ports, frame rate, map frame, offsets"""
    interface: str | None = None
    """network interface the vicon_udp listener receives on (e.g. 'eth1'); None: any"""

    def name_map(self, vehicle_ids: list[int]) -> dict[str, int]:
        """Object name → vehicle id for the configured fleet."""
        out = {self.name_pattern.format(id=v): v for v in vehicle_ids}
        out.update(self.objects)
        return out


@dataclass(frozen=True)
class MainframeConfig:
    """A validated config."""

    path: Path
    """the config file"""
    scenario: Scenario
    """the loaded scenario"""
    live: bool
    """True without ``profiles``: the cars cruise and are coordinated live"""
    supervise: bool
    """run the fleet supervisor (``supervisor: false`` streams every plan unchanged)"""
    cavs: tuple[CavSpec, ...]
    """the fleet, in config order"""
    core: CoreSettings
    """timing and safety parameters"""
    status_bind: tuple[str, int]
    """(host, port) of the UDP socket that sends trajectories and receives status"""
    control_socket: Path
    """AF_UNIX path of the control socket"""
    log_dir: Path
    """directory for mainframe.jsonl, poses.csv and status.csv"""
    pose_source: PoseSourceConfig
    """pose source"""
    stop_burst: int = 5
    """ticks of STOP packets sent to every CAV on shutdown"""
    spin_s: float = 0.003
    """s before each tick deadline spent spinning instead of sleeping (0: sleep only)"""
    insecure: bool = False
    """True: the config allows CAVs without a key (unauthenticated); logged loudly at start"""
    record: bool = True
    """write LOG_DIR/recording.mcap (needs the desk extra)"""
    desk_bind: tuple[str, int] | None = None
    """(host, port) of the control desk's web server; None = no desk"""
    foxglove_bind: tuple[str, int] | None = None
    """(host, port) of a live Foxglove WebSocket server; None = none"""
    profile_dir: Path | None = None
    """the profile directory the fleet's profiles came from (recorded with the run)"""


def parse_address(text: Any, file: str, where: str, bind: bool = False) -> tuple[str, int]:
    """'host:port' (or '[v6]:port') → (host, port); a bind address may use port 0 (any)."""
    if not isinstance(text, str) or ":" not in text:
        raise ConfigError(f"expected 'host:port', got {text!r}", file=file, where=where)
    host, _, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not host or not (0 if bind else 1) <= p < 65536:
        raise ConfigError(
            f"expected 'host:port' with a port 1..65535, got {text!r}", file=file, where=where
        )
    return host, p


class _Check:
    def __init__(self, file: str, base: Path) -> None:
        self.file, self.base = file, base

    def fail(self, where: str, msg: str) -> ConfigError:
        return ConfigError(msg, file=self.file, where=where)

    def number(
        self, node: dict[str, Any], key: str, default: float, lo: float, hi: float, where: str = ""
    ) -> float:
        val = node.get(key, default)
        if isinstance(val, bool) or not isinstance(val, int | float) or not lo <= val <= hi:
            raise self.fail(where + key, f"expected a number in [{lo:g}, {hi:g}], got {val!r}")
        return float(val)

    def path(self, val: Any, where: str) -> Path:
        if not isinstance(val, str) or not val:
            raise self.fail(where, f"expected a path, got {val!r}")
        p = Path(os.path.expanduser(val))
        return p if p.is_absolute() else self.base / p

    def keys(self, node: Any, where: str, allowed: set[str], required: set[str]) -> dict:
        if not isinstance(node, dict):
            raise self.fail(where, f"expected a mapping, got {type(node).__name__}")
        for k in node:
            if k not in allowed:
                raise self.fail(f"{where}.{k}" if where else str(k), "unknown key")
        for k in sorted(required - set(node)):
            raise self.fail(f"{where}.{k}" if where else k, "missing")
        return node


def load_config(
    path: str | os.PathLike[str], profiles_override: Path | None = None
) -> MainframeConfig:
    p = Path(path)
    file = str(p)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as err:
        raise ConfigError(f"cannot read config: {err.strerror}", file=file) from None
    except UnicodeDecodeError:
        raise ConfigError("cannot read config: not UTF-8 text", file=file) from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        raise ConfigError(
            "invalid YAML", file=file, where=f"line {mark.line + 1}" if mark else None
        ) from None
    except RecursionError:
        raise ConfigError("invalid YAML: nested too deeply", file=file) from None
    c = _Check(file, p.resolve().parent)
    top = c.keys(data, "", _TOP, _REQUIRED)
    scenario = load_scenario(c.path(top["scenario"], "scenario"))
    eop = top.get("end_of_profile", "hold_speed")
    if eop not in END_OF_PROFILE:
        raise c.fail("end_of_profile", f"expected hold_speed or stop, got {eop!r}")
    decel = c.number(top, "stop_decel", 0.12, 1e-3, 10.0)
    prof_dir = profiles_override or (
        c.path(top["profiles"], "profiles") if top.get("profiles") is not None else None
    )
    live = prof_dir is None  # no plan: cruise and coordinate live (mainframe.live)
    supervise = top.get("supervisor", True)
    if not isinstance(supervise, bool):
        raise c.fail("supervisor", f"expected true or false, got {supervise!r}")
    if live and not supervise:
        raise c.fail("supervisor", "without profiles the supervisor coordinates the fleet")
    if prof_dir is None:
        profiles = cruise_profiles(scenario)
    elif not prof_dir.is_dir():
        raise c.fail(
            "profiles",
            f"{prof_dir} is not a directory (make one with `udssc plan`, or pass --profiles DIR)",
        )
    else:
        # A file without an s column starts at the scenario's s0, never silently at 0.
        s0 = {v.id: v.s0 for v in scenario.vehicles}
        profiles = load_profiles(prof_dir, END_OF_PROFILE[eop], decel, s0)  # type: ignore[arg-type]
    core = CoreSettings(
        rate_hz=c.number(top, "rate_hz", 50.0, 1.0, 1000.0),
        horizon_s=c.number(top, "horizon_s", 2.0, 0.1, 10.0),
        sample_period_s=c.number(top, "sample_period_ms", 50.0, 5.0, 1000.0) / 1e3,
        pose_max_age_s=c.number(top, "pose_max_age_ms", 100.0, 1.0, 10_000.0) / 1e3,
        link_timeout_s=c.number(top, "link_timeout_ms", 500.0, 10.0, 60_000.0) / 1e3,
        pose_checks=parse_pose_checks(c.fail, top.get("pose_checks", {}), scenario.floor),
    )
    if round(core.horizon_s / core.sample_period_s) + 1 > 100:
        raise c.fail("sample_period_ms", "the horizon would need more than 100 samples")
    default_key = load_key(c.path(top["key_file"], "key_file")) if top.get("key_file") else None
    key_dir = c.path(top["key_dir"], "key_dir") if top.get("key_dir") else None
    insecure = top.get("insecure", False)
    if not isinstance(insecure, bool):
        raise c.fail("insecure", f"expected true or false, got {insecure!r}")
    if not isinstance(top["cavs"], list) or not top["cavs"]:
        raise c.fail("cavs", "expected a non-empty list")
    cavs: list[CavSpec] = []
    seen: set[int] = set()
    for i, node in enumerate(top["cavs"]):
        w = f"cavs[{i}]"
        c.keys(node, w, {"id", "address", "route", "key_file", "driver"}, {"id"})
        vid = node["id"]
        if isinstance(vid, bool) or not isinstance(vid, int) or not 0 < vid < 65536:
            raise c.fail(f"{w}.id", f"expected an integer 1..65535, got {vid!r}")
        if vid in seen:
            raise c.fail(f"{w}.id", f"duplicate vehicle id {vid}")
        seen.add(vid)
        spec = next((v for v in scenario.vehicles if v.id == vid), None)
        human = _driver(c, node, w, vid, spec, scenario.path)
        route_id = node.get("route")
        if route_id is None:
            if spec is None:
                raise c.fail(f"{w}.route", f"vehicle {vid} is not in the scenario; give a route")
            route_id = spec.route
        if route_id not in scenario.routes:
            raise c.fail(
                f"{w}.route",
                f"unknown route {route_id!r} (scenario has {', '.join(scenario.routes)})",
            )
        if len(str(route_id).encode("ascii", "replace")) > 16:
            raise c.fail(f"{w}.route", "route ids on the wire are at most 16 ASCII bytes")
        profile = profiles.get(vid)
        if profile is None and human and spec is not None:
            profile = cruise_profiles(scenario)[vid]  # never sent: it only places the car
        if profile is None:
            if prof_dir is None:
                raise c.fail(f"{w}.id", f"vehicle {vid} has no start position in the scenario")
            raise c.fail(f"{w}.id", f"no profile vehicle-{vid}.csv in {prof_dir}")
        key: bytes | None = None  # a human car: nothing is sent to it or taken from it
        if human:
            key = None
        elif node.get("key_file"):
            key = load_key(c.path(node["key_file"], f"{w}.key_file"))
        elif key_dir is not None:
            key = load_key(key_dir / f"cav-{vid}.key")
        else:
            key = default_key
        if key is None and not insecure and not human:
            raise c.fail(
                f"{w}.key_file",
                f"no key for vehicle {vid}: give key_dir or cavs[].key_file "
                "(udssc-mainframe keygen FILE), or set insecure: true to run unauthenticated",
            )
        address = None if human else parse_address(node["address"], file, f"{w}.address")
        cavs.append(
            CavSpec(vid, route_id, scenario.routes[route_id], address, profile, key, human=human)
        )
    return MainframeConfig(
        path=p,
        scenario=scenario,
        live=live,
        supervise=supervise,
        cavs=tuple(cavs),
        core=core,
        status_bind=parse_address(top["status_bind"], file, "status_bind", bind=True),
        control_socket=_socket_path(c, top.get("control_socket", DEFAULT_CONTROL_SOCKET)),
        log_dir=c.path(top["log_dir"], "log_dir"),
        pose_source=_pose_source(c, top.get("pose_source", {"type": "vicon_udp"})),
        stop_burst=int(c.number(top, "stop_burst", 5, 1, 500)),
        spin_s=c.number(top, "spin_ms", 3.0, 0.0, 10.0) / 1e3,
        insecure=insecure,
        **_observers(c, top),
        profile_dir=prof_dir,
    )


def _driver(
    c: _Check, node: dict[str, Any], w: str, vid: int, spec: VehicleSpec | None, scenario: str
) -> bool:
    """True for a human-driven car. The driver is the scenario's (``driver: human``) or, for a
    car the scenario does not list, ``cavs[].driver``; where both say it they must agree. A
    human-driven car has no client: no address, no key. A CAV needs its address."""
    given = node.get("driver")
    if given is not None and given not in DRIVERS:
        raise c.fail(f"{w}.driver", f"expected one of {', '.join(DRIVERS)}, got {given!r}")
    if given is not None and spec is not None and given != spec.driver:
        raise c.fail(
            f"{w}.driver",
            f"vehicle {vid} is driver: {spec.driver} in the scenario {scenario}; the config "
            "must agree (change the scenario, or leave driver out here)",
        )
    driver = given or (spec.driver if spec is not None else "cav")
    if driver == "human":
        said = "in the scenario" if given is None else "here"
        for k in ("address", "key_file"):
            if k in node:
                raise c.fail(
                    f"{w}.{k}",
                    f"vehicle {vid} is human-driven (driver: human {said}): it has no udssc "
                    f"client and is never sent a packet, so it takes no {k}; remove it",
                )
        return True
    if "address" not in node:
        raise c.fail(
            f"{w}.address",
            f"missing: vehicle {vid} is a CAV and needs the host:port its udssc-cav listens "
            "on (a car with no client is marked driver: human in the scenario)",
        )
    return False


def _observers(c: _Check, top: dict[str, Any]) -> dict[str, Any]:
    """The recording, the control desk and the live Foxglove server (docs/desk.md)."""
    record = top.get("record", True)
    if not isinstance(record, bool):
        raise c.fail("record", f"expected true or false, got {record!r}")
    out: dict[str, Any] = {"record": record}
    for key, field_name, default in (
        ("desk", "desk_bind", "127.0.0.1:8080"),
        ("foxglove", "foxglove_bind", "127.0.0.1:8765"),
    ):
        node = top.get(key)
        if node is None or node is False:
            continue
        if node is True:
            node = {}
        c.keys(node, key, {"bind"}, set())
        out[field_name] = parse_address(node.get("bind", default), c.file, f"{key}.bind", bind=True)
    return out


def _socket_path(c: _Check, val: Any) -> Path:
    p = c.path(val, "control_socket")
    if len(os.fsencode(p)) > SUN_PATH_MAX:
        raise c.fail(
            "control_socket",
            f"{p} is longer than the {SUN_PATH_MAX} bytes an AF_UNIX path may have",
        )
    return p


def _pose_source(c: _Check, node: Any) -> PoseSourceConfig:
    w = "pose_source"
    c.keys(
        node,
        w,
        {"type", "bind", "server", "objects", "name_pattern", "interface"} | MOCAP_KEYS,
        {"type"},
    )
    kind = node["type"]
    if kind not in POSE_SOURCES:
        raise c.fail(f"{w}.type", f"expected one of {', '.join(POSE_SOURCES)}, got {kind!r}")
    objects = node.get("objects", {})
    if not isinstance(objects, dict) or not all(
        isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool)
        for k, v in objects.items()
    ):
        raise c.fail(f"{w}.objects", "expected a mapping of object name → vehicle id")
    pattern = node.get("name_pattern", "{id}" if kind == "natnet" else "cav{id:02d}")
    try:
        if not isinstance(pattern, str):
            raise TypeError
        pattern.format(id=1)
    except (KeyError, IndexError, ValueError, TypeError):
        raise c.fail(
            f"{w}.name_pattern", f"not a format pattern with {{id}}: {pattern!r}"
        ) from None
    server = node.get("server", "localhost:801")
    if kind == "datastream":
        parse_address(server, c.file, f"{w}.server")
    port = NATNET_PORT if kind == "natnet" else DEFAULT_PORT
    bind = parse_address(node.get("bind", f"0.0.0.0:{port}"), c.file, f"{w}.bind", bind=True)
    mocap = parse_mocap(c.fail, node, "m" if kind == "natnet" else "mm")
    interface = node.get("interface")
    if interface is not None and (
        not isinstance(interface, str) or not re.fullmatch(r"[A-Za-z0-9_.:-]{1,15}", interface)
    ):
        raise c.fail(f"{w}.interface", f"expected a network interface name, got {interface!r}")
    return PoseSourceConfig(kind, bind, str(server), dict(objects), pattern, mocap, interface)
