"""The fleet supervisor's conflict-zone rule: which car may enter which zone now, and where a car
that may not must stop. Zones hold route positions (the planner's rule): a car is in a zone from
its entry s to s + S, widened on each road to wherever its body can touch a body on a conflicting
road (mainframe.zone_footprint). A car too close to stop before a zone is let in, and held after
all (braking as hard as it may) only by a rival that will not wait for it; cars in a zone together
go in the order they came in (mainframe.zone_inside). State: when each car reached each control
zone, and who has been let in. Per tick: (entries × cars) and (waiting × approaching) numpy
operations, no loop over zones."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from mainframe.cars_ahead import split_look_back
from mainframe.fleet_rules import SupervisorRules
from mainframe.plan_inverse import PlanInverse
from mainframe.roadmap import RoadMap
from mainframe.zone_footprint import TouchSpans, body_extents
from mainframe.zone_inside import LATE, ZoneInside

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
        spans = TouchSpans(roadmap, rules.gamma, rules.car_length, rules.car_width, look_back)
        self.order = ZoneInside(roadmap, spans, lo, self.n)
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
        self.late = np.zeros(n, dtype=np.int64)
        """at the last step: per car, why it is held for a zone when that is not an ordinary
        wait at its line (mainframe.zone_inside: LATE, AFTER, BODY; 0: none)"""
        self.order.reset()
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
        self.late = np.zeros(n, dtype=np.int64)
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
        # A car that was in stays in until it is out the far side: its measured position may
        # wobble back over the start (cars do not reverse).
        was_in = self.order.was_in
        inside = ((rel + ext[None, :] >= 0.0) | (was_in & (rel > -ZONE_MARGIN))) & (rel < ln)
        inside &= alive[None, :]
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
        # The cars in a zone together, one of them not let in: who waits for whom. A body may
        # get as far as its horizon goes, or as far as it may have rolled out of sight.
        adv = np.where(fresh, np.maximum(prev_s[:, -1] - prev_s[:, 0], 0.0), ext)
        if hum.any() and v_now is not None:
            adv = np.where(hum, np.maximum(v_now, 0.0) * (prev_s.shape[1] - 1) * dt, adv)
        held_in = self.order.step(t, inside, self.granted, rel, adv)
        self.granted |= inside & fresh[None, :]
        holders = inside | self.granted
        self.t_in, self.t_out, self.key, self.holders, self.rel = t_in, t_out, key, holders, rel
        # The cars waiting to be let in (no slot for a human: it goes when its driver goes), those
        # let in that are not in yet (a zone taken after all holds them too), and those in a
        # zone without being let in.
        unlet = inside & self.order.unlet & ~hum[None, :]
        wp, wc = ((approach & ~hum[None, :]) | unlet).nonzero()
        blocker = np.full(wc.size, -1)
        free_at = np.full(wc.size, -_INF)  # s, when the last rival in the way is out
        # Committed: let in, too close to stop before the zone even braking hard, or in it.
        in_row = inside[wp, wc]
        committed = self.granted[wp, wc] | cannot_stop[wp, wc] | in_row
        if cols.size and wc.size:
            margin = np.where(committed, 0.0, r.slot_margin_s)[:, None]
            out_at = t_out[ep, cols][None, :] + margin
            t_in_w = t_in[wp, wc][:, None]
            in_way = (
                self.map.conflict[wp[:, None], ep[None, :]]
                & (holders[ep, cols][None, :] | (key[ep, cols][None, :] < key[wp, wc][:, None]))
                & (out_at > t_in_w)
            )
            if committed.any():
                # A committed car waits only for a rival that will not wait for it (in the zone,
                # let in, itself too close to stop, or a person) and that it cannot clear the
                # zone ahead of: holding it stops it partly in the zone.
                stays = holders[ep, cols] | cannot_stop[ep, cols] | hum[cols]
                # Out of the zone if it goes on now as fast as it may (a car being held slows,
                # so once held it tends to stay held).
                carry_out = t + _time_to(ln[wp, 0] - rel[wp, wc], v_ref[wc], r.accel, r.v_max)
                ahead = ((carry_out + r.slot_margin_s)[:, None] <= t_in[ep, cols][None, :]) & ~(
                    inside[ep, cols][None, :]
                )
                in_way &= ~committed[:, None] | (stays[None, :] & ~ahead)
            if in_row.any():
                # One in the zone waits only for a person driving at it; the cars in the zone
                # with it go in the order they came in (mainframe.zone_inside), the cars coming
                # up wait for it.
                at_it = hum[cols] & approach[ep, cols]
                in_way &= ~in_row[:, None] | at_it[None, :]
            when = np.where(in_way, out_at, -_INF)
            j = when.argmax(axis=1)
            latest = when[np.arange(wc.size), j]
            has = latest > -_INF
            free_at[has] = latest[has]
            blocker[has] = cols[j[has]]
        # A car is let in once it is committed and nothing holds it; one held after all is no
        # longer let in (it comes into the zone, if it cannot stop, as a car not let in).
        held = blocker >= 0
        self.granted[wp, wc] = np.where(held, False, self.granted[wp, wc] | committed)
        if not held.any() and held_in is None:
            return s_stop, release, why
        hp, hc = wp[held], wc[held]
        lines = np.full((self.n_e, n), _INF)
        lines[hp, hc] = pos[hc] - rel[hp, hc] - ZONE_MARGIN
        frees = np.zeros((self.n_e, n))
        frees[hp, hc] = free_at[held]
        rivals = np.full((self.n_e, n), -1)
        rivals[hp, hc] = blocker[held]
        kinds = np.zeros((self.n_e, n), dtype=np.int64)
        # It will stop in the zone: too close to stop before it even braking hard.
        in_it = -rel[hp, hc] < v_ref[hc] ** 2 / (2 * r.emergency_brake)
        kinds[hp, hc] = np.where(committed[held] & in_it, LATE, 0)
        if held_in is not None:
            # In a zone: held until further notice (the other car is seen out, or away).
            in_lines, in_rivals, in_kinds = held_in
            ip, ic = np.nonzero((in_kinds > 0) & ~hum[None, :])  # a person is never held
            line_in = pos[ic] + in_lines[ip, ic] - ZONE_MARGIN
            nearer = line_in < lines[ip, ic]
            ip, ic, line_in = ip[nearer], ic[nearer], line_in[nearer]
            lines[ip, ic] = line_in
            frees[ip, ic] = _INF
            rivals[ip, ic] = in_rivals[ip, ic]
            kinds[ip, ic] = in_kinds[ip, ic]
            hc = np.concatenate([hc, ic])
        if hc.size == 0:
            return s_stop, release, why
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
        self.late[c] = kinds[pc, c]
        return s_stop, release, why


def _time_to(d: FloatArray, v0: FloatArray, accel: float, v_max: float) -> FloatArray:
    """s to cover ``d`` (m) from ``v0`` (m/s), accelerating at ``accel`` up to ``v_max``."""
    v0 = np.clip(v0, 0.0, v_max)
    t_up = (v_max - v0) / accel
    d_up = 0.5 * (v0 + v_max) * t_up
    short = (np.sqrt(v0 * v0 + 2.0 * accel * np.maximum(d, 0.0)) - v0) / accel
    return np.where(d <= d_up, short, t_up + (d - d_up) / v_max)
