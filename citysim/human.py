"""Human drivers for the lock-step world: the Intelligent Driver Model (Treiber, Hennecke and
Helbing, Phys. Rev. E 62, 1805, 2000) with seeded variation between drivers, stopping at red
signals and yielding with gap acceptance at conflict zones.

Each human car keeps its lane exactly (its position is a route coordinate ``s``) and accelerates

    a = a_max · [1 − (v/v0)^δ − (s*/g)²],   s* = s_jam + v·T + v·Δv / (2·√(a_max·b))

towards the nearest obstacle ahead at bumper gap g: the car ahead on its road, or a stop line
(speed 0) when its signal is red or when it must yield. Deceleration is capped at ``b_max``.

Gap acceptance at a conflict zone (merge, crossing, roundabout): within its look-ahead of a zone
entry, a driver who can still stop before it waits while a car on a conflicting road has its
body over the zone; on a minor road (not the first of the zone's right of way) it also waits
while a conflicting car will reach the zone within the driver's critical gap ``t_c`` at its
present speed. A driver too close to stop goes on. The automated cars keep clear of human ones
(the fleet supervisor), so a main-road driver need not watch them.

Parameters are full scale (the published values) and are divided by the scenario's scale for
the testbed (lengths, speeds, accelerations; times keep their value).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from cityspec.scenario import Scenario
from cityspec.track import Route
from mainframe.roadmap import RoadMap, ZoneEntry


@dataclass(frozen=True)
class DriverModel:
    """The population's mean IDM parameters (full scale) and their spread."""

    time_gap_s: float = 1.6
    """s, T: desired time headway (Treiber et al. 2000)"""
    a_max: float = 0.73
    """m/s², maximum acceleration (Treiber et al. 2000)"""
    b_comf: float = 1.67
    """m/s², comfortable deceleration (Treiber et al. 2000)"""
    jam_gap: float = 2.0
    """m, s_jam: bumper gap at standstill (Treiber et al. 2000)"""
    delta: float = 4.0
    """acceleration exponent δ (Treiber et al. 2000)"""
    b_max: float = 8.0
    """m/s², hardest braking a driver can do (dry road)"""
    critical_gap_s: float = 4.0
    """s, t_c: smallest lag a driver accepts in front of a conflicting car"""
    lookahead: float = 40.0
    """m, how far ahead a driver looks for a zone to yield at (and for cars to follow: 2×)"""
    spread: float = 0.2
    """relative spread: each driver's T, a_max, b_comf and t_c are drawn uniformly within
    ±spread of the mean, its desired speed within ±spread/2 of the road's v_urban"""


@dataclass(frozen=True)
class Driver:
    """One driver's parameters, testbed scale."""

    v0: float
    """m/s, desired speed"""
    time_gap: float
    """s"""
    a_max: float
    """m/s²"""
    b_comf: float
    """m/s²"""
    b_max: float
    """m/s²"""
    jam_gap: float
    """m"""
    delta: float
    critical_gap: float
    """s"""


def draw_driver(model: DriverModel, scenario: Scenario, rng: random.Random) -> Driver:
    """One driver of the population, at testbed scale."""
    k = scenario.scale
    w = model.spread

    def vary(x: float, width: float = w) -> float:
        return x * rng.uniform(1.0 - width, 1.0 + width)

    return Driver(
        v0=vary(scenario.limits.v_urban, 0.5 * w) / k,
        time_gap=vary(model.time_gap_s),
        a_max=vary(model.a_max) / k,
        b_comf=vary(model.b_comf) / k,
        b_max=model.b_max / k,
        jam_gap=model.jam_gap / k,
        delta=model.delta,
        critical_gap=vary(model.critical_gap_s),
    )


def with_penetration(scenario: Scenario, penetration: float, seed: int) -> Scenario:
    """The scenario with a share ``penetration`` (0..1) of CAVs: the first round(p·N) vehicles
    of a permutation seeded by ``seed`` are CAVs, the rest human-driven (so a CAV at 25 % stays
    one at 50 %). The same choice in ``udssc sim``, ``udssc demo`` and ``udssc sweep``."""
    ids = [v.id for v in scenario.vehicles]
    order = list(ids)
    random.Random(f"penetration:{seed}").shuffle(order)
    cav = set(order[: round(penetration * len(ids))])
    vehicles = tuple(
        replace(v, driver="cav" if v.id in cav else "human") for v in scenario.vehicles
    )
    return replace(scenario, vehicles=vehicles)


