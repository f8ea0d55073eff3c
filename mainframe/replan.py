"""Re-planning from measured states, for the fleet supervisor: a closed-form energy-optimal
profile (cityspec.coordination) from where a car stands to its next control zone's entry, at
the earliest entry time its zone's queue and the car ahead allow; beyond it, the car's plan
shifted by the delay that leaves it.

A re-plan targets, in this order:

- the entry of the next conflict zone on the car's route when the car is in its control zone
  and can reach the zone's planned speed there within its bounds; the entry time is the
  earliest at which every car on a conflicting road that goes before it (in the zone, let in,
  or with an earlier slot) is predicted out, plus ``slot_margin_s``, and at which the gap
  γ + h·v to the car ahead holds over the profile and the zone's crossing;
- otherwise a point ``JOIN_M`` (or as far as it needs to reach its plan's speed) ahead, short
  of the next zone, at the earliest time the gap to the car ahead allows.

Speeds: a re-plan's floor is 0, not the control zone's v_min: a car restarting from rest, or
one that must wait for its slot, may be slower than v_min before its target; it reaches the
planned speed (≥ v_min) at the target. A car at rest for which no profile from now works (right
behind a car that is only starting, or with a late slot) waits where it stands 0.5, 1, 2 or
4 s, the first of these that works, before it goes.
A car stopped inside a zone restarts at once towards a point past the zone's exit, the zone
being held for it until it is out. Accelerations are planned at ``PLAN_SHARE`` of the
scenario's bounds, speeds within [0, v_max]. The supervisor's rules still clamp whatever a
profile says.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cityspec.coordination.optimal import (
    Bounds,
    Leader,
    ZonePlan,
    minimum_time,
    no_plan_reason,
    plan_at,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

PLAN_SHARE = 0.9  # of u_min, u_max: room for the cars' tracking
JOIN_M = 0.3  # m ahead at least, when the target is not a zone entry
_STEPS_S = (0.0, 0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
"""s after the earliest arrival the bounds allow, the arrivals tried"""
_HORIZON_S = _STEPS_S[-1]
CALLS_PER_TICK = 32
"""profiles tried per tick at most (≈ 0.1–0.3 ms each): a re-plan fits in the tick"""
_RESOLUTION_S = 0.02  # s, the entry time's resolution
_LEAD_STEP_S = 0.05  # s between tabulated positions of the car ahead
_WAITS_S = (0.5, 1.0, 2.0, 4.0)  # s a car at rest may wait where it stands before it goes
_AT_REST = 0.01  # m/s: slower counts as at rest (stopping from it takes one 50 ms sample)


@dataclass(frozen=True, eq=False)
class Replan:
    """One car's closed-form profile, in experiment time and command coordinates."""

    t0: float
    """s, experiment time it starts (a car at rest may wait there until then)"""
    s0: float
    """m, unwrapped route position it starts from"""
    profile: ZonePlan
    """the profile: position (m since ``s0``) and speed (m/s) over t − ``t0`` in [0, T] s"""
    delay: float
    """s, how far the car runs behind its plan once the profile ends"""
    entry: int
    """the zone entry it targets (mainframe.roadmap.RoadMap.entries), −1: a point on its road"""
    arcs: FloatArray
    """(arcs, 5): each arc's start (s since ``t0``), position (m since ``s0``), speed (m/s),
    acceleration (m/s²) and jerk (m/s³), for sampling many times at once"""

    def sample(self, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
        """m since ``s0`` and m/s at ``tau`` (s since ``t0``, within [0, T])."""
        a = self.arcs
        k = np.searchsorted(a[:, 0], tau, side="right") - 1
        np.clip(k, 0, a.shape[0] - 1, out=k)
        row = a[k]
        x = np.maximum(tau - row[:, 0], 0.0)
        u0, j = row[:, 3], row[:, 4]
        p = row[:, 1] + x * (row[:, 2] + x * (0.5 * u0 + x * j / 6.0))
        v = row[:, 2] + x * (u0 + 0.5 * j * x)
        return p, v

    @property
    def t_end(self) -> float:
        """s, experiment time the profile ends (at the target)"""
        return self.t0 + self.profile.T


@dataclass(frozen=True)
class Target:
    """Where a re-plan ends."""

    s: float
    """m, unwrapped route position"""
    v: float
    """m/s, the plan's speed there"""
    t_plan: float
    """s, the plan time at which the plan reaches ``s``"""
    entry: int
    """the zone entry at ``s``, −1: none"""
    after_s: float
    """s, how long past the target the gap to the car ahead must hold too (a zone's crossing)"""


def bounds_for(v_max: float, u_min: float, u_max: float, gamma: float, h: float) -> Bounds:
    """The bounds of a re-plan: speeds in [0, v_max] (the control zone's v_min does not bind a
    car that must wait or that starts from rest: the profile reaches the zone's speed at its
    target), the accelerations at ``PLAN_SHARE``."""
    return Bounds(0.0, v_max, PLAN_SHARE * u_min, PLAN_SHARE * u_max, gamma, h)


def solve_replan(
    t: float,
    s0: float,
    v0: float,
    target: Target,
    bounds: Bounds,
    leader: Leader | None,
    not_before: float,
    budget: list[int],
) -> Replan | None:
    """The earliest feasible closed-form profile from (``s0`` m, ``v0`` m/s) at ``t`` to
    ``target``, no sooner than ``not_before`` s from now; None when none exists within
    ``_HORIZON_S`` s, or within ``budget[0]`` profiles tried (counted down)."""
    dist = target.s - s0
    if dist <= 1e-3 or not math.isfinite(not_before):
        return None
    if leader is not None:
        # Behind a car that will not have moved on far enough in time: no profile can reach
        # the target keeping the gap (a deficit it starts with may not grow).
        span = np.array([0.0, _HORIZON_S + not_before + target.after_s + dist / 0.05])
        lead = leader(span)
        short0 = max(bounds.gamma + bounds.h * v0 - float(lead[0]), 0.0)
        if float(lead[1]) - dist < bounds.gamma + bounds.h * target.v - short0 - 1e-6:
            return None
    v0 = min(max(v0, 0.0), bounds.v_max)
    plan = _earliest(v0, dist, target.v, bounds, leader, not_before, target.after_s, budget)
    wait = 0.0
    if plan is None and v0 < _AT_REST:
        # At rest right behind a car that is only starting, a profile u = a·t + b would close
        # in on it at once (the gap grows with h·v); at rest with a late slot, it would have
        # to roll back first. Wait where it stands, then go.
        # With a late slot, first wait just long enough to make it at full acceleration.
        t_min = minimum_time(0.0, dist, target.v, bounds)
        late = (
            not_before - 1.05 * t_min if no_plan_reason(0.0, dist, target.v, bounds) is None else 0
        )
        waits = ((late,) if late > 0 else ()) + _WAITS_S
        for wait in waits:
            later = None if leader is None else _shifted(leader, wait)
            nb = not_before - wait
            plan = _earliest(0.0, dist, target.v, bounds, later, nb, target.after_s, budget)
            if plan is not None or budget[0] <= 0:
                break
    if plan is None:
        return None
    arcs = np.array([[pc.t_start, pc.p0, pc.v0, pc.u0, pc.jerk] for pc in plan.pieces])
    t0 = t + wait
    return Replan(t0, s0, plan, t0 + plan.T - target.t_plan, target.entry, arcs)


def _earliest(
    v0: float,
    dist: float,
    v_end: float,
    bounds: Bounds,
    leader: Leader | None,
    not_before: float,
    after: float,
    budget: list[int],
) -> ZonePlan | None:
    """The energy-optimal profile with the earliest arrival T ≥ ``not_before`` (s) at which it
    meets the bounds and the gap to ``leader``: arrivals tried ``_STEPS_S`` after the earliest
    the bounds allow (dense first: a moving car's window can be narrow), then bisected to
    ``_RESOLUTION_S`` between the last that failed and the first that worked; at most
    ``budget[0]`` profiles tried (counted down), so a re-plan fits in a tick."""
    if no_plan_reason(v0, dist, v_end, bounds) is not None:
        return None
    lo = max(minimum_time(v0, dist, v_end, bounds) * (1 + 1e-9), not_before, 1e-6)
    last = lo
    for k, step in enumerate(_STEPS_S):
        if budget[0] <= 0:
            return None
        budget[0] -= 1
        plan = plan_at(v0, dist, lo + step, v_end, bounds, leader, after)
        if plan is None:
            last = lo + step
            continue
        a, b = last, lo + step
        while k and b - a > _RESOLUTION_S:
            budget[0] -= 1
            mid = 0.5 * (a + b)
            got = plan_at(v0, dist, mid, v_end, bounds, leader, after)
            if got is None:
                a = mid
            else:
                b, plan = mid, got
        return plan
    return None


def _shifted(leader: Leader, wait: float) -> Leader:
    def pos(tau: np.ndarray) -> np.ndarray:
        return leader(np.asarray(tau, dtype=float) + wait)

    return pos


def lead_table(s_rel: FloatArray) -> Leader:
    """A car ahead from its positions (m, the follower's coordinates) tabulated every
    ``_LEAD_STEP_S`` s from now; past the table it stays at its last position."""
    grid = np.arange(s_rel.size) * _LEAD_STEP_S

    def pos(tau: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(tau, dtype=float), grid, s_rel)

    return pos


def lead_grid(span_s: float) -> FloatArray:
    """s, the times from now a car ahead is tabulated at for ``lead_table``."""
    return np.arange(0.0, span_s + _LEAD_STEP_S, _LEAD_STEP_S)


@dataclass(frozen=True, eq=False)
class _Stack:
    """The active profiles side by side, one row each."""

    items: tuple[tuple[int, Replan], ...]
    """the (row, profile) pairs these were built from"""
    rows: IntArray
    """each profile's row"""
    t0: FloatArray
    """s, (profiles, 1): each profile's start"""
    s0: FloatArray
    """m, (profiles, 1): where each starts"""
    length: FloatArray
    """s, (profiles, 1): each profile's duration T"""
    arcs: FloatArray
    """(profiles, arcs, 5) as ``Replan.arcs``, padded with arcs starting at +inf"""


class Overrides:
    """The re-planned cars' profiles, by row, laid over their plans."""

    def __init__(self) -> None:
        self.active: dict[int, Replan] = {}
        self._stack: _Stack | None = None

    def reset(self) -> None:
        self.active.clear()
        self._stack = None

    def mask(self, n: int) -> npt.NDArray[np.bool_]:
        """Rows that follow a profile now."""
        out = np.zeros(n, dtype=bool)
        if self.active:
            out[list(self.active)] = True
        return out

    def expire(self, t: float) -> list[int]:
        """Drop the profiles that have ended by ``t`` (s); the rows dropped."""
        done = [i for i, r in self.active.items() if r.t_end <= t]
        for i in done:
            del self.active[i]
        return done

    def drop(self, rows: IntArray) -> None:
        if not self.active:
            return
        for i in rows.tolist():
            self.active.pop(i, None)

    def lay_over(self, rows: IntArray | None, t_us: IntArray, s: FloatArray, v: FloatArray) -> None:
        """Replace, in place, the plan's s (m) and v (m/s) of ``rows`` (None: every row) at
        experiment times ``t_us`` (µs, (rows, k)) by the profiles before their ends. All the
        profiles at once: each sampled exactly as ``Replan.sample`` does."""
        if not self.active:
            return
        st = self._stacked()
        if rows is None:
            at, keep = st.rows, np.ones(st.rows.size, dtype=bool)
        else:
            eq = rows[None, :] == st.rows[:, None]  # the first place of each row in ``rows``
            at, keep = eq.argmax(axis=1), eq.any(axis=1)
        tau = t_us[at] * 1e-6 - st.t0
        on = (tau < st.length) & keep[:, None]
        if not on.any():
            return
        o, c = on.nonzero()
        tau_on = np.maximum(tau[o, c], 0.0)
        # The arc each time falls in: how many arcs start at or before it, less one (the
        # padding starts at +inf and never counts).
        k = (st.arcs[o, :, 0] <= tau_on[:, None]).sum(axis=1) - 1
        np.maximum(k, 0, out=k)
        row = st.arcs[o, k]
        x = np.maximum(tau_on - row[:, 0], 0.0)
        u0, j = row[:, 3], row[:, 4]
        p_on = row[:, 1] + x * (row[:, 2] + x * (0.5 * u0 + x * j / 6.0))
        v_on = row[:, 2] + x * (u0 + 0.5 * j * x)
        s[at[o], c] = st.s0[o, 0] + p_on
        v[at[o], c] = np.maximum(v_on, 0.0)

    def _stacked(self) -> _Stack:
        """The active profiles side by side, rebuilt when they change."""
        now = tuple(self.active.items())
        got = self._stack
        if (
            got is None
            or len(got.items) != len(now)
            or any(a[0] != b[0] or a[1] is not b[1] for a, b in zip(got.items, now, strict=True))
        ):
            reps = [r for _, r in now]
            n_arcs = max(r.arcs.shape[0] for r in reps)
            arcs = np.zeros((len(reps), n_arcs, 5))
            arcs[:, :, 0] = np.inf
            for o, r in enumerate(reps):
                arcs[o, : r.arcs.shape[0]] = r.arcs
            got = self._stack = _Stack(
                now,
                np.array([i for i, _ in now], dtype=np.intp),
                np.array([[r.t0] for r in reps]),
                np.array([[r.s0] for r in reps]),
                np.array([[r.profile.T] for r in reps]),
                arcs,
            )
        return got
