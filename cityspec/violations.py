"""Limit violations of a run on a scenario: one rule set for the planner's SUMO runs and the
closed-loop simulation (docs/planner.md, *Violations*).

Pure numpy on recorded tracks. Every quantity is in the caller's units: map lengths (route
positions, S, L, the car) are multiplied by ``k`` (the scale for full-scale planner runs, 1 for
testbed runs with ``Scenario.testbed_limits()``).

Kinds, checked where the coordinator's constraints hold:

- ``v_min`` / ``v_max``: speed inside a control zone below v_min or above v_max. A car that
  entered the control zone slower than v_min (from rest, or stopped upstream) is held to its
  entry speed instead of v_min on that pass.
- ``u_min`` / ``u_max``: acceleration inside a control zone outside [u_min, u_max].
- ``rear_end``: inside a control zone, the centre gap to the car ahead on the same road below
  γ + h·v of the follower.
- ``zone_overlap``: two cars approaching on different roads inside one conflict zone at once,
  by footprint (nose past the zone start, tail not yet past its end).
- ``fifo``: a car that entered a zone's control zone later (by more than ``Tolerance.tie``)
  reached the conflict zone earlier.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cityspec.scenario import Limits, Scenario

FloatArray = npt.NDArray[np.float64]

KINDS = ("v_min", "v_max", "u_min", "u_max", "rear_end", "zone_overlap", "fifo")


@dataclass(frozen=True)
class Track:
    """One car's recorded run."""

    vehicle: int
    """vehicle id"""
    route: str
    """route id"""
    s0: float
    """m (caller's units), start position of the centre on the route"""
    travel: FloatArray
    """m, distance the centre has driven since the start, per sample"""
    v: FloatArray
    """m/s, speed per sample"""


@dataclass(frozen=True)
class Tolerance:
    """Slack on the limits for measurement noise (caller's units)."""

    speed: float = 1e-3
    """m/s"""
    accel: float = 1e-3
    """m/s²"""
    gap: float = 1e-3
    """m"""
    accel_window: float = 0.0
    """s, the acceleration is the speed difference over this window (0: adjacent samples)"""
    speed_window: float = 0.0
    """s, the speed limits are checked on the mean speed over this window, the distance covered
    divided by the time (0: the samples' speed)"""
    tie: float = 0.0
    """s, control-zone entries closer than this are simultaneous for the FIFO check (0: 1.5
    samples); a coordinator orders those at random"""


@dataclass(frozen=True)
class Violation:
    """One breach of a limit, at its first sample (a run of consecutive samples counts once)."""

    id: int
    """vehicle id"""
    t: float
    """s, first sample"""
    what: str
    """kind (KINDS), with ':zone' for the zone kinds"""
    value: float
    """the worst value over the run of samples (m/s, m/s², m, or s of overlap / inversion)"""
    limit: float
    """the limit it breached"""

    def as_dict(self) -> dict[str, object]:
        return {
            "id": self.id,
            "t": round(self.t, 3),
            "what": self.what,
            "value": round(self.value, 4),
            "limit": round(self.limit, 4),
        }


@dataclass(frozen=True)
class _Pass:
    vehicle: int
    zone: str
    lane: str
    t_control: float
    """s, centre enters the control zone (first sample if it started inside)"""
    t_zone: float
    """s, centre reaches the conflict zone (inf if not within the run)"""
    t_in: float
    """s, nose past the zone start"""
    t_out: float
    """s, tail past the zone end"""
    first: int
    """sample index of control-zone entry"""
    last: int
    """sample index where the centre reaches the conflict zone (exclusive)"""


def _cross(t: FloatArray, x: FloatArray, level: float) -> float:
    """s, first time x reaches level (linear between samples); -inf if already, inf if never."""
    idx = np.nonzero(x >= level)[0]
    if idx.size == 0:
        return math.inf
    j = int(idx[0])
    if j == 0:
        return -math.inf
    f = (level - x[j - 1]) / (x[j] - x[j - 1])
    return float(t[j - 1] + f * (t[j] - t[j - 1]))


def _lane(sc: Scenario, route: str, s: float) -> str:
    """The road a route approaches position s on: the id of the segment just before it."""
    r = sc.routes[route]
    i, _ = r.locate(s - 1e-6)
    return r.segments[i].id