def idm_accel(d: Driver, v: float, gap: float, v_lead: float) -> float:
    """m/s², the IDM acceleration at speed ``v`` with bumper gap ``gap`` to an obstacle moving
    at ``v_lead`` (gap = inf: free road); capped at −b_max."""
    free = 1.0 - (max(v, 0.0) / d.v0) ** d.delta
    if math.isinf(gap):
        return d.a_max * free
    s_star = d.jam_gap + max(
        0.0, v * d.time_gap + v * (v - v_lead) / (2 * math.sqrt(d.a_max * d.b_comf))
    )
    a = d.a_max * (free - (s_star / max(gap, 1e-3)) ** 2)
    return max(a, -d.b_max)


MOVING = 0.01
"""m/s, a car slower than this is standing (it will not arrive at a zone)"""
STOP_MARGIN = 0.02
"""m, a driver stops with its front bumper this far before a zone (at least)"""
APPROACH_CHECK = 0.05
"""m before a zone where two entries on the same road share their lane"""
CLEAR_MARGIN = 0.03
"""m, between two bodies' bounding circles where a driver waits for a conflicting road"""


class Traffic:
    """What human drivers see of the floor and how they react: one instance per run."""

    def __init__(
        self,
        scenario: Scenario,
        routes: Sequence[str],
        drivers: dict[int, Driver],
        model: DriverModel,
    ) -> None:
        self.sc = scenario
        self.map = RoadMap(scenario.routes, scenario.zones)
        self.route = np.array([self.map.index[r] for r in routes], dtype=np.intp)
        self.drivers = drivers
        self.length = scenario.vehicle.length
        reach = 0.5 * (scenario.vehicle.length + scenario.vehicle.width)
        # a zone's stretch as the supervisor keeps it, widened for short zones
        self.pad = [max(0.0, reach - 0.5 * e.length) for e in self.map.entries]
        self.lookahead = model.lookahead / scenario.scale
        m = self.map
        self.rivals = [
            [
                q
                for q, f in enumerate(m.entries)
                if f.zone == e.zone and f.route != e.route and not self._same_approach(e, f)
            ]
            for e in m.entries
        ]
        """per entry: the entries of the same zone from another road (a merge's two arms too)"""
        self.clear = [self._clearance(p) for p in range(len(self.map.entries))]
        """m, per entry: how far before the zone a car's motion-capture point must be for its
        body to be clear of every conflicting road (where a driver stops)"""
        self.signals = {
            e_i: scenario.zones[e.zone].signal for e_i, e in enumerate(self.map.entries)
        }
        self.minor = [
            self.map.route_ids[e.route] != scenario.zones[e.zone].right_of_way()[0]
            for e in self.map.entries
        ]

    def _same_approach(self, e: ZoneEntry, f: ZoneEntry) -> bool:
        m = self.map
        up = np.array([m.wrap(e.route, np.array([e.s - APPROACH_CHECK]))[0]])
        return bool(np.isfinite(m.map_to(e.route, f.route, up)[0]))

    def _clearance(self, p: int) -> float:
        m = self.map
        e = m.entries[p]
        g = self.sc.vehicle
        need = math.hypot(g.length, g.width) + CLEAR_MARGIN  # two bodies' half-diagonals
        least = self.pad[p] + 0.5 * g.length + STOP_MARGIN
        xs, ys = [], []
        for q in self.rivals[p]:
            f = m.entries[q]
            u = np.arange(f.s - self.lookahead, f.s + f.length, 0.01)
            x, y, _ = m.routes[f.route].poses(np.mod(u, m.length[f.route]))
            xs.append(x)
            ys.append(y)
        if not xs:
            return least
        qx, qy = np.concatenate(xs), np.concatenate(ys)
        back = np.arange(0.0, self.lookahead, 0.01)
        px, py, _ = m.routes[e.route].poses(np.mod(e.s - back, m.length[e.route]))
        d = np.min(np.hypot(px[:, None] - qx[None, :], py[:, None] - qy[None, :]), axis=1)
        ok = np.flatnonzero(d >= need)
        return max(least, float(back[ok[0]]) if ok.size else self.lookahead)

    def green(self, entry: int, t: float | None) -> bool:
        sig = self.signals[entry]
        if sig is None or t is None:
            return True
        # a route the signal gives no window is red there (docs/scenario.md), as in SUMO
        return sig.is_green(self.map.route_ids[self.map.entries[entry].route], t)

    def accelerations(
        self, s: np.ndarray, v: np.ndarray, t: float | None, rows: Sequence[int]
    ) -> dict[int, float]:
        """m/s² for the human cars ``rows``, from every car's route position ``s`` (m, wrapped
        or not) and speed ``v`` (m/s); ``t`` experiment time (None before the start: stand)."""
        wrapped = np.mod(s, self.map.length[self.route])
        out: dict[int, float] = {}
        for i in rows:
            d = self.drivers[i]
            if t is None:  # before the start and after the stop: stand, or come to a stop
                out[i] = -d.b_comf if v[i] > 0.0 else 0.0
                continue
            gap, v_lead = self._leader(i, wrapped, v)
            line = self._stop_line(i, wrapped, v, t)
            if line < gap:
                gap, v_lead = line, 0.0
            out[i] = idm_accel(d, float(v[i]), gap, v_lead)
        return out

    def _leader(self, i: int, wrapped: np.ndarray, v: np.ndarray) -> tuple[float, float]:
        """(bumper gap m, its speed m/s) to the nearest car ahead on a shared road."""
        m = self.map
        a = int(self.route[i])
        best, who = math.inf, -1
        for j in range(len(wrapped)):
            if j == i or not m.shares[int(self.route[j])][a]:
                continue
            on_a = m.map_to(int(self.route[j]), a, np.array([wrapped[j]]))[0]
            if not np.isfinite(on_a):
                continue
            ahead = (on_a - wrapped[i]) % m.length[a]
            if ahead < best:
                best, who = ahead, j
        if who < 0 or best > 2 * self.lookahead:
            return math.inf, 0.0
        return best - self.length, float(v[who])

    def _stop_line(self, i: int, wrapped: np.ndarray, v: np.ndarray, t: float) -> float:
        """m, bumper gap to the stop line of the nearest zone ahead the driver must stop at
        (inf: none)."""
        m = self.map
        a = int(self.route[i])
        d = self.drivers[i]
        length = m.length[a]
        for p in sorted(m.by_route[a], key=lambda p: (m.entries[p].s - wrapped[i]) % length):
            e = m.entries[p]
            dist = (e.s - wrapped[i]) % length  # to the zone, from the mocap point
            if dist > self.lookahead + self.clear[p]:
                return math.inf
            gap = dist - self.clear[p]  # to where it stops
            # Too close to stop: it goes on; look at the next zone. (A car in a zone sees that
            # zone a whole route length ahead: beyond the look-ahead, sorted last.)
            if gap < v[i] ** 2 / (2 * d.b_max):
                continue
            t_c = d.critical_gap if self.minor[p] else 0.0
            if not self.green(p, t) or self._conflict(p, i, wrapped, v, t_c):
                return gap
            return math.inf
        return math.inf

    def _conflict(self, p: int, i: int, wrapped: np.ndarray, v: np.ndarray, t_c: float) -> bool:
        """A car on a road conflicting with entry ``p`` has its body over the conflict, or is
        due there within ``t_c`` (s) at its speed."""
        m = self.map
        for q in self.rivals[p]:
            e = m.entries[q]
            length = m.length[e.route]
            end = e.length + self.pad[q] + 0.5 * self.length + STOP_MARGIN
            for j in np.flatnonzero(self.route == e.route).tolist():
                if j == i:
                    continue
                rel = (wrapped[j] - e.s + 0.5 * length) % length - 0.5 * length + self.clear[q]
                if 0.0 <= rel < end + self.clear[q]:
                    return True
                if rel < 0.0 and v[j] > MOVING and -rel / v[j] < t_c:
                    return True
        return False


