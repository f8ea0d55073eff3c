"""The fleet supervisor's conflict-zone rule: which car may enter which zone now, and where a car
that may not must stop. Zones hold route positions (the planner's rule): a car is in a zone from
its entry s to s + S, widened on each road to wherever its body can touch a body on a conflicting
road (mainframe.zone_footprint). State: when each car reached each control zone, and who has
been let in. Per tick: (entries × cars) and (waiting × approaching) numpy operations, no loop over
zones."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from mainframe.cars_ahead import split_look_back
from mainframe.fleet_rules import SupervisorRules
from mainframe.plan_inverse import PlanInverse
from mainframe.roadmap import RoadMap
from mainframe.zone_footprint import body_extents

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

_INF = math.inf
ZONE_MARGIN = 0.02  # m between a held car's front and the zone


class ZoneSlots:
    """One column per car; ``route`` gives each car's route index on ``roadmap``."""

    def __init__(
        self, roadmap: RoadMap, route: npt.NDArray[np.intp], rules: SupervisorRules
    ) -> None:
        self.map = roadmap
        self.rules = rules
        self.n = route.size
        entries = roadmap.entries
        self.n_e = len(entries)
        # Each crossing's stretch reaches over every position at which a body on it can touch
        # one on a conflicting road (mainframe.zone_footprint): for a short zone or a shallow
        # merge that is more than the zone's own [s, s + S).
        look_back = split_look_back(roadmap, rules.gamma, rules.car_length, rules.car_width)
        lo, hi = body_extents(roadmap, rules.gamma, rules.car_length, rules.car_width, look_back)
        e_route = np.array([e.route for e in entries], dtype=np.intp)
        self._start = (np.array([e.s for e in entries]) + lo)[:, None]
        self._route_len = roadmap.length[e_route][:, None]
        self._on_route = route[None, :] == e_route[:, None]
        self.zone_len = (hi - lo)[:, None]
        """m, (entries, 1): each entry's stretch along its route, widened"""
        self._control = np.array([e.control_length for e in entries])[:, None]
        self.start = self._start[:, 0]
        """m, (entries,): where each entry's zone begins on its route, widened"""
        self.control = self._control[:, 0]
        """m, (entries,): each entry's control-zone length"""
        self.reset()

    def reset(self) -> None:
        """Forget every arrival and grant: a new experiment."""
        self.arrival = np.full((self.n_e, self.n), np.nan)
        """s, experiment time each car reached each control zone (nan: not near it)"""
        self.granted = np.zeros((self.n_e, self.n), dtype=bool)
        """each car let into each zone"""
        n_e, n = self.n_e, self.n
        self.t_in = np.full((n_e, n), _INF)
        """s, at the last step: when each car near each zone is predicted in (inf: not near)"""
        self.t_out = np.full((n_e, n), _INF)
        """s, at the last step: when each car near each zone is predicted out (inf: not known)"""
        self.key = np.full((n_e, n), _INF)
        """at the last step: each approaching car's slot key (earlier goes first)"""
        self.holders = np.zeros((n_e, n), dtype=bool)
        """at the last step: each car in each zone or let in"""
        self.rel = np.full((n_e, n), np.nan)
        """m, at the last step: car position minus zone start (nan: not on that road)"""
        self.queue_key = np.full((self.n_e, self.n), np.nan)
        """s, each car's place in the queue for each zone when the fleet runs without a plan:
        its arrival, ties broken by how far it then was from the zone (nearer first); fixed
        when it arrives, so a car held back never overtakes by creeping up to its line"""

    def step(
        self,
        t: float,
        pos: FloatArray,
        alive: BoolArray,
        fresh: BoolArray,
        trusted: BoolArray,
        motion: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, BoolArray],
        inverse: PlanInverse,
        dt: float,
        human: BoolArray | None = None,
        v_now: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, tuple[IntArray, IntArray]]:
        """Per car: the stop line (m, command coordinates) before the nearest zone it may not
        enter yet (inf when none), how long it holds (s from now; inf: until further notice),
        and why (the entry and the rival's row, −1 when none). ``motion``: each car's delay
        (s), last seen speed (m/s), command speed (m/s), the horizons it was last sent
        (s m, v m/s; (cars, k)) and whether it is on its plan. ``human``: the cars driven by
        people, predicted at their measured speed ``v_now`` (m/s) and never given a slot."""
        r = self.rules
        n = self.n
        s_stop = np.full(n, _INF)
        release = np.full(n, _INF)
        why_zone = np.full(n, -1)
        why_car = np.full(n, -1)
        why = (why_zone, why_car)
        if not self.n_e:
            return s_stop, release, why
        delay, v_seen, v_ref, prev_s, prev_v, on_plan = motion
        length = self._route_len
        # m, car position minus zone entry, wrapped (nan: the car is not on that road)
        rel = np.where(
            self._on_route,
            np.mod(pos[None, :] - self._start + 0.5 * length, length) - 0.5 * length,
            np.nan,
        )
        # A car out of sight may have rolled on to its own stop: it holds that stretch too.
        ext = np.where(fresh, 0.0, v_seen * r.stop_margin_s + v_seen**2 / (2 * r.brake))
        ln = self.zone_len
        reach = np.maximum(
            self._control, v_ref.max(initial=0.0) ** 2 / (2 * r.brake) + r.car_length
        )
        inside = (rel + ext[None, :] >= 0.0) & (rel < ln) & alive[None, :]
        approach = (rel >= -reach) & (rel < 0.0) & alive[None, :] & ~inside
        self.granted &= inside | approach
        self.arrival = np.where(approach | inside, self.arrival, np.nan)
        arrived = approach & np.isnan(self.arrival)
        self.arrival = np.where(arrived, t, self.arrival)
        self.queue_key = np.where(approach | inside, self.queue_key, np.nan)
        self.queue_key = np.where(arrived, t + 1e-6 * (-rel), self.queue_key)
        # Each car's planned entry into and exit from the zones near it (shifted by its delay):
        # what it will do when nothing holds it; a car not trusted to follow it never leaves.
        near = approach | inside
        t_in = np.full((self.n_e, n), _INF)
        t_out = np.full((self.n_e, n), _INF)
        ep, cols = near.nonzero()
        if cols.size:
            at = pos[cols] - rel[ep, cols]
            both = inverse.time_at(
                np.concatenate([cols, cols]), np.concatenate([at, at + ln[ep, 0]])
            )
            t_in[ep, cols] = both[: cols.size] + delay[cols]
            t_out[ep, cols] = both[cols.size :] + delay[cols]
            # A car held back or catching up is predicted by the horizon it was sent (beyond
            # its end: not known to leave).
            off = ~on_plan[cols]
            if off.any():
                e_off, c_off = ep[off], cols[off]
                exit_at = at[off] + ln[e_off, 0]
                run = prev_s[c_off] - prev_s[c_off, :1] + pos[c_off, None]
                past = run >= exit_at[:, None]
                k = past.argmax(axis=1)
                # Beyond the horizon's end: on at its last speed, if it is moving on.
                v_end = prev_v[c_off, -1]
                k_n = prev_s.shape[1]
                beyond = (
                    t
                    + (k_n - 1) * dt
                    + np.where(v_end > 0.05, (exit_at - run[:, -1]) / np.maximum(v_end, 0.05), _INF)
                )
                seen = np.where(past[np.arange(k.size), k], t + k * dt, beyond)
                t_out[e_off, c_off] = np.maximum(t_out[e_off, c_off], seen)
        hum = np.zeros(n, dtype=bool) if human is None else human
        if hum.any() and v_now is not None:
            # A human car: due at the zone and out of it at its measured speed (a car standing
            # never leaves); one that moves towards a zone goes first, one that stands waits.
            eh, ch = (near & hum[None, :]).nonzero()
            vh = np.maximum(v_now[ch], 1e-9)
            moving = v_now[ch] > 0.02
            t_in[eh, ch] = np.where(moving, t + np.maximum(-rel[eh, ch], 0.0) / vh, _INF)
            t_out[eh, ch] = np.where(moving, t + (ln[eh, 0] - rel[eh, ch]) / vh, _INF)
            trusted = trusted | hum
        t_out = np.where(trusted[None, :], t_out, _INF)
        # Slots: the planned entry time, or the arrival when live (first come, nearer first).
        key = self.queue_key if r.live else t_in
        key = np.where(approach, key, _INF)
        if hum.any() and v_now is not None:
            moving_h = hum & (v_now > 0.02)
            key = np.where(approach & moving_h[None, :], -_INF, key)
            key = np.where(approach & (hum & ~moving_h)[None, :], _INF, key)
        # Too close to stop before the zone even braking hard (a car waiting at its stop line,
        # ZONE_MARGIN before the zone, can still stop). A car at rest can always stay put.
        cannot_stop = (
            approach
            & (v_ref[None, :] > 0.02)
            & (-rel < v_ref[None, :] ** 2 / (2 * r.emergency_brake) + 0.5 * ZONE_MARGIN)
        )
        self.granted |= inside & fresh[None, :]
        holders = inside | self.granted
        self.t_in, self.t_out, self.key, self.holders, self.rel = t_in, t_out, key, holders, rel
        # The cars waiting to be let in (no slot for a human: it goes when its driver goes).
        wp, wc = (approach & ~self.granted & ~hum[None, :]).nonzero()
        if wc.size == 0:
            return s_stop, release, why
        # A rival in the zone, let in, or with an earlier slot, that is not predicted to have
        # left the zone before the waiting car would enter it; the latest such one holds it.
        blocker = np.full(wc.size, -1)
        free_at = np.full(wc.size, -_INF)  # s, when the last rival in the way is out
        if cols.size:
            out_at = t_out[ep, cols] + r.slot_margin_s
            in_way = (
                self.map.conflict[wp[:, None], ep[None, :]]
                & (holders[ep, cols][None, :] | (key[ep, cols][None, :] < key[wp, wc][:, None]))
                & (out_at[None, :] > t_in[wp, wc][:, None])
            )
            when = np.where(in_way, out_at[None, :], -_INF)
            j = when.argmax(axis=1)
            latest = when[np.arange(wc.size), j]
            has = latest > -_INF
            free_at[has] = latest[has]
            blocker[has] = cols[j[has]]
        # A car too close to stop even braking hard goes (holding it would stop it inside the
        # zone); a car free to go is let in once it is committed.
        go = cannot_stop[wp, wc]
        self.granted[wp[go], wc[go]] = True
        held = (blocker >= 0) & ~go
        if not held.any():
            return s_stop, release, why
        hp, hc = wp[held], wc[held]
        lines = np.full((self.n_e, n), _INF)
        lines[hp, hc] = pos[hc] - rel[hp, hc] - ZONE_MARGIN
        frees = np.zeros((self.n_e, n))
        frees[hp, hc] = free_at[held]
        rivals = np.full((self.n_e, n), -1)
        rivals[hp, hc] = blocker[held]
        # The nearest line holds (the first entry on a tie).
        p = lines.argmin(axis=0)
        held_car = np.zeros(n, dtype=bool)
        held_car[hc] = True
        c = held_car.nonzero()[0]  # the held cars, in order (np.unique without its sort)
        pc = p[c]
        s_stop[c] = lines[pc, c]
        release[c] = frees[pc, c] - t
        why_zone[c] = pc
        why_car[c] = rivals[pc, c]
        return s_stop, release, why
