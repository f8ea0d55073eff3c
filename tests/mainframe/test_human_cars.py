"""Human-driven cars in the real daemon: the config lists them with no address and no key, the
mainframe tracks them by motion capture only, never sends them a packet and refuses any status
claiming their id; preflight checks only their pose, ``ctl status`` shows them as human with
their measured speed, and a config that mixes up the two kinds of car is refused by field."""

from __future__ import annotations

import asyncio
import copy
import threading
from pathlib import Path
from typing import Any

import pytest
import yaml

from cityspec import wire
from cityspec.errors import ConfigError
from cityspec.profiles import constant_profile, write_profile
from cityspec.wire_auth import write_key
from cityspec.wire_info import CALIBRATED, NANO_SEEN, encode_car_info
from mainframe.config import load_config
from mainframe.core import MainframeCore
from mainframe.observe import HORIZON_POINTS, LiveFleet
from mainframe.preflight import HUMAN_DETAIL, as_json, format_preflight, preflight

from .conftest import SCENARIO
from .test_preflight import _info, _status

HUMAN = 3


def _scenario(tmp: Path) -> Path:
    sc = copy.deepcopy(SCENARIO)
    sc["vehicles"][2]["driver"] = "human"
    path = tmp / "ring-human.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def _config(tmp: Path, cavs: list[dict[str, Any]], **over: Any) -> Path:
    pdir = tmp / "profiles"
    pdir.mkdir(exist_ok=True)
    for vid in (1, 2):  # none for the human car: its start comes from the scenario
        write_profile(pdir / f"vehicle-{vid}.csv", constant_profile(vid, 0.2, 30.0, s0=vid - 1.0))
    cfg: dict[str, Any] = {
        "scenario": str(_scenario(tmp)),
        "profiles": "profiles",
        "status_bind": "127.0.0.1:0",
        "control_socket": str(tmp / "ctl.sock"),
        "log_dir": "logs",
        "pose_source": {"type": "simulated"},
        "cavs": cavs,
        **over,
    }
    path = tmp / "mainframe.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _keys(tmp: Path) -> Path:
    d = tmp / "keys"
    d.mkdir(mode=0o700, exist_ok=True)
    for vid in (1, 2):
        write_key(d / f"cav-{vid}.key")
    return d


GOOD = [{"id": 1, "address": "127.0.0.1:7001"}, {"id": 2, "address": "127.0.0.1:7002"},
        {"id": HUMAN}]  # fmt: skip


def test_a_human_car_needs_no_address_and_no_key(tmp_path: Path) -> None:
    cfg = load_config(_config(tmp_path, GOOD, key_dir=str(_keys(tmp_path))))
    assert [c.vehicle_id for c in cfg.cavs] == [1, 2, 3]
    assert [c.human for c in cfg.cavs] == [False, False, True]
    cav, human = cfg.cavs[0], cfg.cavs[2]
    assert cav.address == ("127.0.0.1", 7001) and cav.key is not None and len(cav.key) == 32
    assert human.address is None and human.key is None
    # No profile file for it: it is placed at the scenario's start, standing.
    assert human.profile.s0 == 2.0 and human.route_id == "ring"
    # A car the scenario does not list may be declared human here, with its route.
    extra = [*GOOD[:2], {"id": HUMAN, "driver": "human"}]
    assert load_config(_config(tmp_path, extra, insecure=True)).cavs[2].human