class HumanCar:
    """A human-driven car's body: on its lane at route position ``s``, moved by its driver's
    acceleration. Offers the motion-capture point and body centre like a ``BicycleCar``."""

    __slots__ = ("centre_ahead", "route", "s", "v")

    def __init__(self, route: Route, s0: float, centre_ahead: float) -> None:
        self.route = route
        self.s = s0
        """m, unwrapped route position of the motion-capture point"""
        self.v = 0.0
        """m/s"""
        self.centre_ahead = centre_ahead
        """m, body centre ahead of the motion-capture point"""

    def step(self, dt: float, accel: float) -> None:
        """Advance ``dt`` s at acceleration ``accel`` (m/s²); never backwards."""
        v1 = self.v + accel * dt
        if v1 < 0.0:  # stops within the step
            self.s += 0.5 * self.v * self.v / max(-accel, 1e-9)
            self.v = 0.0
            return
        self.s += 0.5 * (self.v + v1) * dt
        self.v = v1

    def pose(self) -> tuple[float, float, float]:
        """(x m, y m, θ rad) of the motion-capture point."""
        return self.route.pose_at(self.route.wrap(self.s))

    def body_centre(self) -> tuple[float, float]:
        x, y, th = self.pose()
        return x + self.centre_ahead * math.cos(th), y + self.centre_ahead * math.sin(th)
