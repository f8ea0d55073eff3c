"""The fleet supervisor: every tick it turns each car's plan into the horizon the car is sent,
judged on the cars' measured poses and statuses. Sans-IO: arrays and ``now`` in, horizons out.

The rule (testbed units, route positions of the motion-capture points):

- no car is sent a horizon that takes it closer than γ + h·v to the car ahead on its lane or on
  a shared segment, where the car ahead is where it was measured plus the motion it was itself
  sent; a car that has stopped on a failsafe, lags its command or whose pose is stale is taken to
  stay where it was last seen (mainframe.cars_ahead);
- no car is sent into a conflict zone while a car on a conflicting road occupies it, has been
  let in, or holds an earlier slot (its planned entry time, or its arrival in the control zone
  when the fleet runs without a plan) (mainframe.zone_slots);
- a car held back gets a horizon that ends in a stop at the right place, braking at no more than
  ``emergency_brake`` (mainframe.horizons);
- a car that lags its command by more than ``lag_reset_m`` (stopped, weak motor, lost radio),
  and a held car that may go again, is re-planned from its measured state with a closed-form
  profile to its next control zone at the earliest entry its zone's queue and the car ahead
  allow, and the cars whose schedules depend on it are re-planned after it
  (mainframe.rescheduler, mainframe.replan); beyond its profile its plan runs shifted by the
  delay it has taken. When no such profile exists it catches up with its shifted plan at
  ``accel``, as it does after the rules have held it. Either way it resumes at once instead
  of waiting for its old plan to come round.

A car seen by neither the motion capture nor its status for ``release_s`` has been taken off
the floor: it is then released and no longer kept clear. The rules and ``fleet_for`` live in
mainframe.fleet_rules and are re-exported here.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from cityspec import wire
from mainframe.cars_ahead import CarsAhead, split_look_back
from mainframe.fleet_rules import SupervisorRules, fleet_for
from mainframe.hold_log import log_reasons, report
from mainframe.horizons import integrate
from mainframe.plan_inverse import PlanEval, PlanInverse
from mainframe.rescheduler import FleetView, Rescheduler
from mainframe.roadmap import RoadMap
from mainframe.zone_slots import ZoneSlots

__all__ = ["PlanEval", "Supervisor", "SupervisorRules", "fleet_for"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_INF = math.inf
_TOL = 1e-4  # m: a command this close to the plan is on the plan
_V_TOL = 1e-3  # m/s
_FAULT, _STOP = int(wire.Mode.FAULT), int(wire.Mode.STOP)
_ROOTS_PER_TICK = 1  # cars re-planned per tick (with those that depend on them); more wait


class Supervisor:
    """One row per CAV, in the core's order."""

    def __init__(
        self,
        roadmap: RoadMap,
        routes: Sequence[str],
        s0: FloatArray,
        rules: SupervisorRules,
        plan: PlanEval,
        plan_t_last: float,
        n_samples: int,
        period_s: float,
        tick_s: float,
        vehicle_ids: Sequence[int],
        human: Sequence[bool] = (),
    ) -> None:
        """``human``: per row, a human-driven car (uncontrolled: predicted from its measured
        motion, never given a slot, always kept clear of)."""
        self.map = roadmap
        self.rules = rules
        self.plan = plan
        self.n = n = len(routes)
        self.ids = list(vehicle_ids)
        self.human = np.zeros(n, dtype=bool)
        if len(human):
            self.human[:] = human
        self.route = np.array([roadmap.index[r] for r in routes], dtype=np.intp)
        self.k = n_samples
        self.dt = period_s
        self.tick_s = tick_s
        self.grid_us = np.arange(n_samples, dtype=np.int64) * round(period_s * 1e6)
        self._t_k = np.arange(n_samples) * period_s
        self.inverse = PlanInverse(plan, n, plan_t_last)
        look_back = split_look_back(roadmap, rules.gamma, rules.car_length, rules.car_width)
        self.ahead = CarsAhead(roadmap, self.route, look_back)
        self.zones = ZoneSlots(roadmap, self.route, rules)
        self.replanner = Rescheduler(
            roadmap, self.route, rules, plan, self.inverse, self.zones, period_s, self.ids
        )
        self.overrides = self.replanner.overrides
        self.s0 = s0.copy()
        self.reset()

    def reset(self) -> None:
        """Forget everything measured: a new experiment."""
        n = self.n
        self.delay = np.zeros(n)
        """s, how far each car runs behind its plan"""
        self.on_plan = np.ones(n, dtype=bool)
        self.s_ref = self.s0.copy()
        self.v_ref = np.zeros(n)
        self.s_meas = self.s0.copy()
        self.v_meas = np.zeros(n)
        self.s_seen = self.s0.copy()
        self.v_seen = np.zeros(n)
        self.t_seen = np.full(n, -_INF)
        self._stamp = np.full(n, -_INF)
        self.prev_s = np.repeat(self.s0[:, None], self.k, axis=1)
        self.prev_v = np.zeros((n, self.k))
        self.zones.reset()
        self.reason = [""] * n
        self._code = np.zeros((3, n), dtype=np.int64)  # the reason's kind and its two numbers
        self._held = np.zeros(n, dtype=bool)
        self._lagging = np.zeros(n, dtype=bool)
        self._pending = np.zeros(n, dtype=bool)  # to be re-planned, nearest first
        self.overrides.reset()
        self.replan_profiles = 0
        """re-plans that got a closed-form profile (the others catch up with their plan)"""
        self.replan_kept = 0
        """closed-form profiles followed to their end"""
        self.interventions: Counter[int] = Counter()
        self.replans: Counter[int] = Counter()
        self.released: set[int] = set()
        self.events: deque[dict[str, object]] = deque(maxlen=2000)
        self.events_total = 0

    @property
    def arrival(self) -> FloatArray:
        """s, (entries, cars): when each car reached each control zone (nan: not near it)"""
        return self.zones.arrival

    @property
    def granted(self) -> npt.NDArray[np.bool_]:
        """(entries, cars): each car let into each zone"""
        return self.zones.granted

    def plan_time(self, rows: IntArray, s: FloatArray) -> FloatArray:
        """s, the first plan time at which each row reaches ``s`` (m, unwrapped)."""
        return self.inverse.time_at(rows, s)

    # -- one tick --------------------------------------------------------------------------------

    def step(
        self,
        now: float,
        t: float,
        px: FloatArray,
        py: FloatArray,
        pstamp: FloatArray,
        modes: IntArray,
        status_at: FloatArray,
        status_v: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """The horizons to send at experiment time ``t`` (s; ``now`` on the mainframe's clock):
        s (m, unwrapped plan coordinates) and v (m/s), shape (rows, n_samples). ``modes`` and
        ``status_v`` are the last status of each car (mode −1 when none), ``status_at`` when
        it arrived (−inf when never)."""
        r = self.rules
        dt = self.dt
        self._measure(now, px, py, pstamp, status_at, status_v)
        fresh = now - pstamp <= r.pose_stale_s
        hum = self.human
        status_ok = (now - status_at <= r.status_timeout_s) | hum  # a person sends no status
        bad_mode = ((modes == _FAULT) | (modes == _STOP)) & ~hum
        # A car never seen cannot drive (its client needs poses): it keeps its plan until seen.
        seen = np.isfinite(self.t_seen)
        hold = seen & (~fresh | bad_mode | ~status_ok)
        # A car that lags (or leads) its command restarts from its measured state; when it is
        # not held, or a held car may go again, it is re-planned below.
        lag = self.s_ref - self.s_meas
        off = fresh & (np.abs(lag) > r.lag_reset_m) & ~hum
        resume = fresh & self._held & ~hold & ~hum
        self._held = hold.copy()
        lags = off & ~self._lagging  # once per episode: a car lagging on and on is re-planned once
        self._lagging = off | (self._lagging & hold)
        self.s_ref = np.where(off, self.s_meas, self.s_ref)
        self.v_ref = np.where(off, np.minimum(np.maximum(self.v_meas, 0.0), self.v_ref), self.v_ref)
        self.on_plan &= ~off & ~hold
        self.replan_kept += len(self.overrides.expire(t))
        if hold.any():
            self.overrides.drop(hold.nonzero()[0])
        last_any = np.maximum(pstamp, status_at)
        gone = np.isfinite(last_any) & (now - last_any > r.release_s)
        for i in gone.nonzero()[0].tolist():
            if self.ids[i] not in self.released:
                self.released.add(self.ids[i])
                self._event(t, i, "release", f"unseen for {r.release_s:g} s: no longer kept clear")
        trusted = fresh & ~hold & (np.abs(lag) <= r.lag_reset_m)
        # Where each car is (last seen when stale) and where it will be over the horizon.
        pos = np.where(fresh, self.s_meas, self.s_seen)
        disp = np.where(trusted[:, None], self.prev_s - self.prev_s[:, :1], 0.0)
        vel = np.where(trusted[:, None], self.prev_v, 0.0)
        if hum.any():  # a human car: on at its measured speed (last seen when stale)
            v_h = np.where(fresh, self.v_meas, self.v_seen)[hum]
            disp[hum] = v_h[:, None] * (np.arange(self.k) * dt)[None, :]
            vel[hum] = v_h[:, None]
        alive = ~gone
        s_lead, v_lead, leader = self.ahead.find(pos, disp, vel, alive, r.lookahead_m)
        self._pending = (self._pending | lags | resume) & fresh & ~hold & alive
        new: list[int] = []
        if self._pending.any():
            again = self._pending.nonzero()[0][:_ROOTS_PER_TICK]
            self._pending[again] = False
            new = self._replan(t, again, pos, leader, s_lead[:, 0], trusted, hold)
        # The plan (or re-planned profile) from each car's own (delayed) time.
        t_us = round(t * 1e6)
        sp, vp = self._now_plan(None, t_us + self.grid_us[None, :])
        if new:  # the cars behind see the new profiles now, not a tick late
            disp[new] = sp[new] - sp[new, :1]
            vel[new] = vp[new]
            s_lead, v_lead, leader = self.ahead.find(pos, disp, vel, alive, r.lookahead_m)
        following = self.on_plan & ~self.overrides.mask(self.n)  # profiles: seen by their horizon
        motion = (self.delay, self.v_seen, self.v_ref, self.prev_s, self.prev_v, following)
        v_now = np.where(fresh, self.v_meas, self.v_seen)
        s_stop, release, zone_why = self.zones.step(
            t, pos, alive, fresh, trusted, motion, self.inverse, dt, hum, v_now
        )
        # The stop line holds at the horizon's samples before the release.
        t_k = self._t_k
        stop_k = np.where(t_k[None, :] < release[:, None], s_stop[:, None], _INF)
        stop_end = np.where(release > t_k[-1], s_stop, _INF)
        # Rows whose plan already keeps the rule are sent their plan untouched (checked only on
        # the rows on their plan, not held, and commanded where the plan is).
        plan_ok = np.zeros(self.n, dtype=bool)
        c = (self.on_plan & ~hold & (np.abs(self.s_ref - sp[:, 0]) < _TOL)).nonzero()[0]
        if c.size:
            sp_c, vp_c, lead_c = sp[c], vp[c], s_lead[c]
            g = lead_c - r.gamma - r.h * vp_c
            end_room = lead_c[:, -1] + v_lead[c, -1] ** 2 / (2 * r.brake) - r.gamma
            plan_ok[c] = (sp_c <= np.minimum(g + 1e-9, stop_k[c])).all(axis=1) & (
                sp_c[:, -1] + vp_c[:, -1] ** 2 / (2 * r.brake) <= np.minimum(end_room, stop_end[c])
            )
        work = (~plan_ok).nonzero()[0]
        if work.size == self.n:  # every row written here: no gathers
            s_out, v_out = integrate(
                self.s_ref,
                self.v_ref,
                np.where(hold[:, None], 0.0, vp),
                s_lead,
                v_lead,
                np.minimum(stop_k, stop_end[:, None]),
                r,
                dt,
            )
            s_out, v_out = np.ascontiguousarray(s_out), np.ascontiguousarray(v_out)
        else:
            s_out, v_out = sp.copy(), vp.copy()
            if work.size:
                s_out[work], v_out[work] = integrate(
                    self.s_ref[work],
                    self.v_ref[work],
                    np.where(hold[work, None], 0.0, vp[work]),
                    s_lead[work],
                    v_lead[work],
                    np.minimum(stop_k[work], stop_end[work, None]),
                    r,
                    dt,
                )
        # Reasons, for the event log.
        any_row = np.logical_or.reduce
        changed = any_row(np.abs(s_out - sp) > _TOL, axis=1) | any_row(
            np.abs(v_out - vp) > _V_TOL, axis=1
        )
        log_reasons(
            self,
            t,
            plan_ok | hum,  # a person is never held by the supervisor: nothing to log
            hold,
            changed,
            fresh,
            status_ok,
            modes,
            zone_why,
            leader,
            s_lead[:, 0] < s_stop,
        )
        # The command one tick on, and the delay it has taken against the plan.
        a0 = (v_out[:, 1] - v_out[:, 0]) / dt
        tau = self.tick_s
        s_next = s_out[:, 0] + v_out[:, 0] * tau + 0.5 * a0 * tau * tau
        v_next = v_out[:, 0] + a0 * tau
        if work.size:
            idx = work
            self.overrides.drop(idx)  # held off its profile: it follows its shifted plan
            t_plan = self.plan_time(idx, s_next[idx])
            self.delay[idx] = np.maximum(0.0, (t + tau) - t_plan)
        # The plan one tick on, every row at once (each row's from its own delay and profile).
        sp1, vp1 = self._now_plan(None, np.full((1, 1), round((t + tau) * 1e6), dtype=np.int64))
        sp1, vp1 = sp1[:, 0], vp1[:, 0]
        if work.size:
            self.on_plan[idx] = (np.abs(vp1[idx] - v_next[idx]) < _V_TOL) & ~hold[idx]
            self.s_ref[idx] = s_next[idx]
            self.v_ref[idx] = v_next[idx]
            snap = idx[self.on_plan[idx]]
            self.s_ref[snap] = sp1[snap]
        keep = plan_ok.nonzero()[0]
        if keep.size:
            self.s_ref[keep], self.v_ref[keep] = sp1[keep], vp1[keep]
        if hum.any():  # never commanded: its "command" is where it was measured
            self.s_ref[hum] = np.where(fresh, self.s_meas, self.s_seen)[hum]
            self.v_ref[hum] = np.where(fresh, self.v_meas, self.v_seen)[hum]
        self.prev_s, self.prev_v = s_out, v_out
        return s_out, v_out

    def _now_plan(self, rows: IntArray | None, t_us: IntArray) -> tuple[FloatArray, FloatArray]:
        """m, m/s: what each row (None: all) is to do at experiment times ``t_us`` (µs, (rows,
        k) or (1, k)): its re-planned profile before its end, else its plan at its own time."""
        d = self.delay if rows is None else self.delay[rows]
        t_own = t_us - np.rint(d * 1e6).astype(np.int64)[:, None]
        s, v = self.plan(t_own, rows)
        if self.overrides.active:
            self.overrides.lay_over(rows, np.broadcast_to(t_us, t_own.shape), s, v)
        return s, v

    def _replan(
        self,
        t: float,
        rows: IntArray,
        pos: FloatArray,
        leader: IntArray,
        lead_at: FloatArray,
        trusted: npt.NDArray[np.bool_],
        hold: npt.NDArray[np.bool_],
    ) -> list[int]:
        """Re-plan ``rows`` from their measured states, and the cars that depend on them; the
        rows that got a closed-form profile."""
        view = FleetView(
            t,
            pos,
            self.s_ref,
            self.v_ref,
            leader,
            lead_at,
            trusted,
            self.on_plan,
            hold,
            self.human,
            np.where(np.isfinite(self.t_seen), self.v_seen, 0.0),
            self.prev_s,
            self.prev_v,
        )
        # From its measured speed, no faster than it was told (a stale status reads high).
        v0 = np.minimum(np.maximum(self.v_meas, 0.0), np.maximum(self.v_ref, 0.0))
        starts = {i: (float(pos[i]), float(v0[i])) for i in rows.tolist()}
        new = []
        for i, got, why, _ in self.replanner.replan(view, starts, self._now_plan):
            self.replans[self.ids[i]] += 1
            self.on_plan[i] = True
            if got is None:
                self.overrides.active.pop(i, None)
                self.on_plan[i] = False
            else:
                self.replan_profiles += 1
                new.append(i)
                self.delay[i] = got.delay
                self.s_ref[i] = got.s0
                self.v_ref[i] = got.profile.v(0.0)[0]
            self._event(t, i, "replan", why)
        return new

    def _measure(
        self,
        now: float,
        px: FloatArray,
        py: FloatArray,
        pstamp: FloatArray,
        status_at: FloatArray,
        status_v: FloatArray,
    ) -> None:
        new = pstamp > self._stamp
        if not new.any():
            return
        sel = new.nonzero()[0]
        span = pstamp[sel] - self._stamp[sel]
        old = self.s_meas[sel]
        hint = old + self.v_meas[sel] * np.minimum(np.maximum(span, 0.0), 0.1)
        s = self.map.project(self.route[sel], hint, px[sel], py[sel])
        v_pose = np.where(span < 0.5, (s - old) / np.maximum(span, 1e-3), 0.0)
        status_fresh = now - status_at[sel] <= self.rules.status_timeout_s
        self.v_meas[sel] = np.where(status_fresh, status_v[sel], np.maximum(v_pose, 0.0))
        self.s_meas[sel] = s
        self._stamp[sel] = pstamp[sel]
        self.s_seen[sel] = s
        self.v_seen[sel] = self.v_meas[sel]
        self.t_seen[sel] = pstamp[sel]

    def _event(self, t: float, i: int, kind: str, what: str) -> None:
        ev = {"t": round(t, 3), "vehicle_id": self.ids[i], "kind": kind, "what": what}
        self.events.append(ev)
        self.events_total += 1

    # -- reporting -------------------------------------------------------------------------------

    def report(self) -> dict[str, object]:
        """Interventions and re-plans per vehicle, and the latest events (JSON-serialisable)."""
        return report(self)
