"""Where the bodies of cars on two conflicting roads can touch, for the fleet supervisor's zone
rule: per crossing of a zone, the stretch of its route (m, route positions of the motion-capture
points) over which a car's body can meet the body of a car on a conflicting road of that zone.

A zone's route-position stretch [s, s + S) alone does not keep bodies apart. Where a ramp joins
a main road at a shallow angle, a car waiting just before the ramp's stretch already reaches
into the main road's lane, and a car waiting just before the main road's stretch still stands
where the ramp's cars pass. The zone rule only keeps two cars on conflicting roads from being
inside their stretches at once; it keeps their bodies apart if every pair of positions at which
the two bodies touch has both cars inside. So each crossing's stretch is widened to every
position at which its car's body (the car's length and width, plus a tracking margin, centred
on the motion-capture point and along the path) touches a body on the other road, found by
sampling both paths around the zone.

Pairs the gap rule already keeps apart are left out: where one car is on a stretch of road the
other car's route shares (or just past where they part, see mainframe.cars_ahead) less than γ
ahead of it, the follower is held back by γ + h·v; past a merge the roads are one, and the zone
does not reach down the shared road. Built once from the map; nothing of it runs per tick.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from mainframe.roadmap import RoadMap

FloatArray = npt.NDArray[np.float64]

TRACK_MARGIN = 0.02
"""m added on every side of a body: tracking error and heading error at testbed scale"""
_STEP = 0.01  # m between sampled positions
_MIN_REACH = 0.5  # m sampled beyond a zone on either side, at least
_MAX_REACH = 8.0  # m sampled beyond a zone at most (bodies touching that far out: not a zone)
_SPLIT_REACH = 5.0  # m past a split within which two cars that left it count as ordered


def body_extents(
    roadmap: RoadMap, gamma: float, length: float, width: float, look_back: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """m, per zone entry: where its widened stretch begins and ends relative to the entry's
    ``s`` (begin ≤ 0, end ≥ the zone's length). ``look_back`` (routes, routes) as from
    mainframe.cars_ahead.split_look_back."""
    entries = roadmap.entries
    lo = np.zeros(len(entries))
    hi = np.array([e.length for e in entries])
    for p, q in zip(*np.nonzero(np.triu(roadmap.conflict)), strict=True):
        hit_p, hit_q = _pair_hits(roadmap, int(p), int(q), gamma, length, width, look_back)
        for k, hit in ((p, hit_p), (q, hit_q)):
            if hit.size:
                lo[k] = min(lo[k], float(hit.min()))
                hi[k] = max(hi[k], float(hit.max()) + _STEP)
    return lo, hi


class TouchSpans:
    """For two cars in one zone from conflicting roads: where on its own road each one's body
    touches the other's, the other standing (or moving) within a stretch of its road. Offsets
    (m) are from each entry's ``s``; built once from the map like ``body_extents``."""

    def __init__(
        self, roadmap: RoadMap, gamma: float, length: float, width: float, look_back: FloatArray
    ) -> None:
        self._spans: dict[tuple[int, int], tuple[float, FloatArray, FloatArray]] = {}
        for p, q in zip(*np.nonzero(np.triu(roadmap.conflict)), strict=True):
            hit_p, hit_q = _pair_hits(roadmap, int(p), int(q), gamma, length, width, look_back)
            for a, b, hit_a, hit_b in ((p, q, hit_p, hit_q), (q, p, hit_q, hit_p)):
                if not hit_a.size:
                    continue
                u0 = float(hit_a.min())
                i = np.rint((hit_a - u0) / _STEP).astype(np.intp)
                lo = np.full(int(i.max()) + 1, np.inf)
                hi = np.full(int(i.max()) + 1, -np.inf)
                np.minimum.at(lo, i, hit_b)
                np.maximum.at(hi, i, hit_b)
                self._spans[int(a), int(b)] = (u0, lo, hi)

    def span(self, p: int, q: int, u_from: float, u_to: float) -> tuple[float, float] | None:
        """m, the stretch of entry ``q``'s road over which a body there touches a body on entry
        ``p``'s road anywhere between offsets ``u_from`` and ``u_to``; None: nowhere."""
        got = self._spans.get((p, q))
        if got is None:
            return None
        u0, lo, hi = got
        # One sample either side: the table is sampled every _STEP.
        a = max(int(np.floor((min(u_from, u_to) - u0) / _STEP)) - 1, 0)
        b = min(int(np.ceil((max(u_from, u_to) - u0) / _STEP)) + 2, lo.size)
        if a >= b:
            return None
        first, last = float(lo[a:b].min()), float(hi[a:b].max())
        return (first, last + _STEP) if first <= last else None


def _pair_hits(
    roadmap: RoadMap,
    p: int,
    q: int,
    gamma: float,
    length: float,
    width: float,
    look_back: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """m, each pair of offsets from entries p's and q's ``s`` at which their bodies touch."""
    entries = roadmap.entries
    reach = max(entries[p].control_length, entries[q].control_length, _MIN_REACH)
    while True:
        hit_p, hit_q, edge = _touching(roadmap, p, q, reach, gamma, length, width, look_back)
        # Bodies still touch where the sampling ends: sample farther (a very shallow merge).
        if not edge or reach >= _MAX_REACH:
            return hit_p, hit_q
        reach *= 2.0


def _touching(
    roadmap: RoadMap,
    p: int,
    q: int,
    reach: float,
    gamma: float,
    length: float,
    width: float,
    look_back: FloatArray,
) -> tuple[FloatArray, FloatArray, bool]:
    """m, the offsets from each entry's s at which a body on p touches one on q (sampled up to
    ``reach`` beyond the zone), and whether some of them lie at the end of the sampling."""
    ep, eq = roadmap.entries[p], roadmap.entries[q]
    half_l = 0.5 * length + TRACK_MARGIN
    half_w = 0.5 * width + TRACK_MARGIN
    reach2 = 4.0 * (half_l**2 + half_w**2)  # centres farther apart than two half diagonals
    u_p, x_p, y_p, th_p = _samples(roadmap, p, reach)
    u_q, x_q, y_q, th_q = _samples(roadmap, q, reach)
    dx = x_q[None, :] - x_p[:, None]
    dy = y_q[None, :] - y_p[:, None]
    ip, iq = np.nonzero(dx * dx + dy * dy < reach2)
    touch = _rectangles_touch(dx[ip, iq], dy[ip, iq], th_p[ip], th_q[iq], half_l, half_w)
    s_p = np.mod(ep.s + u_p[ip], roadmap.length[ep.route])
    s_q = np.mod(eq.s + u_q[iq], roadmap.length[eq.route])
    gap_kept = _within_gap(roadmap, ep.route, s_p, eq.route, s_q, gamma, look_back)
    gap_kept |= _within_gap(roadmap, eq.route, s_q, ep.route, s_p, gamma, look_back)
    # Past the zone on both roads, after their shared stretch: they left it in order.
    downstream = (u_p[ip] >= ep.length) & (u_q[iq] >= eq.length)
    gap_kept |= downstream & _past_same_split(roadmap, ep.route, s_p, eq.route, s_q)
    hit = touch & ~gap_kept
    hp, hq = u_p[ip[hit]], u_q[iq[hit]]
    edge = bool(
        hit.any()
        and (hp.min() <= u_p[1] or hp.max() >= u_p[-2] or hq.min() <= u_q[1] or hq.max() >= u_q[-2])
    )
    return hp, hq, edge


def _samples(
    roadmap: RoadMap, p: int, reach: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Offsets from the entry's s (m) up to ``reach`` around the zone, and the path's x, y
    (m), heading (rad) there."""
    e = roadmap.entries[p]
    route_len = float(roadmap.length[e.route])
    # Never so far that the sampled stretch laps the route.
    back = ahead = min(reach, 0.5 * (route_len - e.length))
    u = np.arange(-back, e.length + ahead + 0.5 * _STEP, _STEP)
    s = np.mod(e.s + u, route_len)
    x, y, th = roadmap.routes[e.route].poses(np.minimum(s, np.nextafter(route_len, 0.0)))
    return u, x, y, th


def _rectangles_touch(
    dx: FloatArray, dy: FloatArray, th_a: FloatArray, th_b: FloatArray, hl: float, hw: float
) -> npt.NDArray[np.bool_]:
    """Two equal rectangles (half length ``hl``, half width ``hw``) centred (dx, dy) apart with
    headings ``th_a``, ``th_b`` overlap: no separating axis among their four edge normals."""
    out = np.ones(dx.shape, dtype=bool)
    rel = th_b - th_a
    c, s = np.abs(np.cos(rel)), np.abs(np.sin(rel))
    # The other rectangle's half extent along each axis of one: hl·|cos| + hw·|sin| and so on.
    other_along = hl * c + hw * s
    other_across = hl * s + hw * c
    for th in (th_a, th_b):
        ca, sa = np.cos(th), np.sin(th)
        along = np.abs(dx * ca + dy * sa)
        across = np.abs(-dx * sa + dy * ca)
        out &= (along <= hl + other_along) & (across <= hw + other_across)
    return out


def _past_same_split(
    roadmap: RoadMap, route_a: int, s_a: FloatArray, route_b: int, s_b: FloatArray
) -> npt.NDArray[np.bool_]:
    """Both cars are less than the sampled reach past the end of one stretch of road their
    routes share: they left it one behind the other, ordered by the gap rule and its look-back."""
    out = np.zeros(s_a.shape, dtype=bool)
    len_a, len_b = roadmap.length[route_a], roadmap.length[route_b]
    for split_a, split_b in roadmap.splits[route_a][route_b].tolist():
        out |= (np.mod(s_a - split_a, len_a) < _SPLIT_REACH) & (
            np.mod(s_b - split_b, len_b) < _SPLIT_REACH
        )
    return out


def _within_gap(
    roadmap: RoadMap,
    lead_route: int,
    s_lead: FloatArray,
    route: int,
    s: FloatArray,
    gamma: float,
    look_back: FloatArray,
) -> npt.NDArray[np.bool_]:
    """The car at ``s_lead`` (wrapped, on ``lead_route``) is on a road of ``route`` (or just
    past where it left it) less than γ ahead of the car at ``s``: the gap rule holds that one
    back."""
    if lead_route == route:
        return np.zeros(s.shape, dtype=bool)
    on = roadmap.map_to(lead_route, route, s_lead)
    past = roadmap.past_split(lead_route, route, s_lead, float(look_back[lead_route, route]))
    on = np.where(np.isnan(on), past, on)
    d = np.mod(on - s, roadmap.length[route])
    return np.isfinite(on) & (d < gamma)
