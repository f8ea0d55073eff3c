"""docs/bringup.md, command by command: the Nano is the real firmware under simavr for the bench
steps (check, jog), a simulated car on the floor (`udssc car simulate`: emulated Nano, a body with
a 1.5° servo offset and a 3 % large wheel, its Vicon stream) for calibrate, and then the same car
on its start mark with the real mainframe daemon and client for alignment, preflight and the
first run. Every command in the page's code blocks must be one this test runs."""

from __future__ import annotations

import os
import re
import select
import shlex
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml

from cityspec.keyfile import create_key_file
from cityspec.profiles import constant_profile, write_profile
from cityspec.scenario import load_scenario

from .conftest import REPO, NanoSim

pytestmark = pytest.mark.simavr

DOC = REPO / "docs" / "bringup.md"
SCENARIO = REPO / "tests" / "cityspec" / "data" / "two_loops.yaml"
OFFSET_DEG, SCALE = 1.5, 1.03


def doc_commands() -> list[str]:
    """The commands in the page's fenced code blocks, in order."""
    blocks = re.findall(r"```\n(.*?)```", DOC.read_text(), re.S)
    return [ln.strip() for b in blocks for ln in b.splitlines() if ln.strip()]


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Procs:
    """Child processes of the walk-through, all ended at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []

    def start(self, *argv: str, **kw: object) -> subprocess.Popen[str]:
        proc = subprocess.Popen([sys.executable, "-m", *argv], text=True, **kw)  # type: ignore[call-overload]
        self.procs.append(proc)
        return proc

    def stop(self, proc: subprocess.Popen[str]) -> None:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for f in (proc.stdout, proc.stderr):
            if f is not None:
                f.close()

    def close(self) -> None:
        for p in self.procs:
            self.stop(p)


@pytest.fixture
def procs() -> Iterator[Procs]:
    p = Procs()
    yield p
    p.close()


def _udssc(*args: str) -> tuple[int, str]:
    proc = subprocess.run([sys.executable, "-m", "udssc", *args], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    return proc.returncode, proc.stdout + proc.stderr


def _ctl(mf_cfg: Path, *args: str) -> tuple[int, str]:
    proc = subprocess.run(
        [sys.executable, "-m", "mainframe.cli", "ctl", *args, "--config", str(mf_cfg)],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    return proc.returncode, proc.stdout + proc.stderr


def _cav_config(path: Path, url: str, extra: dict[str, object], ports: tuple[int, int]) -> Path:
    keys = path.parent / "keys"
    if not (keys / "cav-1.key").exists():  # the car's own key, as the deploy installs it
        keys.mkdir(mode=0o700, exist_ok=True)
        create_key_file(keys / "cav-1.key")
    cfg = {
        "vehicle_id": 1, "scenario": str(SCENARIO), "key_file": str(keys / "cav-1.key"),
        "mainframe": {"host": "127.0.0.1", "port": ports[0]},
        "listen": {"host": "127.0.0.1", "port": ports[1]},
        "serial": {"url": url, "baudrate": 115200}, "log_dir": str(path.parent / "cavlogs"),
        **extra,
    }  # fmt: skip
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def _simulate(procs: Procs, vicon: int, pose: tuple[float, float, float]) -> tuple[object, str]:
    proc = procs.start(
        "udssc", "car", "simulate", "--pty", "--vicon", f"127.0.0.1:{vicon}", "--object", "cav01",
        "--steer-offset", str(OFFSET_DEG), "--speed-scale", str(SCALE),
        "--pose", *(str(v) for v in pose), stdout=subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdout is not None
    return proc, proc.stdout.readline().strip()


def _wait(check: Callable[[], bool], timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not check():
        assert time.monotonic() < end, f"timed out: {what}"
        time.sleep(0.2)


def test_bringup_walkthrough(
    nano_sim: Callable[..., NanoSim], procs: Procs, tmp_path: Path
) -> None:
    ran: list[str] = []
    cmds = doc_commands()
    status_port, listen_port = _port(), _port()

    # 1. flash: the firmware fixture built the ELF with this Makefile; simavr runs it.
    assert cmds[0] == "make -C arduino_proto/firmware flash PORT=/dev/ttyUSB0"
    ran.append(cmds[0])
    sim = nano_sim(vbat_mv=8000)
    assert sim.port is not None
    pty = sim.port.port
    sim.port.close()
    sim.port = None
    bench_cfg = _cav_config(tmp_path / "bench.yaml", pty, {}, (status_port, listen_port))

    # 2. check, on the stand
    ran.append("udssc car check --config /etc/udssc/cav.yaml")
    rc, out = _udssc("car", "check", "--config", str(bench_cfg))
    assert rc == 0, out
    assert out.rstrip().endswith("result: PASS")

    # 3. jog in a terminal: w drives, release stops, q quits
    ran.append("udssc car jog --config /etc/udssc/cav.yaml")
    master, slave = os.openpty()
    jog = procs.start("udssc", "car", "jog", "--config", str(bench_cfg), "--hold", "0.3",
                      stdin=slave, stdout=slave, stderr=slave)  # fmt: skip
    os.close(slave)
    seen = b""

    def read(seconds: float) -> bytes:
        nonlocal seen
        got, end = b"", time.monotonic() + seconds
        while time.monotonic() < end:
            if select.select([master], [], [], 0.05)[0]:
                try:
                    got += os.read(master, 4096)
                except OSError:
                    break
        seen += got
        return got

    try:
        read(3.0)
        assert b"Release a key" in seen, seen
        for _ in range(20):
            os.write(master, b"w")
            read(0.05)
        assert b"cmd +0.20 m/s" in read(0.1)
        read(0.6)
        assert b"cmd +0.00 m/s" in read(0.3)
        os.write(master, b"q")
        assert jog.wait(10) == 0
    finally:
        os.close(master)

    # 4. calibrate on the floor (the simulated car with a known servo offset and wheel error)
    vicon = _port()
    floor, floor_pty = _simulate(procs, vicon, (0.5, 3.0, 0.0))
    floor_cfg = _cav_config(tmp_path / "floor.yaml", floor_pty, {}, (status_port, listen_port))
    inventory = tmp_path / "inventory.yaml"
    inventory.write_text("cars:\n  1:\n    host: car-01.local\n")
    ran.append("udssc car calibrate --config /etc/udssc/cav.yaml --vicon 0.0.0.0:51001 "
               "--inventory deploy/inventory.yaml --vehicle 7")  # fmt: skip
    rc, out = _udssc("car", "calibrate", "--config", str(floor_cfg), "--vicon",
                     f"127.0.0.1:{vicon}", "--object", "cav01", "--inventory", str(inventory),
                     "--vehicle", "1")  # fmt: skip
    assert rc == 0, out
    procs.stop(floor)  # type: ignore[arg-type]
    car = yaml.safe_load(inventory.read_text())["cars"][1]
    assert abs(car["geometry"]["trim_deg"] + OFFSET_DEG) <= 0.3
    assert abs(car["geometry"]["speed_scale"] - SCALE) <= 0.02 * SCALE

    # 5. on the start mark, with the calibrated config, the mainframe and the client
    route = load_scenario(SCENARIO).routes["a"]
    mf_vicon = _port()
    car_proc, car_pty = _simulate(procs, mf_vicon, route.pose_at(0.0))
    cav_cfg = _cav_config(
        tmp_path / "cav.yaml", car_pty,
        {"geometry": car["geometry"], "nano": car["nano"], "calibrated": car["calibrated"]},
        (status_port, listen_port),
    )  # fmt: skip
    profiles = tmp_path / "profiles"
    profiles.mkdir()
    write_profile(profiles / "vehicle-1.csv", constant_profile(1, 0.2, 30.0, s0=0.0, ramp=1.0))
    shutil.copy(SCENARIO, tmp_path / "scenario.yaml")
    mf_cfg = tmp_path / "mainframe.yaml"
    mf_cfg.write_text(yaml.safe_dump({
        "scenario": "scenario.yaml", "profiles": "profiles", "log_dir": "mflogs",
        "key_dir": "keys",
        "status_bind": f"127.0.0.1:{status_port}", "control_socket": str(tmp_path / "ctl.sock"),
        "pose_source": {"type": "vicon_udp", "bind": f"127.0.0.1:{mf_vicon}"},
        "cavs": [{"id": 1, "address": f"127.0.0.1:{listen_port}"}],
    }))  # fmt: skip
    procs.start("mainframe.cli", "--config", str(mf_cfg), "--quiet", stderr=subprocess.DEVNULL)
    procs.start("cav_client.cli", "--config", str(cav_cfg), stderr=subprocess.DEVNULL)
    ran.append("udssc-mainframe ctl status")

    # ctl status's columns: id, route, link, driver, age s, loss %, mode, soc %, batt V, lat mm,
    # along mm, ... (a car's row splits into one word per column up to there)
    link, mode, lat, along = 2, 6, 9, 10

    def row() -> list[str]:
        rc, out = _ctl(mf_cfg, "status")
        lines = out.splitlines()
        if rc != 0 or len(lines) <= 2:
            return []
        assert lines[1].split()[:4] == ["id", "route", "link", "driver"], lines[1]
        return lines[2].split()

    _wait(lambda: row()[link : link + 1] == ["up"], 30.0, "car 1's link up")
    _wait(lambda: row()[lat : lat + 1] != ["-"], 10.0, "a lateral error")
    lat_mm, along_mm = float(row()[lat]), float(row()[along])
    assert abs(lat_mm) < 5.0 and abs(along_mm) < 5.0  # on its mark: the frames agree

    # 6. preflight
    ran.append("udssc-mainframe ctl preflight")
    passed: list[str] = []

    def preflight_passes() -> bool:
        rc, out = _ctl(mf_cfg, "preflight")
        passed[:] = [out] if rc == 0 else []
        return rc == 0

    # A loaded host can make the client miss telemetry for 0.2 s (a brief link_lost fault), so
    # preflight and arm are retried as an operator would.
    _wait(preflight_passes, 30.0, "preflight to pass")
    out = passed[0]
    assert "car 1: READY" in out and "pass  calibration  present" in out
    assert re.search(r"pass  firmware     1\.0\.0 emulated, configured", out), out

    # 7. the first run
    ran.append("udssc-mainframe ctl arm")
    _wait(lambda: _ctl(mf_cfg, "arm")[0] == 0, 30.0, "arm")
    ran.append("udssc-mainframe ctl start")
    rc, out = _ctl(mf_cfg, "start")
    assert rc == 0, out
    _wait(lambda: row()[mode : mode + 1] == ["run"], 10.0, "car 1 in run")
    time.sleep(3.0)
    moved = float(row()[along])
    assert abs(moved) < 60.0  # along-track error in mm while it drives the profile
    ran.append("udssc-mainframe ctl stop")
    rc, out = _ctl(mf_cfg, "stop")
    assert rc == 0, out
    procs.stop(car_proc)  # type: ignore[arg-type]

    # the page has no command this test did not run, and runs them in this order
    assert [shlex.split(c)[:3] for c in ran] == [shlex.split(c)[:3] for c in cmds]
    assert ran == cmds
