"""A corpus of bad configs and inputs, made by mutating good ones: wrong types, negative, NaN, ±inf,
huge, missing and unknown keys, bad paths and URLs, binary, empty and deeply nested files. Each goes
through the real entry point (``udssc-mainframe``, ``udssc-cav``, ``udssc scenario check``) and must
end with exit 2 and exactly one line on stderr, without a traceback, naming the file at fault.

Cases that fail while loading run in-process (the loader is checked to refuse them first, so a
regression cannot start a daemon that never returns); cases that only fail once the daemon starts
(sockets, log directories, host names) run as real subprocesses with a timeout."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from cityspec.errors import UdsscError
from cityspec.profiles import constant_profile, write_profile

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "udssc.yaml"
BIN = Path(sys.executable).parent
BINARY = bytes(range(256)) * 8
DEEP_YAML = "a: " + "[" * 5000 + "]" * 5000 + "\n"

Mutation = Callable[[dict[str, Any], Path], None]


@dataclass(frozen=True)
class Case:
    """One bad input: how to make it from the good one, and which file the error must name."""

    name: str
    mutate: Mutation | None = None
    """edits the good config dict in place (``tmp`` is the case's directory)"""
    raw: bytes | None = None
    """the config file's bytes instead of a YAML dump"""
    blame: str = "config"
    """the file the error line must name: 'config', or a path relative to the case directory"""
    runtime: bool = False
    """fails only once the program runs: a subprocess with a timeout"""


def setk(path: str, value: Any) -> Mutation:
    """Set a dotted key ('failsafe.pose_stale_s', 'cavs.0.id')."""

    def m(cfg: dict[str, Any], tmp: Path) -> None:
        *parents, last = path.split(".")
        node: Any = cfg
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value

    return m


def delk(path: str) -> Mutation:
    def m(cfg: dict[str, Any], tmp: Path) -> None:
        *parents, last = path.split(".")
        node: Any = cfg
        for p in parents:
            node = node[p]
        del node[last]

    return m


def write_file(rel: str, data: bytes, key: str | None = None) -> Mutation:
    """Write ``data`` to ``tmp/rel`` (and point ``key`` at it)."""

    def m(cfg: dict[str, Any], tmp: Path) -> None:
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_bytes(data)
        if key is not None:
            setk(key, str(tmp / rel))(cfg, tmp)

    return m


BAD_NUMBERS: list[Any] = ["fast", -1, math.nan, math.inf, -math.inf, 1e300, True, None, [1]]


# -- udssc-mainframe ---------------------------------------------------------------------------


def mainframe_good(tmp: Path) -> dict[str, Any]:
    return {
        "scenario": str(SCENARIO),
        "profiles": str(tmp / "profiles"),
        "status_bind": "127.0.0.1:0",
        "control_socket": str(tmp / "run" / "mainframe.sock"),
        "log_dir": str(tmp / "logs"),
        "pose_source": {"type": "simulated"},
        "cavs": [{"id": 1, "address": "127.0.0.1:7001"}, {"id": 2, "address": "127.0.0.1:7002"}],
        "insecure": True,  # no key files here: the cases are about the other values
    }


def _mainframe_cases() -> list[Case]:
    cases: list[Case] = []
    numeric = [
        "stop_decel",
        "rate_hz",
        "horizon_s",
        "sample_period_ms",
        "pose_max_age_ms",
        "link_timeout_ms",
        "stop_burst",
        "spin_ms",
    ]
    for key in numeric:
        for i, val in enumerate(BAD_NUMBERS):
            cases.append(Case(f"mf-{key}-{i}", setk(key, val)))
    # (profiles may be left out: the fleet is then coordinated live)
    for key in ("scenario", "status_bind", "log_dir", "cavs"):
        cases.append(Case(f"mf-missing-{key}", delk(key)))
    for key, val in [
        ("scenario", 5),
        ("profiles", []),
        ("profiles", "/no/such/profiles"),
        ("log_dir", {}),
        ("status_bind", "localhost"),
        ("status_bind", "127.0.0.1:99999"),
        ("end_of_profile", "coast"),
        ("colour", "red"),
        ("cavs", []),
        ("cavs", "all"),
        ("cavs.0.id", 0),
        ("cavs.0.id", "1"),
        ("cavs.0.id", 10**9),
        ("cavs.0.address", "nohost"),
        ("cavs.0.address", "127.0.0.1:0"),
        ("cavs.0.route", "moon"),
        ("cavs.0.speed", 3),
        ("cavs.1.id", 1),
        ("cavs.0.driver", "robot"),
        ("cavs.0.driver", "human"),  # the scenario says cav
        ("cavs.0", {"id": 1}),  # a CAV without its address
        ("cavs.0", {"id": 99, "route": "north", "driver": "human", "address": "127.0.0.1:7009"}),
        ("pose_source", "vicon"),
        ("pose_source.type", "optitrack"),
        ("pose_source.bind", "0.0.0.0"),
        ("pose_source.objects", {"car": "two"}),
        ("pose_source.name_pattern", "cav{x}"),
        ("pose_source.colour", 1),
        ("pose_source.interface", "eth0; reboot"),
        ("pose_source.interface", 5),
        ("control_socket", "/" + "s" * 120 + ".sock"),
        ("control_socket", ""),
    ]:
        cases.append(Case(f"mf-{key}={str(val)[:20]}", setk(key, val)))
    cases += [
        Case("mf-scenario-missing", setk("scenario", "/no/such/s.yaml"), blame="/no/such/s.yaml"),
        Case("mf-key-missing", setk("key_file", "/no/such.key"), blame="/no/such.key"),
        Case("mf-no-key-and-not-insecure", setk("insecure", False)),
        Case("mf-insecure-not-bool", setk("insecure", "yes")),
        Case(
            "mf-key-dir-missing", setk("key_dir", "/no/such/keys"), blame="/no/such/keys/cav-1.key"
        ),
        Case("mf-key-binary", write_file("bin.key", BINARY, "key_file"), blame="bin.key"),
        Case("mf-key-short", write_file("short.key", b"abcd\n", "key_file"), blame="short.key"),
        Case(
            "mf-profile-binary",
            write_file("profiles/vehicle-1.csv", BINARY),
            blame="profiles/vehicle-1.csv",
        ),
        Case(
            "mf-profile-nul",
            write_file("profiles/vehicle-1.csv", b"t,v\n0,\x000\n"),
            blame="profiles/vehicle-1.csv",
        ),
        Case(
            "mf-profile-empty",
            write_file("profiles/vehicle-1.csv", b""),
            blame="profiles/vehicle-1.csv",
        ),
        Case(
            "mf-profile-nan",
            write_file("profiles/vehicle-1.csv", b"t,v\n0,0\n1,nan\n"),
            blame="profiles/vehicle-1.csv",
        ),
        Case("mf-empty-file", raw=b""),
        Case("mf-binary-file", raw=BINARY),
        Case("mf-deep-yaml", raw=DEEP_YAML.encode()),
        Case("mf-yaml-syntax", raw=b"cavs: [1, 2\nscenario: {\n  a: b\n"),
        Case("mf-top-list", raw=b"- 1\n- 2\n"),
        # Only the running daemon finds these.
        Case(
            "mf-socket-uncreatable",
            setk("control_socket", "/no/such/dir/mainframe.sock"),
            runtime=True,
        ),
        Case("mf-socket-in-tmp", setk("control_socket", "/tmp/udssc-corpus.sock"), runtime=True),
        Case("mf-log-dir-is-a-file", write_file("logfile", b"x", "log_dir"), runtime=True),
        Case(
            "mf-log-dir-under-a-file",
            lambda c, t: (
                write_file("f", b"x")(c, t),
                setk("log_dir", str(t / "f" / "logs"))(c, t),
            ),
            runtime=True,
        ),
        Case("mf-status-bind-unresolvable", setk("status_bind", "no-such.invalid:0"), runtime=True),
        Case("mf-status-bind-foreign", setk("status_bind", "192.0.2.1:6000"), runtime=True),
        Case(
            "mf-vicon-interface-missing",
            setk(
                "pose_source", {"type": "vicon_udp", "bind": "127.0.0.1:0", "interface": "nosuch0"}
            ),
            runtime=True,
        ),
        Case("mf-cav-unresolvable", setk("cavs.0.address", "no-such.invalid:7001"), runtime=True),
    ]
    return cases


# -- udssc-cav --------------------------------------------------------------------------------


def cav_good(tmp: Path) -> dict[str, Any]:
    return {
        "vehicle_id": 2,
        "scenario": str(SCENARIO),
        "mainframe": {"host": "127.0.0.1", "port": 6000},
        "listen": {"host": "127.0.0.1", "port": 6002},
        "serial": {"url": "emu://", "baudrate": 115200},
        "log_dir": str(tmp / "logs"),
        "failsafe": {"pose_stale_s": 0.3, "brake_decel": 0.12},
        "insecure": True,  # no key file here: the cases are about the other values
    }


def _cav_cases() -> list[Case]:
    cases: list[Case] = [
        Case("cav-pose-stale-1e9", setk("failsafe.pose_stale_s", 1e9)),
        Case("cav-brake-decel-1e-9", setk("failsafe.brake_decel", 1e-9)),
        Case("cav-brake-decel-0", setk("failsafe.brake_decel", 0)),
        Case("cav-v-cmd-max-5", setk("gains.v_cmd_max", 5.0)),
        Case("cav-steer-45", setk("geometry.max_steer_deg", 45)),
        Case("cav-trim-30", setk("geometry.trim_deg", 30)),
        Case("cav-low-battery-2", setk("failsafe.low_battery_v", 2.0)),
    ]
    for key in ("packet_timeout_s", "pose_stale_s", "telemetry_timeout_s", "brake_decel"):
        for i, val in enumerate(["x", -1, math.nan, math.inf, 1e9]):
            cases.append(Case(f"cav-{key}-{i}", setk(f"failsafe.{key}", val)))
    for key in ("stanley_k", "speed_kp"):
        for i, val in enumerate([-1, math.nan, "high"]):
            cases.append(Case(f"cav-gains-{key}-{i}", setk(f"gains.{key}", val)))
    for key in ("vehicle_id", "scenario", "mainframe", "listen"):
        cases.append(Case(f"cav-missing-{key}", delk(key)))
    for key, val in [
        ("serial.url", "bogus://x"),
        ("serial.url", "ttyUSB0"),
        ("serial.url", ""),
        ("serial.url", 5),
        ("serial.baudrate", -1),
        ("serial.baudrate", "fast"),
        ("serial.parity", "N"),
        ("mainframe.host", ""),
        ("mainframe.port", 0),
        ("mainframe.port", 70000),
        ("listen.port", "x"),
        ("listen.colour", 1),
        ("vehicle_id", -1),
        ("vehicle_id", "2"),
        ("vehicle_id", 99),
        ("vehicle_id", True),
        ("gains", [1, 2]),
        ("geometry.wheelbase", 0),
        ("geometry.ref_from_rear", 0.5),
        ("failsafe.colour", 1),
        ("colour", "red"),
        ("log_dir", ""),
    ]:
        cases.append(Case(f"cav-{key}={str(val)[:20]}", setk(key, val)))
    cases += [
        Case("cav-scenario-missing", setk("scenario", "/no/such/s.yaml"), blame="/no/such/s.yaml"),
        Case("cav-key-missing", setk("key_file", "/no/such.key"), blame="/no/such.key"),
        Case("cav-no-key-and-not-insecure", setk("insecure", False)),
        Case("cav-insecure-not-bool", setk("insecure", 1)),
        Case("cav-key-binary", write_file("bin.key", BINARY, "key_file"), blame="bin.key"),
        Case("cav-scenario-binary", write_file("s.yaml", BINARY, "scenario"), blame="s.yaml"),
        Case("cav-empty-file", raw=b""),
        Case("cav-binary-file", raw=BINARY),
        Case("cav-deep-yaml", raw=DEEP_YAML.encode()),
        Case("cav-four-line-yaml-error", raw=b"vehicle_id: 2\ngains: {stanley_k: 1\n  x: [\n"),
        Case("cav-tab-yaml", raw=b"vehicle_id: 2\n\tscenario: x\n"),
        Case("cav-top-list", raw=b"[1, 2]\n"),
        Case("cav-host-unresolvable", setk("mainframe.host", "no-such.invalid"), runtime=True),
        Case("cav-log-dir-is-a-file", write_file("logfile", b"x", "log_dir"), runtime=True),
        Case(
            "cav-log-dir-under-a-file",
            lambda c, t: (write_file("f", b"x")(c, t), setk("log_dir", str(t / "f" / "x"))(c, t)),
            runtime=True,
        ),
    ]
    return cases


# -- udssc scenario check ---------------------------------------------------------------------


def scenario_good(tmp: Path) -> dict[str, Any]:
    good: dict[str, Any] = yaml.safe_load(SCENARIO.read_text())
    return good


def _scenario_cases() -> list[Case]:
    return [
        Case("sc-format", setk("format", 2)),
        Case("sc-scale-nan", setk("scale", math.nan)),
        Case("sc-scale-neg", setk("scale", -25)),
        Case("sc-floor", setk("floor", "big")),
        Case("sc-segments", setk("segments", {})),
        Case("sc-segment-radius", setk("segments.0", {"id": "x", "type": "arc", "radius": -1})),
        Case("sc-routes", setk("routes", 5)),
        Case("sc-vehicles", setk("vehicles", [{"id": "one"}])),
        Case("sc-limits-inf", setk("limits.v_max", math.inf)),
        Case("sc-unknown", setk("colour", "red")),
        Case("sc-binary", raw=BINARY),
        Case("sc-empty", raw=b""),
        Case("sc-deep", raw=DEEP_YAML.encode()),
    ]


MAINFRAME, CAV, SCEN = _mainframe_cases(), _cav_cases(), _scenario_cases()


def test_the_corpus_is_large() -> None:
    assert len(MAINFRAME) + len(CAV) + len(SCEN) >= 100
    assert len({c.name for c in (*MAINFRAME, *CAV, *SCEN)}) == len(MAINFRAME) + len(CAV) + len(SCEN)


def _prepare(case: Case, good: dict[str, Any], tmp: Path, file_name: str) -> tuple[Path, Path]:
    """The case's config file, and the file its error must name."""
    path = tmp / file_name
    if case.raw is not None:
        path.write_bytes(case.raw)
    else:
        cfg = copy.deepcopy(good)
        assert case.mutate is not None
        case.mutate(cfg, tmp)
        path.write_text(yaml.safe_dump(cfg))
    return path, (path if case.blame == "config" else tmp / case.blame)


def _check_line(code: int, err: str, prog: str, blame: Path) -> None:
    lines = err.splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith(f"{prog}: error: {blame}"), lines[0]


def _profiles(tmp: Path) -> None:
    (tmp / "profiles").mkdir()
    for vid in (1, 2):
        write_profile(tmp / "profiles" / f"vehicle-{vid}.csv", constant_profile(vid, 0.2, 30.0))


def _run(prog: str, args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(BIN / prog), *args],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )


