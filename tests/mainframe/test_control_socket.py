"""The control socket as a local attacker meets it: the daemon refuses a directory anyone else can
write (a squatted /tmp path, a swapped or symlinked directory), `ctl` refuses to talk through one,
every request gets a reply (deep JSON, oversized lines), a burst of connections does not lock the
operator out, and `ctl` retries a full queue or a restarting daemon briefly."""

from __future__ import annotations

import asyncio
import errno
import json
import os
import socket
import stat
import threading
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mainframe import control
from mainframe.cli import main
from mainframe.control import MAX_REQUEST, request


def run_main(args: list[str], capsys: Any) -> tuple[int, list[str]]:
    code = main(args)
    return code, capsys.readouterr().err.splitlines()


def assert_refused(code: int, err: list[str], cfg: Path, why: str) -> None:
    assert code == 2
    assert len(err) == 1, err
    assert err[0].startswith(f"udssc-mainframe: error: {cfg}: control_socket ("), err
    assert why in err[0], err


def test_daemon_refuses_a_world_writable_directory(
    make_config: Any, tmp_path: Path, capsys: Any
) -> None:
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o1777)  # like /tmp
    cfg = make_config([7001], control_socket=str(shared / "mainframe.sock"))
    code, err = run_main(["--config", str(cfg)], capsys)
    assert_refused(code, err, cfg, "writable by group or others (mode 1777)")
    assert not (shared / "mainframe.sock").exists()


def test_daemon_refuses_the_old_tmp_default(make_config: Any, capsys: Any) -> None:
    cfg = make_config([7001], control_socket="/tmp/udssc-mainframe.sock")
    code, err = run_main(["--config", str(cfg)], capsys)
    assert_refused(code, err, cfg, "refusing the socket directory /tmp")


def test_daemon_refuses_a_directory_of_another_user(
    make_config: Any, tmp_path: Path, capsys: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    d = tmp_path / "run"
    d.mkdir(mode=0o750)
    cfg = make_config([7001], control_socket=str(d / "mainframe.sock"))
    me = os.geteuid()
    monkeypatch.setattr(control.os, "geteuid", lambda: me + 4242)  # the daemon runs as another uid
    code, err = run_main(["--config", str(cfg)], capsys)
    assert_refused(code, err, cfg, f"owned by uid {me}, not by this daemon's uid {me + 4242}")


async def test_a_directory_swapped_for_a_symlink_at_restart_is_refused(
    make_config: Any, receivers: Any, daemon: Any, ctl: Any, tmp_path: Path, capsys: Any
) -> None:
    rx = await receivers(1)
    run = tmp_path / "run"
    cfg = make_config([rx[0].port], control_socket=str(run / "mainframe.sock"))
    d = await daemon(cfg)  # creates run/ (0750) itself
    assert (os.lstat(run).st_mode & 0o777) == 0o750
    assert (await ctl(run / "mainframe.sock", "status"))["ok"]
    d.request_stop()
    assert await asyncio.wait_for(d.task, 10) == 0
    # Between runs someone replaces the directory with a link to one they control.
    evil = tmp_path / "evil"
    evil.mkdir()
    run.rmdir()
    run.symlink_to(evil)
    code = await asyncio.to_thread(main, ["--config", str(cfg)])
    err = capsys.readouterr().err.splitlines()
    assert_refused(code, err, cfg, "is a symlink")
    assert list(evil.iterdir()) == []


def test_socket_path_too_long_or_uncreatable_is_one_line(
    make_config: Any, tmp_path: Path, capsys: Any
) -> None:
    long = tmp_path / ("d" * 120) / "mainframe.sock"
    cfg = make_config([7001], control_socket=str(long))
    code, err = run_main(["--config", str(cfg)], capsys)
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"udssc-mainframe: error: {cfg}: control_socket: "), err
    assert "longer than the 107 bytes" in err[0] and "Traceback" not in err[0]
    cfg = make_config([7001], control_socket=str(tmp_path / "no" / "such" / "m.sock"))
    code, err = run_main(["--config", str(cfg)], capsys)
    assert_refused(code, err, cfg, f"cannot create {tmp_path / 'no' / 'such'}")