def _passes(sc: Scenario, t: FloatArray, tr: Track, k: float) -> list[_Pass]:
    r = sc.routes[tr.route]
    length = r.length * k
    u = tr.s0 + tr.travel
    half = sc.vehicle.length * k / 2
    out = []
    for z, c in sc.zones_on(tr.route):
        lane = _lane(sc, tr.route, c.s)
        zs, L, S = c.s * k, c.control_length * k, c.length * k
        m_lo = math.floor((u[0] - zs - S - half) / length)
        m_hi = math.ceil((u[-1] - zs + L) / length)
        for m in range(m_lo, m_hi + 1):
            base = zs + m * length
            if u[-1] < base - L or u[0] >= base + S + half:
                continue  # never reached within the run, or already behind at the start
            t_ctl = _cross(t, u, base - L)
            t_zone = _cross(t, u, base)
            if t_zone == -math.inf:  # started inside the conflict zone: not coordinated
                continue
            first = int(np.searchsorted(u, base - L, side="left"))
            last = int(np.searchsorted(u, base, side="left"))
            out.append(
                _Pass(
                    tr.vehicle,
                    z.id,
                    lane,
                    float(t[0]) if t_ctl == -math.inf else t_ctl,
                    t_zone,
                    max(_cross(t, u + half, base), float(t[0])),
                    _cross(t, u - half, base + S),
                    first,
                    last,
                )
            )
    return out


def _runs(mask: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, end) index runs where mask is True."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.nonzero(d == 1)[0].tolist(), np.nonzero(d == -1)[0].tolist(), strict=True))


def _accel(t: FloatArray, v: FloatArray, window: float) -> FloatArray:
    """m/s² at each sample (the last repeats); over ``window`` s when it is > 0."""
    if t.size < 2:
        return np.zeros_like(v)
    if window <= 0:
        a = np.diff(v) / np.diff(t)
        return np.concatenate([a, a[-1:]])
    lo = np.interp(t - window / 2, t, v)
    hi = np.interp(t + window / 2, t, v)
    span = np.minimum(t + window / 2, t[-1]) - np.maximum(t - window / 2, t[0])
    return np.where(span > 0, (hi - lo) / np.where(span > 0, span, 1.0), 0.0)


def _mean_speed(t: FloatArray, travel: FloatArray, v: FloatArray, window: float) -> FloatArray:
    """m/s at each sample: the distance covered over ``window`` s centred on it (shortened at
    the ends) over that time; ``v`` itself when the window is 0."""
    if window <= 0 or t.size < 2:
        return v
    lo = np.maximum(t - window / 2, t[0])
    hi = np.minimum(t + window / 2, t[-1])
    span = hi - lo
    moved = np.interp(hi, t, travel) - np.interp(lo, t, travel)
    return np.where(span > 0, moved / np.where(span > 0, span, 1.0), v)


def _leader_gaps(sc: Scenario, tracks: Sequence[Track], k: float) -> FloatArray:
    """(N, T) centre gap (m) to the nearest car ahead on the same segment or on the follower's
    next segment; inf without one."""
    n, nt = len(tracks), tracks[0].travel.size
    seg_ids: dict[str, int] = {}
    seg = np.empty((n, nt), dtype=np.int64)
    off = np.empty((n, nt))
    seg_len = np.empty((n, nt))
    nxt = np.empty((n, nt), dtype=np.int64)
    for a, tr in enumerate(tracks):
        r = sc.routes[tr.route]
        ids = [seg_ids.setdefault(g.id, len(seg_ids)) for g in r.segments]
        starts = np.asarray(r.offsets[:-1]) * k
        lens = np.asarray([g.length for g in r.segments]) * k
        pos = np.mod(tr.s0 + tr.travel, r.length * k)
        i = np.clip(np.searchsorted(starts, pos, side="right") - 1, 0, len(ids) - 1)
        seg[a] = np.asarray(ids)[i]
        off[a] = pos - starts[i]
        seg_len[a] = lens[i]
        nxt[a] = np.asarray(ids[1:] + ids[:1])[i]
    # per sample: cars sorted by (segment, offset); the next one in order on the same segment
    key = seg.astype(np.float64) * (1.0 + float(np.max(seg_len))) + off
    order = np.argsort(key, axis=0, kind="stable")
    cols = np.arange(nt)[None, :]
    s_seg, s_off = seg[order, cols], off[order, cols]
    ahead = np.full((n, nt), math.inf)
    if n > 1:
        same = s_seg[1:] == s_seg[:-1]
        ahead[:-1] = np.where(same, s_off[1:] - s_off[:-1], math.inf)
    gap = np.full((n, nt), math.inf)
    gap[order, cols] = ahead
    # else the rearmost car on the follower's next segment
    first = np.full((len(seg_ids), nt), math.inf)
    np.minimum.at(first, (seg, np.broadcast_to(cols, seg.shape)), off)
    d_next = seg_len - off + first[nxt, np.broadcast_to(cols, nxt.shape)]
    return np.where(np.isfinite(gap), gap, d_next)


