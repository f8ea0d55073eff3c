"""Which cars a re-plan concerns and what it is bound by, for the fleet supervisor: the car
itself, then the cars whose schedules depend on it, in order: the cars behind it on its lane
whose plans no longer keep the gap to its new profile (or that were held behind it), and the
cars on a conflicting road whose zone slot its new entry overlaps (later in that zone's order).
Each is re-planned from its command by the same rule (mainframe.replan), seeing the profiles of
those re-planned before it. Sans-IO: arrays and ``t`` in, profiles out."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cityspec.coordination.optimal import Leader
from mainframe.fleet_rules import SupervisorRules
from mainframe.plan_inverse import PlanEval, PlanInverse
from mainframe.replan import (
    CALLS_PER_TICK,
    JOIN_M,
    PLAN_SHARE,
    Overrides,
    Replan,
    Target,
    bounds_for,
    lead_grid,
    lead_table,
    solve_replan,
)
from mainframe.roadmap import RoadMap
from mainframe.zone_slots import ZoneSlots

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
RowsEval = Callable[[IntArray, IntArray], tuple[FloatArray, FloatArray]]
"""(rows, µs experiment times (rows, k)) → each row's current plan (s m, v m/s), (rows, k)"""

MAX_PER_EVENT = 4  # cars re-planned for one car's re-plan, itself included
_LEAD_SPAN_S = 30.0  # s of the car ahead's motion a re-plan is checked against
_PAST_EXIT_M = 0.1  # m past a zone's exit a car stopped inside it re-plans to
SLOT_SLACK_S = 0.15
"""s a re-planned entry leaves after the car before it is predicted out, on top of the zone
rule's margin: a profile reaches the zone at speed, and a car too close to stop is let in, so
a car before it slowed at the last moment would still be there"""


@dataclass(frozen=True)
class FleetView:
    """What the supervisor knows this tick, for re-planning (rows: cars)."""

    t: float
    """s, experiment time"""
    pos: FloatArray
    """m, where each car is (measured; last seen when stale)"""
    s_ref: FloatArray
    """m, each car's command"""
    v_ref: FloatArray
    """m/s, each car's command speed"""
    leader: IntArray
    """the row ahead of each car (−1: none within the look-ahead)"""
    lead_at: FloatArray
    """m, where the car ahead is now, in each car's coordinates (inf: none)"""
    moving: BoolArray
    """cars trusted to follow what they are sent"""
    on_plan: BoolArray
    """cars on their plan (or profile)"""
    held: BoolArray
    """cars held (stale, no status, a fault): not re-planned"""
    human: BoolArray
    """cars driven by people: never re-planned, predicted at ``v_now``"""
    v_now: FloatArray
    """m/s, each car's measured speed"""
    prev_s: FloatArray
    """m, (cars, k): the horizons last sent"""
    prev_v: FloatArray
    """m/s, (cars, k): the horizons last sent"""


