"""``udssc replay RUN``: a recording played back into the control desk, at 1× or N×, with pause
and seek.

``Timeline`` is sans-IO: it reads a recording once and answers "what did the desk show at time
t" (the fleet frame at t, from the last pose, status, trajectory and events at or before t).
``serve`` is the asyncio loop that moves t on and sends frames to the page.
"""

from __future__ import annotations

import asyncio
import bisect
import json
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cityspec.errors import UdsscError
from cityspec.scenario import Scenario, load_scenario
from mainframe.desk import map_message
from mainframe.desk.server import DeskServer
from mainframe.observe import HORIZON_POINTS

REPLAY_COMMANDS = ("play", "pause", "seek", "speed", "status")
_LINK_TIMEOUT_S = 0.5
_POSE_FRESH_S = 0.1  # s, a human-driven car is "tracked" with a pose this fresh (pose_max_age)


def find_recording(run: Path) -> Path:
    """RUN/recording.mcap, RUN/mainframe/recording.mcap, or the file itself."""
    for p in (run, run / "recording.mcap", run / "mainframe" / "recording.mcap"):
        if p.is_file():
            return p
    raise UdsscError("no recording.mcap here (nor in mainframe/)", file=str(run))


@dataclass
class _Series:
    """One car's records of one kind, in time order (t = s since the recording's first one)."""

    t: list[float] = field(default_factory=list)
    rec: list[dict[str, Any]] = field(default_factory=list)

    def at(self, t: float) -> tuple[float, dict[str, Any]] | None:
        k = bisect.bisect_right(self.t, t) - 1
        return None if k < 0 else (self.t[k], self.rec[k])


