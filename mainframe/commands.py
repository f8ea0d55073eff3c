"""The control socket's commands, as the daemon answers them: status, poses, preflight, and the
lifecycle commands with the preflight gate on ``arm``. Every command is logged with its origin."""

from __future__ import annotations

import asyncio
import socket
import struct
from typing import TYPE_CHECKING, Any

from mainframe.lifecycle import COMMANDS
from mainframe.pose_view import pose_rows
from mainframe.preflight import as_json, preflight

if TYPE_CHECKING:
    from mainframe.runner import MainframeDaemon


def _ids(ids: list[int]) -> str:
    return ", ".join(map(str, ids))


def safe_command(d: MainframeDaemon, cmd: str, origin: str = "ctl") -> dict[str, Any]:
    """``command``, but a fault in it becomes an error reply and a logged event, never a
    connection closed without an answer."""
    try:
        return command(d, cmd, origin)
    except Exception as err:  # the daemon keeps running whatever one command does
        if d.events is not None:
            d.events.log.error("command_failed", cmd=cmd, error=repr(err))
        return {"ok": False, "state": d.core.state.value, "message": f"failed: {err!r}"}


def command(d: MainframeDaemon, cmd: str, origin: str = "ctl") -> dict[str, Any]:
    now = d.clock()
    if cmd.startswith("refused:"):  # the desk turned a command away (no token)
        if d.events is not None:
            d.events.log.warning("command_refused", cmd=cmd[8:], origin=origin)
        d.observers.on_event(now, "warning", "command_refused", f"{cmd[8:]} from {origin}")
        return {"ok": False}
    if cmd == "status":
        return {
            "ok": True,
            **d.core.summary(now),
            "lateness": d.lateness.summary(),
            "sent": dict(d.send_counts),
            "pose_source": d.pose_source.stats(),
        }
    if cmd == "poses":
        return {"ok": True, "state": d.core.state.value, "poses": pose_rows(d.core, now)}
    if cmd == "preflight":
        rows = preflight(d.core, now)
        bad = [r.vehicle_id for r in rows if not r.ready]
        return {
            "ok": not bad,
            "state": d.core.state.value,
            "message": f"not ready: cars {_ids(bad)}" if bad else "every car is ready",
            "cars": as_json(rows),
        }
    forced = cmd == "force_arm"
    if cmd == "arm" and d.core.state.value != "armed":
        bad_rows = [r for r in preflight(d.core, now) if not r.ready]
        if bad_rows:
            why = "; ".join(f"car {r.vehicle_id}: {r.failures()[0]}" for r in bad_rows[:5])
            message = (
                f"preflight failed for cars {_ids([r.vehicle_id for r in bad_rows])} ({why}); "
                "see `ctl preflight`, or `ctl arm --force`"
            )
            if d.events is not None:
                d.events.log.warning("command", cmd=cmd, origin=origin, ok=False, message=message)
            d.observers.on_event(now, "warning", "command", f"arm from {origin}: {message}")
            return {"ok": False, "state": d.core.state.value, "message": message}
    if forced:
        cmd = "arm"
    if cmd not in COMMANDS:
        return {
            "ok": False,
            "state": d.core.state.value,
            "message": f"unknown command {cmd!r}",
        }
    res = d.core.command(now, cmd)
    if d.events is not None:
        d.events.log.info(
            "command",
            cmd=cmd,
            origin=origin,
            ok=res.ok,
            state=res.state,
            message=res.message,
            force=forced,
        )
    d.observers.on_event(
        now,
        "info" if res.ok else "warning",
        "command",
        f"{cmd} from {origin}: {res.message or res.state}",
    )
    return {"ok": res.ok, "state": res.state, "message": res.message}


def peer_name(writer: asyncio.StreamWriter) -> str:
    """'ctl uid N' for the control socket's peer (SO_PEERCRED), 'ctl' if unknown."""
    sock = writer.get_extra_info("socket")
    try:
        cred = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
        _pid, uid, _gid = struct.unpack("3i", cred)
    except (OSError, AttributeError):
        return "ctl"
    return f"ctl uid {uid}"