@pytest.mark.parametrize("case", MAINFRAME, ids=[c.name for c in MAINFRAME])
def test_mainframe_config(case: Case, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mainframe.cli import main
    from mainframe.config import load_config

    _profiles(tmp_path)
    path, blame = _prepare(case, mainframe_good(tmp_path), tmp_path, "mainframe.yaml")
    if case.runtime:
        proc = _run("udssc-mainframe", ["--config", str(path)])
        _check_line(proc.returncode, proc.stderr, "udssc-mainframe", blame)
        return
    with pytest.raises(UdsscError):
        load_config(path)
    code = main(["--config", str(path)])
    _check_line(code, capsys.readouterr().err, "udssc-mainframe", blame)


@pytest.mark.parametrize("case", CAV, ids=[c.name for c in CAV])
def test_cav_config(case: Case, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from cav_client.cli import make_core
    from cav_client.config import load_config

    path, blame = _prepare(case, cav_good(tmp_path), tmp_path, "cav.yaml")
    if case.runtime:
        proc = _run("udssc-cav", ["--config", str(path)])
        _check_line(proc.returncode, proc.stderr, "udssc-cav", blame)
        return
    with pytest.raises(UdsscError):
        make_core(load_config(path))
    from cav_client.cli import main

    code = main(["--config", str(path)])
    _check_line(code, capsys.readouterr().err, "udssc-cav", blame)


@pytest.mark.parametrize("case", SCEN, ids=[c.name for c in SCEN])
def test_scenario_input(case: Case, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from udssc.cli import main

    path, blame = _prepare(case, scenario_good(tmp_path), tmp_path, "scenario.yaml")
    code = main(["scenario", "check", str(path)])
    _check_line(code, capsys.readouterr().err, "udssc", blame)


def test_a_good_config_of_each_passes_the_loaders(tmp_path: Path) -> None:
    """The mutations start from configs that load: each case fails for its own mutation."""
    from cav_client.cli import make_core
    from cav_client.config import load_config as load_cav
    from cityspec.scenario import load_scenario
    from mainframe.config import load_config as load_mainframe

    _profiles(tmp_path)
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(mainframe_good(tmp_path)))
    assert [c.vehicle_id for c in load_mainframe(tmp_path / "m.yaml").cavs] == [1, 2]
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cav_good(tmp_path)))
    assert make_core(load_cav(tmp_path / "c.yaml")).vehicle_id == 2
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(scenario_good(tmp_path)))
    assert load_scenario(tmp_path / "s.yaml").name == load_scenario(SCENARIO).name