def test_ctl_refuses_a_squatted_socket_and_sends_nothing(tmp_path: Path, capsys: Any) -> None:
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o1777)
    path = shared / "mainframe.sock"
    impostor = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        impostor.bind(str(path))
        impostor.listen(8)
        impostor.setblocking(False)
        code, err = run_main(["ctl", "stop", "--socket", str(path)], capsys)
        assert code == 1 and len(err) == 1, err  # a runtime failure, like a daemon not there
        assert err[0] == (
            f"udssc-mainframe: error: {path}: refusing to use this control socket: its "
            f"directory {shared} is writable by group or others (mode 1777)"
        )
        with pytest.raises(BlockingIOError):
            impostor.accept()  # the operator's "stop" never reached it
    finally:
        impostor.close()


async def _raw(path: Path, data: bytes) -> bytes:
    reader, writer = await asyncio.open_unix_connection(str(path))
    try:
        writer.write(data)
        await writer.drain()
        return await asyncio.wait_for(reader.readline(), 10.0)
    finally:
        writer.close()
        await writer.wait_closed()


async def test_every_request_gets_a_reply(
    make_config: Any, receivers: Any, daemon: Any, ctl: Any, tmp_path: Path
) -> None:
    rx = await receivers(1)
    await daemon(make_config([rx[0].port]))
    sock = tmp_path / "ctl.sock"
    cases = {
        b"[" * 4000 + b"\n": "nested deeper than 8",
        b'{"cmd": ' + b"[" * 20 + b"]" * 20 + b"}\n": "nested deeper than 8",
        b"x" * (3 * MAX_REQUEST) + b"\n": f"longer than {MAX_REQUEST} bytes",
        b"\xff\xfe\n": 'expected {"cmd": "..."}',
        b'{"cmd": 3}\n': 'expected {"cmd": "..."}',
        b"[]\n": 'expected {"cmd": "..."}',
        b'{"cmd": "launch"}\n': "unknown command 'launch'",
    }
    for data, message in cases.items():
        reply = json.loads(await _raw(sock, data))
        assert reply["ok"] is False and message in reply["message"], (data[:20], reply)
    assert (await ctl(sock, "status"))["ok"]  # and the daemon is still serving


async def test_a_burst_of_connections_does_not_lock_out_ctl(
    make_config: Any, receivers: Any, daemon: Any, tmp_path: Path
) -> None:
    rx = await receivers(1)
    await daemon(make_config([rx[0].port]))
    path = tmp_path / "ctl.sock"
    burst: list[socket.socket] = []
    try:
        # While this coroutine runs the daemon's loop accepts nothing: all 150 wait in the listen
        # queue, and none may be refused.
        for _ in range(150):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            burst.append(s)
            s.setblocking(False)
            s.connect(str(path))
        reply = await asyncio.to_thread(request, path, "status")
        assert reply["ok"] and reply["state"] == "idle"
    finally:
        for s in burst:
            s.close()


def test_ctl_retries_a_full_queue(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "ctl.sock"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(path))
    server.listen(0)
    fillers: list[socket.socket] = []
    pauses: list[float] = []
    real_sleep = control.time.sleep
    monkeypatch.setattr(control.time, "sleep", lambda s: (pauses.append(s), real_sleep(s)))
    try:
        while True:  # fill the queue until the kernel says EAGAIN
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.setblocking(False)
            fillers.append(s)
            try:
                s.connect(str(path))
            except BlockingIOError:
                break
        result: list[Any] = []
        th = threading.Thread(target=lambda: result.append(request(path, "status")))
        th.start()
        while not pauses and th.is_alive():
            real_sleep(0.005)
        assert pauses, "request did not meet a full queue"
        for s in fillers:
            s.close()
        server.settimeout(5.0)
        served = False
        while not served:  # the fillers first (closed, so empty), then the request
            conn, _ = server.accept()
            with conn:
                conn.settimeout(5.0)
                if conn.recv(4096):
                    conn.sendall(b'{"ok": true, "state": "idle", "message": "served"}\n')
                    served = True
        th.join()
        assert result == [{"ok": True, "state": "idle", "message": "served"}]
    finally:
        server.close()
        for s in fillers:
            s.close()