@pytest.mark.parametrize(
    ("cavs", "where", "words"),
    [
        (
            [*GOOD[:2], {"id": HUMAN, "address": "127.0.0.1:7003"}],
            "cavs[2].address",
            "vehicle 3 is human-driven (driver: human in the scenario): it has no udssc client "
            "and is never sent a packet, so it takes no address; remove it",
        ),
        (
            [*GOOD[:2], {"id": HUMAN, "key_file": "k.key"}],
            "cavs[2].key_file",
            "so it takes no key_file",
        ),
        (
            [{"id": 1}, *GOOD[1:]],
            "cavs[0].address",
            "missing: vehicle 1 is a CAV and needs the host:port its udssc-cav listens on",
        ),
        (
            [*GOOD[:2], {"id": HUMAN, "driver": "cav", "address": "127.0.0.1:7003"}],
            "cavs[2].driver",
            "vehicle 3 is driver: human in the scenario",
        ),
        (
            [{"id": 1, "address": "127.0.0.1:7001", "driver": "robot"}, *GOOD[1:]],
            "cavs[0].driver",
            "expected one of cav, human, got 'robot'",
        ),
        (
            [*GOOD, {"id": 9, "route": "ring", "driver": "human", "address": "127.0.0.1:7009"}],
            "cavs[3].address",
            "vehicle 9 is human-driven (driver: human here)",
        ),
    ],
)
def test_mixed_up_cars_are_refused_by_field(
    tmp_path: Path, cavs: list[dict[str, Any]], where: str, words: str
) -> None:
    path = _config(tmp_path, cavs, insecure=True)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.file == str(path) and err.value.where == where
    assert words in err.value.message


