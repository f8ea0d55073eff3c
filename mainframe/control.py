"""The local control socket (AF_UNIX stream): one JSON request line, one JSON reply line.

Request ``{"cmd": "arm" | "start" | "stop" | "idle" | "status"}``; reply ``{"ok": bool,
"state": ..., "message": ...}`` plus, for status, the core summary (fleet rows, counters) and the
scheduler's lateness figures. Every request gets a reply, an error reply for a bad one.

The socket lives in a directory only the daemon's user can write (``/run/udssc``, systemd's
RuntimeDirectory): anyone who could create or rename entries there could stand in for the daemon
and answer the operator's ``ctl stop`` while the fleet keeps running. The daemon refuses any other
directory (``check_socket_dir``), and ``ctl`` refuses to talk through one (``check_peer``).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import stat
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cityspec.errors import UdsscError

MAX_REQUEST = 4096
"""bytes, the longest request line (a request is one short JSON object)"""
MAX_DEPTH = 8
"""the deepest JSON nesting a request may have (a valid one has 1)"""
BACKLOG = 1024
"""pending connections the daemon's listen queue holds"""
SUN_PATH_MAX = 107
"""bytes, the longest AF_UNIX socket path on Linux (108 with the terminating NUL)"""
RETRY_S = 2.0
"""s, how long ``request`` keeps retrying a full listen queue or a daemon that is restarting"""

Handler = Callable[[str], dict[str, Any]]


def _line(reply: dict[str, Any]) -> bytes:
    return (json.dumps(reply) + "\n").encode()


def error_reply(message: str) -> bytes:
    """The reply line to a request that could not be read."""
    return _line({"ok": False, "message": message})


def _depth(text: str) -> int:
    """The deepest nesting of [ and { in JSON text, strings skipped."""
    depth = deepest = 0
    in_str = escaped = False
    for ch in text:
        if in_str:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def handle_line(line: bytes, handler: Handler) -> bytes:
    """One request line → one reply line; never raises on bad input."""
    if len(line) > MAX_REQUEST:
        return error_reply(f"request longer than {MAX_REQUEST} bytes")
    try:
        text = line.decode("utf-8")
        if _depth(text) > MAX_DEPTH:
            return error_reply(f"request nested deeper than {MAX_DEPTH}")
        req = json.loads(text)
        cmd = req["cmd"]
        if not isinstance(cmd, str):
            raise TypeError
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, KeyError, TypeError):
        return error_reply('expected {"cmd": "..."}')
    return _line(handler(cmd))


def _unsafe_dir(st: os.stat_result, owner: int | None) -> str | None:
    """Why a directory with this lstat cannot hold the socket, or None."""
    if stat.S_ISLNK(st.st_mode):
        return "is a symlink"
    if not stat.S_ISDIR(st.st_mode):
        return "is not a directory"
    if owner is not None and st.st_uid != owner:
        return f"is owned by uid {st.st_uid}, not by this daemon's uid {owner}"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"is writable by group or others (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def check_socket_dir(path: Path, file: str) -> None:
    """Daemon side: the socket's directory must be a real directory owned by this process's uid
    and writable by nobody else; it is created (0750) if absent. Raises UdsscError naming the
    config file and the key."""
    where = f"control_socket ({path})"
    if len(os.fsencode(path)) > SUN_PATH_MAX:
        raise UdsscError(
            f"longer than the {SUN_PATH_MAX} bytes an AF_UNIX path may have", file=file, where=where
        )
    parent = path.parent
    try:
        parent.mkdir(mode=0o750)
    except FileExistsError:
        pass
    except OSError as err:
        raise UdsscError(
            f"cannot create {parent}: {err.strerror or err}", file=file, where=where
        ) from None
    try:
        st = os.lstat(parent)
    except OSError as err:
        raise UdsscError(f"{parent}: {err.strerror or err}", file=file, where=where) from None
    why = _unsafe_dir(st, os.geteuid())
    if why is not None:
        raise UdsscError(
            f"refusing the socket directory {parent}: it {why}; use a directory only this "
            "daemon's user can write, such as /run/udssc (systemd RuntimeDirectory)",
            file=file,
            where=where,
        )


def listening_socket(path: Path, mode: int = 0o660) -> socket.socket:
    """A Unix stream socket listening at ``path`` with ``mode``. It is bound and listening
    under a temporary name in the same directory and then renamed, so a client that sees the
    path can connect at once and never finds it with the umask's mode. Raises OSError."""
    names = (f".{path.name}.{os.getpid()}", f".{os.getpid()}")
    fits = [path.with_name(n) for n in names if len(os.fsencode(path.with_name(n))) <= SUN_PATH_MAX]
    tmp = fits[0] if fits else None  # a path at the limit: bound in place (mode set after)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        where = tmp or path
        with contextlib.suppress(FileNotFoundError):
            where.unlink()
        sock.bind(str(where))
        sock.listen(BACKLOG)
        os.chmod(where, mode)
        if tmp is not None:
            os.rename(tmp, path)
    except OSError:
        sock.close()
        if tmp is not None:
            with contextlib.suppress(OSError):
                tmp.unlink()
        raise
    return sock


def check_peer(path: Path) -> None:
    """Client side: refuse a socket anyone but its directory's owner could have put there."""
    try:
        dst = os.lstat(path.parent)
        sst = os.lstat(path)
    except OSError:
        return  # connect() reports the missing socket
    why = _unsafe_dir(dst, None)
    if why is None and sst.st_uid != dst.st_uid:
        why = f"holds a socket of uid {sst.st_uid}, not of its owner uid {dst.st_uid}"
    if why is not None:
        raise UdsscError(
            f"refusing to use this control socket: its directory {path.parent} {why}",
            file=str(path),
        )


_RETRY = {errno.EAGAIN, errno.ECONNREFUSED}


def _connect(path: Path, timeout_s: float) -> socket.socket:
    """A connected socket; a full listen queue (EAGAIN) or a restarting daemon (ECONNREFUSED)
    is retried for up to RETRY_S."""
    deadline = time.monotonic() + RETRY_S
    pause = 0.005
    while True:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(timeout_s)
        try:
            sock.connect(str(path))
        except OSError as err:
            sock.close()
            if err.errno in _RETRY and time.monotonic() + pause < deadline:
                time.sleep(pause)
                pause = min(pause * 2, 0.1)
                continue
            raise UdsscError(
                f"cannot reach the mainframe daemon: {err.strerror or err}", file=str(path)
            ) from None
        return sock


def request(path: str | Path, cmd: str, timeout_s: float = 5.0) -> dict[str, Any]:
    """Client side: send ``cmd`` to the daemon at ``path`` and return its reply."""
    path = Path(path)
    check_peer(path)
    sock = _connect(path, timeout_s)
    try:
        sock.sendall((json.dumps({"cmd": cmd}) + "\n").encode())
        buf = bytearray()
        while not buf.endswith(b"\n"):
            chunk = sock.recv(1 << 16)
            if not chunk:
                break
            buf += chunk
    except TimeoutError:
        raise UdsscError("the mainframe daemon did not answer", file=str(path)) from None
    except OSError as err:
        raise UdsscError(
            f"lost the mainframe daemon: {err.strerror or err}", file=str(path)
        ) from None
    finally:
        sock.close()
    try:
        reply: dict[str, Any] = json.loads(buf.decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise UdsscError("unreadable reply from the mainframe daemon", file=str(path)) from None
    if not isinstance(reply, dict):
        raise UdsscError("unreadable reply from the mainframe daemon", file=str(path))
    return reply