def check(
    sc: Scenario,
    t: FloatArray,
    tracks: Sequence[Track],
    lim: Limits,
    k: float,
    tol: Tolerance = Tolerance(),
) -> list[Violation]:
    """Every violation of the kinds in KINDS, sorted by time. All tracks share the times t."""
    out: list[Violation] = []
    if not tracks or t.size == 0:
        return out
    passes = {tr.vehicle: _passes(sc, t, tr, k) for tr in tracks}
    gaps = _leader_gaps(sc, tracks, k)
    for a, tr in enumerate(tracks):
        acc = _accel(t, tr.v, tol.accel_window)
        mean_v = _mean_speed(t, tr.travel, tr.v, tol.speed_window)
        for ps in passes[tr.vehicle]:
            sl = slice(ps.first, ps.last)
            tt, v, u, g = t[sl], mean_v[sl], acc[sl], gaps[a, sl]
            if tt.size == 0:
                continue
            v_floor = min(lim.v_min, float(mean_v[ps.first])) if ps.first > 0 else 0.0
            delta = lim.gamma + lim.h * v
            tests = (
                ("v_min", v < v_floor - tol.speed, v, v_floor, np.min),
                ("v_max", v > lim.v_max + tol.speed, v, lim.v_max, np.max),
                ("u_min", u < lim.u_min - tol.accel, u, lim.u_min, np.min),
                ("u_max", u > lim.u_max + tol.accel, u, lim.u_max, np.max),
                ("rear_end", g < delta - tol.gap, g - delta, 0.0, np.min),
            )
            for what, bad, val, limit, worst in tests:
                for i, j in _runs(bad):
                    lim_v = limit
                    out.append(
                        Violation(tr.vehicle, float(tt[i]), what, float(worst(val[i:j])), lim_v)
                    )
    tie = tol.tie or 1.5 * float(t[1] - t[0])
    out += _zone_checks([p for ps in passes.values() for p in ps], tie)
    return sorted(out, key=lambda x: (x.t, x.id, x.what))


def _zone_checks(passes: list[_Pass], tie: float) -> list[Violation]:
    out: list[Violation] = []
    by_zone: dict[str, list[_Pass]] = {}
    for p in passes:
        by_zone.setdefault(p.zone, []).append(p)
    for zid, ps in by_zone.items():
        ps.sort(key=lambda p: p.t_in)
        for i, a in enumerate(ps):
            for b in ps[i + 1 :]:
                if b.t_in >= a.t_out:
                    continue
                if a.lane != b.lane and a.vehicle != b.vehicle:
                    overlap = min(a.t_out, b.t_out) - b.t_in
                    out.append(Violation(b.vehicle, b.t_in, f"zone_overlap:{zid}", overlap, 0.0))
        for a in ps:
            for b in ps:
                if b.t_control > a.t_control + tie and b.t_zone < a.t_zone:
                    late = min(a.t_zone, 1e9) - b.t_zone
                    out.append(Violation(b.vehicle, b.t_zone, f"fifo:{zid}", late, 0.0))
    return out


def counts(violations: Sequence[Violation]) -> dict[str, int]:
    """Violations per kind (every kind listed, zone kinds summed over zones)."""
    got = dict.fromkeys(KINDS, 0)
    for x in violations:
        got[x.what.split(":")[0]] += 1
    return got