def test_the_cli_names_the_file_and_field_without_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mainframe.cli import main

    path = _config(tmp_path, [*GOOD[:2], {"id": HUMAN, "address": "127.0.0.1:7003"}],
                   insecure=True)  # fmt: skip
    assert main(["--config", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert f"{path}: cavs[2].address: vehicle 3 is human-driven" in err[0]


def _core(tmp: Path) -> MainframeCore:
    cfg = load_config(_config(tmp, GOOD, insecure=True))
    return MainframeCore(cfg.cavs)  # no pose guard: single poses are taken at once


def test_preflight_passes_with_a_tracked_human_car(tmp_path: Path) -> None:
    core = _core(tmp_path)
    now = 10.0
    for vid in (1, 2):
        assert core.on_status(now, wire.encode_status(_status(vid, 1))) is not None
        core.on_status(now, encode_car_info(_info(vid, 1, CALIBRATED | NANO_SEEN)))
        assert core.on_pose(now - 0.02, vid, *core.cavs[vid - 1].route.pose_at(vid - 1.0))
    rows = preflight(core, now)
    # The human car has not been seen yet: only its pose fails.
    assert [r.ready for r in rows] == [True, True, False]
    assert rows[2].failures() == ["pose: no pose from motion capture (object name? tracked?)"]
    assert core.on_pose(now - 0.01, HUMAN, *core.cavs[2].route.pose_at(2.0))
    rows = preflight(core, now)
    assert [r.ready for r in rows] == [True, True, True]
    human = {c.name: (c.ok, c.detail) for c in rows[2].checks}
    assert human["link"] == (True, "none: human-driven, never sent a packet")
    assert human["pose"] == (True, "fresh, 10 ms old")
    for name in ("battery", "firmware", "auth", "calibration", "car"):
        assert human[name] == (True, HUMAN_DETAIL)
    js = as_json(rows)
    assert [r["driver"] for r in js] == ["cav", "cav", "human"]
    assert "car 3 (human-driven): READY" in format_preflight(js)
    # Stale pose: not ready, and the status table says why.
    later = now + 1.0
    assert preflight(core, later)[2].failures() == ["pose: stale: last pose 1.0 s ago"]


def test_a_status_claiming_the_human_car_is_refused(tmp_path: Path) -> None:
    core = _core(tmp_path)
    assert core.on_status(1.0, wire.encode_status(_status(HUMAN, 1))) is None
    assert core.on_status(1.0, encode_car_info(_info(HUMAN, 1))) is None
    assert core.status_rejected == {"unknown_vehicle": 2}
    assert core.links[2].received == 0 and core.links[2].rejected == 2
    assert core.links[2].info is None


def test_status_rows_show_the_human_car_tracked_with_its_measured_speed(tmp_path: Path) -> None:
    core = _core(tmp_path)
    ring = core.cavs[2].route
    t = 0.0
    for k in range(60):  # 100 Hz poses at 0.25 m/s along the ring, ticks at 50 Hz
        t = round(0.01 * k, 6)
        core.on_pose(t, HUMAN, *ring.pose_at(2.0 + 0.25 * t))
        if k % 2 == 0:
            core.tick(t, 0)
    rows = {r["vehicle_id"]: r for r in core.fleet_table(t)}
    h = rows[HUMAN]
    assert (h["driver"], h["link"], h["mode"], h["why"]) == ("human", "none", "tracked", "")
    assert h["speed_mps"] == pytest.approx(0.25, rel=0.02)
    assert rows[1]["driver"] == "cav" and rows[1]["link"] == "never"
    assert rows[1]["speed_mps"] is None  # never seen
    # The desk draws no plan for it (it has none); the CAVs' horizons are drawn once running.
    core.command(t, "arm")
    core.command(t, "start")
    core.tick(t + 0.02, 0)
    views = {v.id: v for v in LiveFleet(core.cavs).views(t + 0.02, core, 2.0)}
    assert views[HUMAN].horizon == [] and views[HUMAN].desired is None
    assert views[HUMAN].link == "none" and views[HUMAN].mode == "tracked"
    assert len(views[1].horizon) == HORIZON_POINTS
    gone = {r["vehicle_id"]: r for r in core.fleet_table(t + 1.0)}[HUMAN]
    assert (gone["mode"], gone["speed_mps"]) == ("untracked", None)
    assert gone["why"] == "stale: last pose 1.0 s ago"


async def test_the_daemon_never_sends_to_the_human_car(
    tmp_path: Path, receivers: Any, daemon: Any, ctl: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    from mainframe.cli import main

    rx = await receivers(2)
    cavs = [{"id": 1, "address": f"127.0.0.1:{rx[0].port}"},
            {"id": 2, "address": f"127.0.0.1:{rx[1].port}"}, {"id": HUMAN}]  # fmt: skip
    d = await daemon(_config(tmp_path, cavs, insecure=True))
    ring = d.cfg.cavs[2].route
    t0 = d.clock()

    def seen() -> None:  # the human car drives at 0.2 m/s, seen by motion capture
        d.pose_source.push(HUMAN, *ring.pose_at(2.0 + 0.2 * (d.clock() - t0)))

    for _ in range(40):
        seen()
        await asyncio.sleep(0.01)
    sock = tmp_path / "ctl.sock"
    codes: list[int] = []

    async def cli(*args: str) -> str:
        capsys.readouterr()
        th = threading.Thread(target=lambda: codes.append(main(["ctl", *args])))
        th.start()
        while th.is_alive():
            seen()
            await asyncio.sleep(0.01)
        th.join()
        return str(capsys.readouterr().out)

    out = await cli("preflight", "--socket", str(sock))
    assert "car 3 (human-driven): READY" in out
    assert "car 1: NOT READY" in out and "car 2: NOT READY" in out
    out = await cli("status", "--socket", str(sock))
    lines = out.splitlines()
    assert lines[1].split()[:4] == ["id", "route", "link", "driver"] and "v m/s" in lines[1]
    row = next(ln.split() for ln in lines[2:] if ln.split()[:1] == ["3"])
    assert row[:4] == ["3", "ring", "none", "human"] and "tracked" in row
    seen()
    reply = await ctl(sock, "status")
    human = reply["fleet"][2]
    assert (human["driver"], human["link"], human["mode"]) == ("human", "none", "tracked")
    assert human["speed_mps"] == pytest.approx(0.2, abs=0.05)
    d.request_stop()
    assert await asyncio.wait_for(d.task, 10) == 0
    assert codes == [1, 0]
    # One packet a tick to each CAV, and none to the human car: it has no address at all.
    assert d.send_counts["sent"] == 2 * d.core.ticks
    assert rx[0].packets and rx[1].packets
    assert d.cfg.cavs[2].address is None
