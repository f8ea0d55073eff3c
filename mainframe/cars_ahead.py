"""The car ahead of every car, for the fleet supervisor's gap rule: on its own route or on a
stretch of road another route shares. The segment tables are built once from the map; per tick
it is a handful of (cars × cars) numpy operations, no Python loop over cars.

A car that has just turned off a shared stretch still has its body over the other road: it
counts as ahead of the cars on that road until it is γ past the split and its rear is clear of
their lane (where two roads part at a shallow angle that takes longer than γ)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from mainframe.roadmap import RoadMap

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


_CLEARANCE = 0.04  # m between two bodies side by side beyond their widths (tracking, heading)
_LOOK_BACK_MAX = 1.0  # m past a split, at most
_STEP = 0.01  # m


def split_look_back(roadmap: RoadMap, gamma: float, length: float, width: float) -> FloatArray:
    """m, (routes b, routes a): how far past where route b leaves route a a car on b still counts
    as ahead of the cars on a: γ, or longer until its rear is ``width`` + a margin off a's centre
    line for good."""
    n_r = len(roadmap.routes)
    out = np.full((n_r, n_r), gamma)
    x = np.arange(0.0, _LOOK_BACK_MAX, _STEP)
    for b, route_b in enumerate(roadmap.routes):
        starts = roadmap.starts[b]
        ends = np.append(starts[1:], roadmap.length[b])
        for a, route_a in enumerate(roadmap.routes):
            on = roadmap.on_other[b][a]
            if a == b or not np.any(np.isfinite(on)):
                continue
            shared = np.isfinite(on)
            for k in np.flatnonzero(shared & ~np.roll(shared, -1)).tolist():
                split_a = on[k] + (ends[k] - starts[k])
                ua = np.mod(split_a + np.arange(-0.5, 1.5, 0.5 * _STEP), roadmap.length[a])
                xa, ya, _ = route_a.poses(np.minimum(ua, np.nextafter(roadmap.length[a], 0.0)))
                rear = np.mod(ends[k] + x - 0.5 * length, roadmap.length[b])
                xb, yb, _ = route_b.poses(np.minimum(rear, np.nextafter(roadmap.length[b], 0.0)))
                off = np.min(np.hypot(xb[:, None] - xa[None, :], yb[:, None] - ya[None, :]), axis=1)
                close = np.flatnonzero(off < width + _CLEARANCE)
                clear_at = x[close[-1]] + _STEP if close.size else 0.0
                out[b, a] = max(out[b, a], min(clear_at, _LOOK_BACK_MAX))
    return out


class CarsAhead:
    """One row per car; ``route`` gives each row's route index on ``roadmap``; ``look_back``
    (routes, routes) as from ``split_look_back``."""

    def __init__(
        self, roadmap: RoadMap, route: npt.NDArray[np.intp], look_back: FloatArray
    ) -> None:
        self.route = route
        n_r = len(roadmap.routes)
        # (routes b, routes a, k): where route b leaves route a, on b and on a (nan: padding),
        # and each row's look-back there.
        k_max = max([1] + [len(roadmap.splits[b][a]) for b in range(n_r) for a in range(n_r)])
        split_b = np.full((n_r, n_r, k_max), np.nan)
        split_a = np.full((n_r, n_r, k_max), np.nan)
        for b in range(n_r):
            for a in range(n_r):
                sp = roadmap.splits[b][a]
                split_b[b, a, : len(sp)] = sp[:, 0]
                split_a[b, a, : len(sp)] = sp[:, 1]
        self._split_b = split_b[route]
        """m, (rows, routes a, k): where each row's route leaves route a"""
        self._split_a = split_a[route]
        """m, (rows, routes a, k): the same places on route a"""
        self._look_back_rows = np.asarray(look_back, dtype=np.float64)[route][:, :, None]
        """m, (rows, routes a, 1): how far past a split each row counts on route a"""
        self._length_a = roadmap.length[None, :, None]
        self.n = n = route.size
        self._length = roadmap.length[route]
        """m, each row's route length"""
        # Every route's segment starts in one increasing table, each route 1 m past the last.
        base, at = [], 0.0
        for r in range(n_r):
            base.append(at)
            at += float(roadmap.length[r]) + 1.0
        first = np.cumsum([0] + [len(roadmap.starts[r]) for r in range(n_r)])
        self._keys = np.concatenate([roadmap.starts[r] + base[r] for r in range(n_r)])
        self._local = np.concatenate([roadmap.starts[r] for r in range(n_r)])
        # (segment, route a): where that segment starts on route a (nan: not on a).
        self._on = np.concatenate(
            [np.stack([roadmap.on_other[b][a] for a in range(n_r)], axis=1) for b in range(n_r)]
        )
        self._base = np.array(base)[route]
        self._lo = first[:-1][route]
        self._hi = first[1:][route] - 1
        self._rows = np.arange(n)
        self._routes_a = np.arange(n_r)

    def _on_routes(self, wrapped: FloatArray) -> FloatArray:
        """m, (rows, routes): each row's wrapped position as a position on every route."""
        k = self._keys.searchsorted(wrapped + self._base, side="right") - 1
        k = np.minimum(np.maximum(k, self._lo), self._hi)
        return self._on[k] + (wrapped - self._local[k])[:, None]

    def _past_splits(self, wrapped: FloatArray, length: FloatArray) -> FloatArray:
        """m, (rows, routes a): where each row counts on route a after turning off it: where it
        left a plus how far it has come since (nan when it is farther past the split than it
        counts, or never was on a)."""
        since = np.mod(wrapped[:, None, None] - self._split_b, length[:, None, None])
        since = np.where(since < self._look_back_rows, since, np.nan)
        at = np.mod(self._split_a + since, self._length_a)
        # The nearest split behind the row (nan where none is near).
        k = np.where(np.isnan(since), np.inf, since).argmin(axis=2)
        return at[self._rows[:, None], self._routes_a[None, :], k]

    def find(
        self, pos: FloatArray, disp: FloatArray, vel: FloatArray, alive: BoolArray, lookahead: float
    ) -> tuple[FloatArray, FloatArray, IntArray]:
        """Per car: the predicted position (m, in the car's own command coordinates) and speed of
        the car ahead over the horizon (inf / 0 when none), and its row (−1 when none).
        ``pos`` m unwrapped, ``disp`` and ``vel`` (rows, k) each car's predicted motion."""
        n, k_n = self.n, disp.shape[1]
        s_lead = np.full((n, k_n), math.inf)
        v_lead = np.zeros((n, k_n))
        leader = np.full(n, -1, dtype=np.int64)
        length = self._length
        wrapped = np.mod(pos, length)
        cand = self._on_routes(wrapped)
        # A car just past where the roads part still has its body over them: counted where it
        # would be on the other road, up to its look-back past the split.
        cand = np.where(np.isnan(cand), self._past_splits(wrapped, length), cand)
        cand[self._rows, self.route] = wrapped
        cand[~alive] = np.nan
        cand[np.isnan(cand)] = math.inf  # never ahead (cheaper here than on the cars × cars)
        # d[i, j]: how far car j is ahead of car i along i's route, wrapped into [0, length);
        # the difference lies within one length either way, so one add or subtract does what
        # np.mod does, bit for bit, at a fraction of its cost.
        d = cand.T[self.route] - wrapped[:, None]
        span = length[:, None]
        d = np.where(d < 0.0, d + span, np.where(d >= span, d - span, d))
        d[self._rows, self._rows] = math.inf
        j = d.argmin(axis=1)
        gap = d[self._rows, j]
        has = gap <= lookahead
        ra, jj = has.nonzero()[0], j[has]
        s_lead[ra] = (pos[ra] + gap[ra])[:, None] + disp[jj]
        v_lead[ra] = vel[jj]
        leader[ra] = jj
        return s_lead, v_lead, leader