def test_ctl_retries_a_restarting_daemon_then_gives_up(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "ctl.sock"
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(str(path))  # bound, not listening: ECONNREFUSED, as while a daemon restarts
    monkeypatch.setattr(control, "RETRY_S", 0.2)
    tries: list[int] = []
    real_connect = socket.socket.connect

    def counting_connect(self: socket.socket, addr: Any) -> None:
        tries.append(1)
        real_connect(self, addr)

    monkeypatch.setattr(socket.socket, "connect", counting_connect)
    try:
        with pytest.raises(control.UdsscError, match="Connection refused"):
            request(path, "status")
    finally:
        dead.close()
    assert len(tries) >= 3  # retried, then a clean error
    assert errno.ECONNREFUSED in control._RETRY


@given(
    st.binary(max_size=2 * MAX_REQUEST)
    | st.recursive(st.none() | st.text(max_size=8), st.lists, max_leaves=40).map(
        lambda v: json.dumps({"cmd": v}).encode()
    )
)
@settings(max_examples=300, deadline=None)
def test_handle_line_answers_anything_with_one_json_line(data: bytes) -> None:
    seen: list[str] = []

    def handler(cmd: str) -> dict[str, Any]:
        seen.append(cmd)
        return {"ok": True, "state": "idle", "message": cmd}

    reply = control.handle_line(data, handler)
    assert reply.endswith(b"\n") and reply.count(b"\n") == 1
    doc = json.loads(reply)
    assert isinstance(doc, dict) and isinstance(doc["ok"], bool)
    assert doc["ok"] == bool(seen) and len(seen) <= 1


async def test_the_socket_listens_and_has_its_mode_before_its_path_appears(
    make_config: Any,
    receivers: Any,
    daemon: Any,
    ctl: Any,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    seen: list[tuple[bool, int, bool]] = []
    real_rename = os.rename

    def watched(src: Any, dst: Any) -> None:
        st = os.lstat(src)
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(str(src))
            listening = True
        except OSError:
            listening = False
        finally:
            probe.close()
        seen.append((stat.S_ISSOCK(st.st_mode), stat.S_IMODE(st.st_mode), listening))
        real_rename(src, dst)

    monkeypatch.setattr(control.os, "rename", watched)
    rx = await receivers(1)
    await daemon(make_config([rx[0].port]))
    sock = tmp_path / "ctl.sock"
    assert seen == [(True, 0o660, True)]
    assert stat.S_IMODE(sock.lstat().st_mode) == 0o660
    assert sorted(p.name for p in sock.parent.glob(".ctl.sock*")) == []  # no temporary left
    assert (await ctl(sock, "status"))["ok"]


def test_a_socket_path_at_the_length_limit_listens_with_its_mode(tmp_path: Path) -> None:
    room = control.SUN_PATH_MAX - len(os.fsencode(tmp_path)) - len("/m.sock") - 1
    d = tmp_path / ("d" * room)
    d.mkdir()
    path = d / "m.sock"
    assert len(os.fsencode(path)) == control.SUN_PATH_MAX
    s = control.listening_socket(path)
    try:
        assert stat.S_ISSOCK(path.lstat().st_mode) and stat.S_IMODE(path.lstat().st_mode) == 0o660
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        probe.connect(str(path))
        probe.close()
        assert [p.name for p in d.iterdir()] == ["m.sock"]
    finally:
        s.close()
