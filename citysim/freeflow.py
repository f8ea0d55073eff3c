"""Free-flow speed profiles: every car cruises at the urban speed, keeps the safety distance
γ + h·v to whatever is ahead in its lane, and takes conflict zones first come, first served.

A small discrete-time traffic model at testbed scale (no SUMO): the profiles it writes are
collision-free when tracked, so the closed-loop emulation has something sensible to drive before
(or without) the planner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cityspec.profiles import SpeedProfile
from cityspec.scenario import Scenario, VehicleSpec
from cityspec.track import Route

_LANE_HALF_WIDTH = 0.06  # m: another car this close to my path counts as in my lane
_LOOKAHEAD = 1.5  # m: how far ahead a leader is looked for


@dataclass(frozen=True)
class _Approach:
    zone: int
    s_entry: float  # m, zone start on the route
    length: float  # m, zone length on the route


def _approaches(scenario: Scenario) -> dict[str, list[_Approach]]:
    out: dict[str, list[_Approach]] = {r: [] for r in scenario.routes}
    for zi, zone in enumerate(scenario.zones):
        for c in zone.crossings:
            out[c.route].append(_Approach(zi, c.s, c.length))
    return out


def free_flow_profiles(
    scenario: Scenario, duration: float = 80.0, dt: float = 0.05, knot_every: int = 2
) -> dict[int, SpeedProfile]:
    """Profiles (testbed scale) for every vehicle of ``scenario`` over ``duration`` s."""
    lim = scenario.testbed_limits()
    routes = scenario.routes
    cars = scenario.vehicles
    n = len(cars)
    s = np.array([c.s0 for c in cars])
    v = np.zeros(n)
    car_len = scenario.vehicle.length
    approaches = _approaches(scenario)
    occupant: dict[int, int] = {}  # zone index → car inside or committed to it
    steps = round(duration / dt)
    t_knots = [0.0]
    v_knots: list[list[float]] = [[0.0] * n]
    brake = abs(lim.u_min)
    for k in range(1, steps + 1):
        poses = [routes[c.route].pose_at(float(s[i])) for i, c in enumerate(cars)]
        near = _nearby_ahead(np.asarray(poses))
        v_new = np.empty(n)
        for i, car in enumerate(cars):
            route = routes[car.route]
            limit = lim.v_urban
            # Leader: the nearest car ahead whose position lies on my path.
            gap = _leader_gap(i, near[i], poses, route, float(s[i]))
            if gap is not None:
                safe = max(gap - lim.gamma, 0.0)
                limit = min(
                    limit, safe / lim.h if lim.h > 0 else math.inf, math.sqrt(2 * brake * safe)
                )
            # Conflict zones: a zone held by another car is a stop line at its entry.
            for ap in approaches[car.route]:
                ahead = route.delta(ap.s_entry, float(s[i]))
                inside = -ap.length - car_len < ahead <= 0.0
                holder = occupant.get(ap.zone)
                if inside:
                    if holder is None:
                        occupant[ap.zone] = i
                    continue
                if holder is not None and holder != i and 0.0 < ahead < _LOOKAHEAD:
                    room = max(ahead - 0.5 * car_len - 0.02, 0.0)
                    limit = min(limit, math.sqrt(2 * brake * room))
                elif holder is None and 0.0 < ahead <= _commit_distance(
                    float(v[i]), brake, car_len
                ):
                    occupant[ap.zone] = i  # too close to stop: claim it
                elif holder == i and ahead > _LOOKAHEAD:
                    del occupant[ap.zone]  # left it a long way behind
            target = min(limit, lim.v_max)
            dv = float(np.clip(target - v[i], -2.0 * brake * dt, lim.u_max * dt))
            v_new[i] = max(v[i] + dv, 0.0)
        # Release zones whose holder has left them.
        for zi, i in list(occupant.items()):
            route = routes[cars[i].route]
            ap = next(a for a in approaches[cars[i].route] if a.zone == zi)
            if route.delta(float(s[i]), ap.s_entry) > ap.length + car_len:
                del occupant[zi]
        s += 0.5 * (v + v_new) * dt
        v = v_new
        if k % knot_every == 0 or k == steps:
            t_knots.append(k * dt)
            v_knots.append(v.tolist())
    t_arr = np.array(t_knots)
    v_arr = np.array(v_knots)
    return {c.id: SpeedProfile(c.id, t_arr, v_arr[:, i], c.s0) for i, c in enumerate(cars)}


def _commit_distance(v: float, brake: float, car_len: float) -> float:
    """m, distance inside which a car at ``v`` can no longer stop before a zone."""
    return v * v / (2.0 * brake) + 0.5 * car_len + 0.02


def _nearby_ahead(poses: np.ndarray) -> list[list[int]]:
    """For each car, the cars within the look-ahead in front of it, heading its way: a cheap
    vectorized filter before the exact projection onto its route."""
    x, y, th = poses[:, 0], poses[:, 1], poses[:, 2]
    dx = x[None, :] - x[:, None]
    dy = y[None, :] - y[:, None]
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    fwd = dx * c + dy * s
    side = -dx * s + dy * c
    same_way = np.cos(th[None, :] - th[:, None]) > 0.0
    ok = (fwd > 0.0) & (fwd < _LOOKAHEAD) & (np.abs(side) < _LOOKAHEAD) & same_way
    return [np.flatnonzero(row).tolist() for row in ok]


def _leader_gap(
    i: int, candidates: list[int], poses: list[tuple[float, float, float]], route: Route, s_i: float
) -> float | None:
    """m, along-route gap to the nearest car ahead on ``route`` (any route's car), or None."""
    xi, yi, thi = poses[i]
    c, sn = math.cos(thi), math.sin(thi)
    best: float | None = None
    for j in candidates:
        xj, yj, thj = poses[j]
        fwd = (xj - xi) * c + (yj - yi) * sn
        p = route.project(xj, yj, thj, s_hint=s_i + fwd, window=0.3)
        if p.distance > _LANE_HALF_WIDTH:
            continue
        gap = route.delta(p.s, s_i)
        if gap > 0.0 and (best is None or gap < best):
            best = gap
    return best


def spread_vehicles(scenario: Scenario, n: int) -> Scenario:
    """``scenario`` with its vehicles replaced by ``n`` CAVs (ids 1…n) spread over its routes in
    proportion to their lengths, evenly spaced along each (at least one per route)."""
    routes = list(scenario.routes)
    total = sum(scenario.routes[r].length for r in routes)
    cars: list[VehicleSpec] = []
    vid = 1
    for r in routes:
        length = scenario.routes[r].length
        k = max(1, round(n * length / total)) if r != routes[-1] else n - len(cars)
        gap = length / k if k > 0 else 0.0
        cars.extend(VehicleSpec(vid + j, r, j * gap, False) for j in range(k))
        vid += k
    return replace(scenario, vehicles=tuple(cars[:n]))
