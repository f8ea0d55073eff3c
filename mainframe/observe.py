"""What the daemon shows and records of a run: the hooks the runner calls, and the fleet's live
picture that the control desk and the recorder both draw from.

``LiveFleet`` is sans-IO: it keeps each car's latest measured pose and builds, for a given ``now``,
every car's desired point and 2 s horizon from its profile. The runner calls the observers'
hooks; nothing here touches a socket or a clock.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from cityspec.wire import Status
from mainframe.core import CavSpec, MainframeCore, TickOutput
from mainframe.fleet import FleetRow

HORIZON_POINTS = 9
"""points drawn along each car's 2 s horizon"""


@dataclass(frozen=True)
class CarView:
    """One car as the desk draws it."""

    id: int
    """vehicle id"""
    x: float | None
    """m, measured x (None before the first pose)"""
    y: float | None
    """m, measured y"""
    theta: float | None
    """rad, measured heading"""
    pose_age_s: float | None
    """s since the last pose"""
    desired: tuple[float, float] | None
    """m, where its profile puts it now (None before the start)"""
    horizon: list[tuple[float, float]]
    """m, its next 2 s along the route, HORIZON_POINTS points"""
    mode: str
    """what the car reports ('-' if never heard)"""
    link: str
    """'up', 'down' or 'never'"""
    error: str
    """the car's current failsafe cause ('none' while it drives)"""


class Observer(Protocol):
    """The runner's hooks. ``now`` is the daemon clock (s); ``t`` experiment time or None."""

    wants_poses: bool
    """False: on_pose is not called (the live fleet holds every car's last pose anyway)"""

    def on_pose(
        self, now: float, t: float | None, vehicle_id: int, x: float, y: float, theta: float
    ) -> None: ...

    def on_tick(self, now: float, t: float | None, out: TickOutput) -> None: ...

    def on_status(self, now: float, t: float | None, st: Status) -> None: ...

    def on_event(self, now: float, level: str, name: str, text: str) -> None: ...

    def flush(self) -> None: ...

    async def close(self) -> None: ...


class LiveFleet:
    """Each car's latest pose, and views of the whole fleet at a given time."""

    def __init__(self, cavs: Sequence[CavSpec]) -> None:
        self.cavs = list(cavs)
        self._pose: dict[int, tuple[float, float, float, float]] = {}
        self._cache: tuple[float, list[CarView]] | None = None
        self.rows: list[FleetRow] = []
        """the core's fleet rows of the last view (one fleet_rows call a frame)"""

    def pose(self, now: float, vehicle_id: int, x: float, y: float, theta: float) -> None:
        self._pose[vehicle_id] = (now, x, y, theta)

    def views(self, now: float, core: MainframeCore, horizon_s: float) -> list[CarView]:
        """Every car's view at ``now``; the desk and the recorder ask on the same tick, so the
        last answer is kept for that tick."""
        if self._cache is not None and self._cache[0] == now:
            return self._cache[1]
        out = self._views(now, core, horizon_s)
        self._cache = (now, out)
        return out

    def _views(self, now: float, core: MainframeCore, horizon_s: float) -> list[CarView]:
        t = core.experiment_time(now)
        self.rows = core.fleet_rows(now)
        rows = {r.vehicle_id: r for r in self.rows}
        now_err = {
            link.vehicle_id: link.last.error.name.lower() if link.last is not None else "none"
            for link in core.links
        }
        pts: np.ndarray | None = None
        if t is not None:
            # Every car's profile at once (the core's bank), then one position call per route.
            ts = np.rint((t + np.linspace(0.0, horizon_s, HORIZON_POINTS)) * 1e6).astype(np.int64)
            s_all, _ = core.bank.eval(ts)
            pts = np.empty((len(self.cavs), HORIZON_POINTS, 2))
            for route, idx in self._groups():
                x, y = route.position(s_all[idx].ravel())
                pts[idx, :, 0] = x.reshape(len(idx), -1)
                pts[idx, :, 1] = y.reshape(len(idx), -1)
            pts = np.round(pts, 4)
        out = []
        for k, cav in enumerate(self.cavs):
            p = self._pose.get(cav.vehicle_id)
            row = rows.get(cav.vehicle_id)
            desired: tuple[float, float] | None = None
            horizon: list[tuple[float, float]] = []
            if pts is not None and not cav.human:  # a human car has no plan to draw
                line = pts[k].tolist()
                desired = (line[0][0], line[0][1])
                horizon = [(a, b) for a, b in line]
            out.append(
                CarView(
                    cav.vehicle_id,
                    None if p is None else round(p[1], 4),
                    None if p is None else round(p[2], 4),
                    None if p is None else round(p[3], 4),
                    None if p is None else round(now - p[0], 3),
                    desired,
                    horizon,
                    row.mode if row else "-",
                    row.link if row else "never",
                    now_err.get(cav.vehicle_id, "none"),
                )
            )
        return out

    def _groups(self) -> list[tuple[Any, np.ndarray]]:
        """(route, row indices) of the cars on each route."""
        by: dict[str, list[int]] = {}
        for k, cav in enumerate(self.cavs):
            by.setdefault(cav.route_id, []).append(k)
        return [(self.cavs[ix[0]].route, np.array(ix)) for ix in by.values()]


class Observers:
    """Every observer of the daemon, fed through one set of hooks; keeps the live fleet."""

    def __init__(self, fleet: LiveFleet) -> None:
        self.fleet = fleet
        self.all: list[Observer] = []

    def on_pose(
        self, now: float, t: float | None, vehicle_id: int, x: float, y: float, theta: float
    ) -> None:
        self.fleet._pose[vehicle_id] = (now, x, y, theta)  # 100 Hz per car: no call layers
        for o in self.all:
            if o.wants_poses:
                o.on_pose(now, t, vehicle_id, x, y, theta)

    def on_tick(self, now: float, t: float | None, out: TickOutput) -> None:
        for o in self.all:
            o.on_tick(now, t, out)

    def on_status(self, now: float, t: float | None, st: Status) -> None:
        for o in self.all:
            o.on_status(now, t, st)

    def on_event(self, now: float, level: str, name: str, text: str) -> None:
        for o in self.all:
            o.on_event(now, level, name, text)

    def flush(self) -> None:
        for o in self.all:
            o.flush()

    async def close(self) -> None:
        for o in self.all:
            await o.close()
        self.all = []