class Rescheduler:
    """Re-plans cars over ``roadmap`` with the plan ``plan`` and its ``inverse``."""

    def __init__(
        self,
        roadmap: RoadMap,
        route: npt.NDArray[np.intp],
        rules: SupervisorRules,
        plan: PlanEval,
        inverse: PlanInverse,
        zones: ZoneSlots,
        dt: float,
        ids: list[int],
    ) -> None:
        self.ids = ids
        self.map = roadmap
        self.route = route
        self.rules = rules
        self.plan = plan
        self.inverse = inverse
        self.zones = zones
        self.dt = dt
        self.overrides = Overrides()
        self._budget = [CALLS_PER_TICK]

    def replan(
        self, view: FleetView, starts: dict[int, tuple[float, float]], now_plan: RowsEval
    ) -> list[tuple[int, Replan | None, str, int]]:
        """Re-plan the rows of ``starts`` (row → position m, speed m/s), then the cars that
        depend on them (from their commands). Per car re-planned: its row, its profile (None:
        no closed-form profile; it catches up with its plan), what it was re-planned for, and
        the row of ``starts`` it was re-planned for. Profiles are installed in
        ``self.overrides`` as found."""
        out: list[tuple[int, Replan | None, str, int]] = []
        done: set[int] = set()
        self._budget = [CALLS_PER_TICK]
        queue = [(i, s0, v0, "", i) for i, (s0, v0) in starts.items()]
        while queue and len(out) < MAX_PER_EVENT * len(starts):
            i, s0, v0, cause, root = queue.pop(0)
            if i in done:
                continue
            done.add(i)
            got, why = self._one(view, i, s0, v0, now_plan)
            out.append((i, got, (cause + "; " if cause else "") + why, root))
            if got is None:
                continue
            self.overrides.active[i] = got
            after = [(f, f"behind {self.ids[i]}") for f in self._behind(view, i, now_plan)]
            if got.entry >= 0:
                after += [(q, f"after {self.ids[i]}") for q in self._after_in_zone(view, i, got)]
            queue += [
                (f, float(view.s_ref[f]), float(view.v_ref[f]), why_f, root)
                for f, why_f in after
                if f not in done
            ]
        return out

    # -- one car ---------------------------------------------------------------------------------

    def _one(
        self, view: FleetView, i: int, s0: float, v0: float, now_plan: RowsEval
    ) -> tuple[Replan | None, str]:
        r = self.rules
        target = self._target(i, s0, v0)
        if target is None:
            return None, "no target short of the next zone: catching up with its plan"
        b = bounds_for(r.v_max, -r.brake, r.accel, r.gamma, r.h)
        not_before = self._slot(view, i, target) if target.entry >= 0 else 0.0
        if not math.isfinite(not_before):
            zone = self.map.entries[target.entry].zone_id
            return None, f"zone {zone} held by a car not seen leaving: catching up with its plan"
        leader = self._leader(view, i, s0, now_plan)
        got = solve_replan(view.t, s0, v0, target, b, leader, not_before, self._budget)
        for _ in range(3):  # a later entry may fall behind another slot: go after it too
            if got is None or target.entry < 0:
                break
            later = self._slot(view, i, target, got.t_end - view.t)
            if later <= got.t_end - view.t + 1e-6:
                break
            got = solve_replan(view.t, s0, v0, target, b, leader, later, self._budget)
        if got is None:
            return None, "no closed-form profile: catching up with its plan"
        where = (
            f"zone {self.map.entries[target.entry].zone_id}"
            if target.entry >= 0
            else f"{target.s - s0:.2f} m on"
        )
        return got, f"{where} at t = {got.t_end:.2f} s ({got.profile.case})"

    def _plan_speed(self, i: int, s: float) -> tuple[float, float]:
        """(s, m/s): the plan time at which row ``i``'s plan reaches ``s`` and its speed there."""
        t_p = float(self.inverse.time_at(np.array([i]), np.array([s]))[0])
        if not math.isfinite(t_p):
            return t_p, 0.0
        _, v = self.plan(np.array([[round(t_p * 1e6)]], dtype=np.int64), np.array([i]))
        return t_p, float(v[0, 0])

    def _target(self, i: int, s0: float, v0: float) -> Target | None:
        z = self.zones
        length = float(self.map.length[self.route[i]])
        mine = self.map.by_route[int(self.route[i])]
        ahead_m, nxt = math.inf, -1
        u = PLAN_SHARE * min(self.rules.accel, self.rules.brake)
        for e in mine:
            rel = (s0 - z.start[e]) % length
            if rel < z.zone_len[e, 0]:  # inside: restart towards past its exit
                past = float(z.zone_len[e, 0]) - rel + _PAST_EXIT_M
                t_p, v_p = self._plan_speed(i, s0 + past)
                reach = 1.2 * abs(v_p * v_p - v0 * v0) / (2 * u)
                if reach > past:
                    t_p, v_p = self._plan_speed(i, s0 + reach)
                s_t = s0 + max(past, reach)
                return Target(s_t, v_p, t_p, -1, 0.0) if math.isfinite(t_p) else None
            if length - rel < ahead_m:
                ahead_m, nxt = length - rel, e
        if nxt >= 0 and ahead_m <= z.control[nxt]:
            t_p, v_p = self._plan_speed(i, s0 + ahead_m)
            if math.isfinite(t_p) and abs(v_p * v_p - v0 * v0) / (2 * u) <= ahead_m:
                crossing = float(z.zone_len[nxt, 0]) + self.rules.car_length
                return Target(s0 + ahead_m, v_p, t_p, nxt, crossing / max(v_p, 0.05))
        t_p, v_p = self._plan_speed(i, s0 + JOIN_M)
        reach = max(JOIN_M, 1.2 * abs(v_p * v_p - v0 * v0) / (2 * u))
        if reach > ahead_m - 0.05:
            return None
        if reach > JOIN_M:
            t_p, v_p = self._plan_speed(i, s0 + reach)
        return Target(s0 + reach, v_p, t_p, -1, 0.0) if math.isfinite(t_p) else None

    def _slot(self, view: FleetView, i: int, target: Target, t_m: float = -math.inf) -> float:
        """s from now, the earliest entry at ``target``'s zone after every car on a
        conflicting road that goes before row ``i`` is predicted out (inf: one is not known to
        leave); ``t_m`` (s from now) an entry time already found, to go after the slots it
        overlaps too."""
        z, e, t = self.zones, target.entry, view.t
        rivals = self.map.conflict[e]
        t_in, t_out = z.t_in[rivals], z.t_out[rivals]
        others = np.ones(t_in.shape[1], dtype=bool)
        others[i] = False
        near = np.isfinite(t_in) & others[None, :]
        first = z.holders[rivals] & others[None, :]
        if not z.holders[e, i]:
            # A car keeps its place in the zone's order: the cars with an earlier slot than
            # the one it had go first; one that had none goes after the cars due before it.
            mine = z.key[e, i]
            if math.isfinite(mine):
                first |= near & (z.key[rivals] < mine)
            elif self.rules.live:
                first |= near & np.isfinite(z.key[rivals])
            else:
                first |= near & (t_in < t + t_m)
        if not np.any(first):
            return max(t_m, 0.0)
        out = float(np.max(t_out[first])) + self.rules.slot_margin_s + SLOT_SLACK_S
        return max(out - t, t_m, 0.0)

    def _leader(self, view: FleetView, i: int, s0: float, now_plan: RowsEval) -> Leader | None:
        j = int(view.leader[i])
        if j < 0:
            return None
        grid = lead_grid(_LEAD_SPAN_S)
        gap0 = float(view.lead_at[i]) - s0
        return lead_table(gap0 + self._motion(view, j, grid, now_plan))

    def _motion(self, view: FleetView, j: int, grid: FloatArray, now_plan: RowsEval) -> FloatArray:
        """m, how far row ``j`` is predicted to move over ``grid`` (s from now)."""
        if view.human[j]:
            return max(float(view.v_now[j]), 0.0) * grid
        if not view.moving[j] or view.held[j]:
            return np.zeros_like(grid)
        if view.on_plan[j] or j in self.overrides.active:
            t_us = np.rint((view.t + grid) * 1e6).astype(np.int64)[None, :]
            s, _ = now_plan(np.array([j]), t_us)
            return np.asarray(s[0] - s[0, 0])
        k_t = np.arange(view.prev_s.shape[1]) * self.dt
        run = view.prev_s[j] - view.prev_s[j, 0]
        past = np.interp(grid, k_t, run) + np.maximum(grid - k_t[-1], 0.0) * view.prev_v[j, -1]
        return np.asarray(past)

    # -- the cars that depend on it --------------------------------------------------------------

    def _behind(self, view: FleetView, i: int, now_plan: RowsEval) -> list[int]:
        """Rows right behind row ``i`` whose plans break the gap to its new profile, or that
        were held behind it."""
        rows = np.flatnonzero((view.leader == i) & ~view.held & ~view.human & view.moving).tolist()
        out = []
        k = view.prev_s.shape[1]
        grid: FloatArray = np.arange(k, dtype=np.float64) * self.dt
        for f in rows:
            if not view.on_plan[f]:
                out.append(f)
                continue
            lead = float(view.lead_at[f]) + self._motion(view, i, grid, now_plan)
            t_us = np.rint((view.t + grid) * 1e6).astype(np.int64)[None, :]
            s, v = now_plan(np.array([f]), t_us)
            if np.any(s[0] > lead - self.rules.gamma - self.rules.h * v[0] + 1e-6):
                out.append(f)
        return out

    def _after_in_zone(self, view: FleetView, i: int, got: Replan) -> list[int]:
        """Rows on a conflicting road, waiting at ``got``'s zone, whose entry falls before row
        ``i`` is out of it: they go after it, in their order."""
        z, e = self.zones, got.entry
        t_out_i = self._exit_time(i, got) + self.rules.slot_margin_s + SLOT_SLACK_S
        rivals = np.flatnonzero(self.map.conflict[e])
        cand: list[tuple[float, int]] = []
        for p in rivals.tolist():
            for q in np.flatnonzero(np.isfinite(z.t_in[p]) & ~z.holders[p]).tolist():
                mine = z.key[e, i]
                late = z.key[p, q] > mine if math.isfinite(mine) else z.t_in[p, q] >= got.t_end
                if (
                    q != i
                    and late
                    and z.t_in[p, q] < t_out_i
                    and not view.held[q]
                    and not view.human[q]
                    and view.moving[q]
                ):
                    cand.append((float(z.key[p, q]), q))
        return [q for _, q in sorted(cand)]

    def _exit_time(self, i: int, got: Replan) -> float:
        """s, when row ``i`` is predicted out of its target zone on its new schedule."""
        exit_s = got.s0 + got.profile.distance + float(self.zones.zone_len[got.entry, 0])
        t_p = float(self.inverse.time_at(np.array([i]), np.array([exit_s]))[0])
        return t_p + got.delay
