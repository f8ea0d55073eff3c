"""What the supervisor knows of the map: which routes share which road, where each route enters
each conflict zone, which roads through a zone conflict, and a vectorised projection of measured
poses onto routes. Built once from the routes and zones; pure numpy per tick.

Two routes share a stretch of road where they run over the same segment (the same segment id):
a car there is on both routes, at the same offset into the segment. Two crossings of a zone
conflict unless they are the same road (their entry, and the road 0.5 m before it, lie on a shared
segment at the same place).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cityspec.scenario import ConflictZone
from cityspec.track import Route

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

_SAME_PLACE = 0.01  # m: two crossings' entries this close on a shared segment are one road
_TABLE_STEP = 0.01  # m between the tabulated points of a route
_SAME_APPROACH = 0.5  # m upstream of two entries that must be shared road too for one road


@dataclass(frozen=True)
class ZoneEntry:
    """Where one route passes through one conflict zone."""

    zone: int
    """index of the zone"""
    zone_id: str
    """zone name"""
    route: int
    """index of the route"""
    s: float
    """m, route position where the zone begins"""
    length: float
    """m, the zone's length along this route"""
    control_length: float
    """m, the control zone upstream of ``s``"""


class RoadMap:
    """Routes (indexed 0..R−1 in the order given) and zones, for the supervisor."""

    def __init__(self, routes: Mapping[str, Route], zones: Sequence[ConflictZone] = ()) -> None:
        self.route_ids = list(routes)
        self.routes = [routes[r] for r in self.route_ids]
        self.index = {r: i for i, r in enumerate(self.route_ids)}
        self.length = np.array([r.length for r in self.routes])
        self.starts = [np.asarray(r.offsets[:-1]) for r in self.routes]
        seg_ids = [[g.id for g in r.segments] for r in self.routes]
        # on_other[b][a][k]: s on route a where segment k of route b starts (nan: not on a).
        self.on_other: list[list[FloatArray]] = []
        for ids_b in seg_ids:
            row = []
            for a, ids_a in enumerate(seg_ids):
                where = {sid: self.starts[a][k] for k, sid in enumerate(ids_a)}
                row.append(np.array([where.get(sid, np.nan) for sid in ids_b]))
            self.on_other.append(row)
        # splits[b][a]: (k, 2) where each stretch of road route b shares with route a ends, as
        # (m on b, m on a): where b leaves a.
        self.splits: list[list[FloatArray]] = []
        for b in range(len(seg_ids)):
            ends_b = np.append(self.starts[b][1:], self.length[b])
            row_s: list[FloatArray] = []
            for a in range(len(seg_ids)):
                on = self.on_other[b][a]
                shared = np.isfinite(on)
                last = np.flatnonzero(shared & ~np.roll(shared, -1) & (a != b))
                row_s.append(
                    np.array(
                        [(ends_b[k], on[k] + ends_b[k] - self.starts[b][k]) for k in last]
                    ).reshape(-1, 2)
                )
            self.splits.append(row_s)
        self.shares = [
            [bool(np.any(np.isfinite(self.on_other[b][a]))) for a in range(len(self.routes))]
            for b in range(len(self.routes))
        ]
        """shares[b][a]: some segment of route b is also on route a"""
        self.entries: list[ZoneEntry] = []
        for zi, z in enumerate(zones):
            for c in z.crossings:
                if c.route in self.index:
                    self.entries.append(
                        ZoneEntry(zi, z.id, self.index[c.route], c.s, c.length, c.control_length)
                    )
        self.n_zones = len(zones)
        self._tabulate()
        self.by_route: list[list[int]] = [[] for _ in self.routes]
        """entry indices per route"""
        for k, e in enumerate(self.entries):
            self.by_route[e.route].append(k)
        n = len(self.entries)
        self.conflict = np.zeros((n, n), dtype=bool)
        """conflict[p, q]: entries p and q are different roads through the same zone"""
        for p, ep in enumerate(self.entries):
            for q, eq in enumerate(self.entries):
                if p != q and ep.zone == eq.zone:
                    self.conflict[p, q] = not self._same_road(ep, eq)

    def _same_road(self, a: ZoneEntry, b: ZoneEntry) -> bool:
        if a.route == b.route:
            return True
        # One road only if it is one road into the zone too: where two roads merge right at the
        # zone's entry, their cars meet there.
        s_a = np.mod(np.array([a.s, a.s - _SAME_APPROACH]), self.length[a.route])
        s_on_b = self.map_to(a.route, b.route, s_a)
        if not np.all(np.isfinite(s_on_b)):
            return False
        ref = np.array([b.s, b.s - _SAME_APPROACH])
        span = self.length[b.route]
        d = (s_on_b - ref + 0.5 * span) % span
        return bool(np.all(np.abs(d - 0.5 * span) < _SAME_PLACE))

    def segment_of(self, route: int, s_wrapped: FloatArray) -> IntArray:
        """Segment index of each wrapped position on ``route``."""
        idx = np.searchsorted(self.starts[route], s_wrapped, side="right") - 1
        return np.clip(idx, 0, len(self.starts[route]) - 1)

    def map_to(self, route_b: int, route_a: int, s_b: FloatArray) -> FloatArray:
        """m, positions ``s_b`` (wrapped) on route b as positions on route a (nan: not on a)."""
        if route_a == route_b:
            return s_b
        k = self.segment_of(route_b, s_b)
        return self.on_other[route_b][route_a][k] + (s_b - self.starts[route_b][k])

    def past_split(self, route_b: int, route_a: int, s_b: FloatArray, reach: float) -> FloatArray:
        """m, positions ``s_b`` (wrapped) on route b less than ``reach`` past where b leaves
        route a, as positions on route a continued past the split (wrapped; nan elsewhere)."""
        out = np.full(s_b.shape, np.nan)
        since = np.full(s_b.shape, reach)
        for split_b, split_a in self.splits[route_b][route_a].tolist():
            d = np.mod(s_b - split_b, self.length[route_b])
            nearer = d < since  # the nearest split behind each position
            out = np.where(nearer, np.mod(split_a + d, self.length[route_a]), out)
            since = np.where(nearer, d, since)
        return out

    def wrap(self, route: int, s: FloatArray) -> FloatArray:
        """m, positions wrapped into [0, length) of ``route``."""
        return np.mod(s, self.length[route])

    def project(
        self, route: IntArray, s_hint: FloatArray, x: FloatArray, y: FloatArray, iterations: int = 2
    ) -> FloatArray:
        """m, unwrapped positions on each car's ``route`` nearest (x, y), found from ``s_hint``
        (same unwrapping) by Newton steps along the path tangent (sub-mm from a few cm off)."""
        s = s_hint.copy()
        length = self.length[route]
        base = self._base[route]
        for _ in range(iterations):
            q = np.mod(s, length) + base
            px = np.interp(q, self._tab_s, self._tab_x)
            py = np.interp(q, self._tab_s, self._tab_y)
            c = np.interp(q, self._tab_s, self._tab_c)
            sn = np.interp(q, self._tab_s, self._tab_sn)
            s = s + ((x - px) * c + (y - py) * sn) / np.maximum(np.hypot(c, sn), 1e-9)
        return s

    def _tabulate(self) -> None:
        # Every route's centre line every ≤ 1 cm, end to end in one table (1 m apart), so one
        # np.interp serves the whole fleet; chords of the tightest arc sit < 0.1 mm off it.
        parts_s, parts_x, parts_y, parts_c, parts_sn, base = [], [], [], [], [], []
        at = 0.0
        for r in self.routes:
            n = max(2, int(np.ceil(r.length / _TABLE_STEP)) + 1)
            u = np.linspace(0.0, r.length, n)
            x, y, th = r.poses(np.minimum(u, np.nextafter(r.length, 0.0)))
            base.append(at)
            parts_s.append(u + at)
            parts_x.append(x)
            parts_y.append(y)
            parts_c.append(np.cos(th))
            parts_sn.append(np.sin(th))
            at += r.length + 1.0
        self._base = np.array(base)
        self._tab_s = np.concatenate(parts_s)
        self._tab_x = np.concatenate(parts_x)
        self._tab_y = np.concatenate(parts_y)
        self._tab_c = np.concatenate(parts_c)
        self._tab_sn = np.concatenate(parts_sn)