class Timeline:
    """Everything the desk needs from one recording, indexed by replay time (s from its start)."""

    def __init__(self, path: Path) -> None:
        from mcap.exceptions import McapError
        from mcap.records import Attachment, Channel, Message
        from mcap.stream_reader import StreamReader

        self.path = path
        topics: dict[int, str] = {}
        self.poses: dict[int, _Series] = {}
        self.status: dict[int, _Series] = {}
        self.traj: dict[int, _Series] = {}
        self.logs: list[tuple[float, dict[str, Any]]] = []
        scenario_bytes: tuple[str, bytes] | None = None
        t0: int | None = None
        last_ns = 0
        try:
            with path.open("rb") as fh:
                for rec in StreamReader(fh).records:
                    if isinstance(rec, Channel):
                        topics[rec.id] = rec.topic
                    elif isinstance(rec, Attachment) and rec.name.startswith("scenario/"):
                        scenario_bytes = (rec.name.split("/", 1)[1], rec.data)
                    elif isinstance(rec, Message):
                        topic = topics.get(rec.channel_id, "")
                        if t0 is None:
                            t0 = rec.log_time
                        last_ns = max(last_ns, rec.log_time)
                        self._add(topic, (rec.log_time - t0) * 1e-9, rec.data)
        except (McapError, EOFError, ValueError, OSError):
            if t0 is None:
                raise UdsscError("not a readable udssc recording", file=str(path)) from None
        if scenario_bytes is None or t0 is None:
            raise UdsscError("the recording has no scenario or no messages", file=str(path))
        self.scenario = _scenario(*scenario_bytes)
        self.duration = (last_ns - t0) * 1e-9

    def _add(self, topic: str, t: float, data: bytes) -> None:
        if topic == "/udssc/poses":
            for p in json.loads(data)["poses"]:
                series = self.poses.setdefault(int(p["id"]), _Series())
                series.t.append(t)
                series.rec.append(p)
            return
        if topic == "/udssc/status":
            for p in json.loads(data)["statuses"]:
                series = self.status.setdefault(int(p["id"]), _Series())
                series.t.append(t)
                series.rec.append(p)
        elif topic == "/udssc/trajectory":
            for p in json.loads(data)["packets"]:
                ds = p.pop("ds_um")
                step = max(1, len(ds) // (HORIZON_POINTS - 1))
                # cumulative distance along the horizon at HORIZON_POINTS samples, m
                p["ahead"] = (np.cumsum([0, *ds[1:]]) * 1e-6)[::step].tolist()
                del p["v_um_s"]
                series = self.traj.setdefault(int(p["id"]), _Series())
                series.t.append(t)
                series.rec.append(p)
        elif topic == "/log":
            from foxglove_schemas_protobuf.Log_pb2 import Log

            msg = Log.FromString(data)
            self.logs.append((t, {"level": "info", "name": msg.name, "text": msg.message}))

    def frame(self, t: float) -> dict[str, Any]:
        """The fleet frame the desk showed at replay time ``t``."""
        sc = self.scenario
        cars, table = [], []
        t_exp: float | None = None
        state = "idle"
        for v in sc.vehicles:
            route = sc.routes[v.route]
            pose = self.poses.get(v.id, _Series()).at(t)
            st = self.status.get(v.id, _Series()).at(t)
            tr = self.traj.get(v.id, _Series()).at(t)
            if pose is not None and pose[1]["t"] is not None:
                t_exp = pose[1]["t"] if t_exp is None else max(t_exp, pose[1]["t"])
            desired, horizon = None, []
            if tr is not None and tr[1]["mode"] in ("run", "hold") and not v.human:
                s0 = tr[1]["s"] or 0.0
                pts = [
                    [round(c, 5) for c in route.pose_at(float(s0 + d))[:2]] for d in tr[1]["ahead"]
                ]
                desired, horizon = pts[0], pts
            if tr is not None:
                state = {"run": "run", "hold": "run"}.get(tr[1]["mode"], tr[1]["mode"])
            up = st is not None and t - st[0] <= _LINK_TIMEOUT_S
            srec = st[1] if st is not None else {}
            link = "up" if up else ("never" if st is None else "down")
            mode = srec.get("mode", "-")
            if v.human:  # no link, never commanded: tracked or not, as the live desk shows it
                link, mode = (
                    "none",
                    "tracked" if pose is not None and t - pose[0] <= _POSE_FRESH_S else "untracked",
                )
            cars.append(
                {
                    "id": v.id,
                    "x": None if pose is None else pose[1]["x"],
                    "y": None if pose is None else pose[1]["y"],
                    "theta": None if pose is None else pose[1]["theta"],
                    "pose_age_s": None if pose is None else round(t - pose[0], 3),
                    "desired": desired,
                    "horizon": horizon,
                    "mode": mode,
                    "link": link,
                    "error": srec.get("error", "none"),
                }
            )
            table.append(
                {
                    "vehicle_id": v.id,
                    "route": v.route,
                    "link": link,
                    "driver": v.driver,
                    "mode": mode,
                    "soc": srec.get("soc"),
                    "battery_v": None if "battery_mv" not in srec else srec["battery_mv"] / 1000,
                    "lateral_m": srec.get("lateral"),
                    "along_m": srec.get("along"),
                    "error": srec.get("error", "-"),
                }
            )
        k = bisect.bisect_right([e[0] for e in self.logs], t)
        events = [{"wall": f"+{e[0]:.1f}s", **e[1]} for e in self.logs[max(0, k - 40) : k]]
        return {"type": "frame", "state": state, "t": t_exp, "cars": cars, "table": table,
                "events": events, "replay_t": round(t, 3)}  # fmt: skip


def _scenario(name: str, data: bytes) -> Scenario:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / name
        p.write_bytes(data)
        return load_scenario(p)


class Player:
    """Replay time: runs at ``speed`` × wall time unless paused; seek jumps."""

    def __init__(self, timeline: Timeline, speed: float = 1.0, start: float = 0.0) -> None:
        self.timeline, self.speed, self.t, self.playing = timeline, speed, start, True

    def advance(self, dt_wall: float) -> None:
        if self.playing:
            self.t = min(self.t + dt_wall * self.speed, self.timeline.duration)

    def command(self, req: dict[str, Any]) -> dict[str, Any]:
        cmd = req.get("cmd")
        if cmd == "pause":
            self.playing = False
        elif cmd == "play":
            self.playing = True
        elif cmd == "seek":
            t = req.get("t")
            if not isinstance(t, int | float) or isinstance(t, bool):
                return {"ok": False, "message": "seek needs a time t (s)"}
            self.t = max(0.0, min(float(t), self.timeline.duration))
        elif cmd == "speed":
            x = req.get("speed")
            if not isinstance(x, int | float) or isinstance(x, bool) or not 0.05 <= x <= 100:
                return {"ok": False, "message": "speed must be in 0.05..100"}
            self.speed = float(x)
        return {"ok": True, "state": "playing" if self.playing else "paused",
                "message": f"t = {self.t:.1f} s at {self.speed:g}x"}  # fmt: skip


class Replay:
    """The desk in replay mode: ``start`` listens, ``run`` moves time on and sends frames."""

    def __init__(self, timeline: Timeline, host: str, port: int, speed: float = 1.0) -> None:
        self.timeline = timeline
        self.player = Player(timeline, speed)
        self.server = DeskServer(
            host, port, lambda cmd, origin: {"ok": False}, commands=REPLAY_COMMANDS
        )
        self.server.on_request = self.player.command

    async def start(self) -> None:
        hello = map_message(self.timeline.scenario, False)
        hello["replay"] = {"duration": round(self.timeline.duration, 3),
                           "file": str(self.timeline.path)}  # fmt: skip
        await self.server.start(hello)

    async def run(self, until_done: bool = False) -> None:
        """Until cancelled, or until the end of the recording with ``until_done``."""
        loop = asyncio.get_running_loop()
        last = loop.time()
        try:
            while True:
                await asyncio.sleep(0.1)
                now = loop.time()
                self.player.advance(now - last)
                last = now
                self.server.broadcast(self.timeline.frame(self.player.t))
                if until_done and self.player.t >= self.timeline.duration:
                    return
        finally:
            await self.server.close()
