"""Closed-form energy-optimal motion through one control zone (derivation: docs/planner.md).

Minimize ½∫u² for the double integrator ṗ = v, v̇ = u from (p=0, v0) at t=0 to (p=D, v_m) at
t=T. Unconstrained: u = a t + b. When a speed or acceleration bound would become active, the
unconstrained arc is pieced with a constrained one (v = v_max/v_min cruise, u = u_max/u_min),
with position and speed continuous at the junctions and the junction conditions of optimality
(u = 0 where a speed arc begins or ends; u continuous where an acceleration arc ends). When no
piecing is feasible, or the rear-end constraint against the leader fails, the arrival time is
moved to the nearest later feasible one. The result always states which case it used; a profile
that is still infeasible says so in ``violations`` — nothing is emitted silently.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from cityspec.coordination.arcs import (
    Bounds,
    Piece,
    accel_arc,
    check_bounds,
    reverse_arcs,
    speed_arc,
    trapezoid_arcs,
    unconstrained_arc,
    unconstrained_coefficients,
)

__all__ = [
    "Bounds",
    "Leader",
    "Piece",
    "ZonePlan",
    "earliest_plan",
    "minimum_time",
    "no_plan_reason",
    "plan_at",
    "solve",
    "unconstrained_coefficients",
]


@dataclass(frozen=True)
class ZonePlan:
    """An energy-optimal profile over [0, T] (t relative to entry), held at v_m afterwards."""

    pieces: tuple[Piece, ...]
    """The arcs in time order, continuous in p and v."""
    T: float
    """s, arrival time at the end of the control zone (t^m − t^0)."""
    distance: float
    """m, D = L − p(t^0)."""
    v_end: float
    """m/s, speed at arrival (v^z)."""
    case: str
    """'unconstrained', 'v_max_arc', 'v_min_arc', 'u_max_arc', 'u_min_arc', optionally
    followed by '+t_m_moved' (arrival time moved later to become feasible); 'trapezoid' (a
    feasible bang-cruise-bang fallback when no optimal piecing exists); 'infeasible'."""
    T_requested: float
    """s, the arrival time asked for before any move."""
    violations: tuple[str, ...] = field(default=())
    """Constraints still violated (empty when feasible). Never silently non-empty: callers
    report it."""

    @property
    def feasible(self) -> bool:
        return not self.violations

    def _eval(self, t: np.ndarray, what: int) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        out = np.empty_like(t)
        starts = np.array([p.t_start for p in self.pieces])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.pieces) - 1)
        p_end, v_end, _ = self.pieces[-1].end_state()
        for k, pc in enumerate(self.pieces):
            m = idx == k
            if not m.any():
                continue
            tau = np.clip(t[m] - pc.t_start, 0.0, None)
            if what == 0:
                val = pc.p0 + pc.v0 * tau + pc.u0 * tau**2 / 2 + pc.jerk * tau**3 / 6
            elif what == 1:
                val = pc.v0 + pc.u0 * tau + pc.jerk * tau**2 / 2
            else:
                val = pc.u0 + pc.jerk * tau
            out[m] = val
        after = t > self.T
        if after.any():  # beyond the zone: cruise at the exit speed
            out[after] = (
                (p_end + v_end * (t[after] - self.T))
                if what == 0
                else (v_end if what == 1 else 0.0)
            )
        return out

    def state(self, t: float) -> tuple[float, float]:
        """(m, m/s) position and speed at one time: the fast scalar path."""
        if t > self.T:
            p_end, v_end, _ = self.pieces[-1].end_state()
            return p_end + v_end * (t - self.T), v_end
        pc = self.pieces[0]
        for cand in self.pieces[1:]:
            if t >= cand.t_start:
                pc = cand
        tau = max(t - pc.t_start, 0.0)
        p = pc.p0 + pc.v0 * tau + pc.u0 * tau * tau / 2 + pc.jerk * tau**3 / 6
        return p, pc.v0 + pc.u0 * tau + pc.jerk * tau * tau / 2

    def p(self, t: np.ndarray | float) -> np.ndarray:
        """m, position since entry at t (s since entry)."""
        return self._eval(np.atleast_1d(t), 0)

    def v(self, t: np.ndarray | float) -> np.ndarray:
        """m/s, speed at t."""
        return self._eval(np.atleast_1d(t), 1)

    def u(self, t: np.ndarray | float) -> np.ndarray:
        """m/s², acceleration at t."""
        return self._eval(np.atleast_1d(t), 2)

    def energy(self) -> float:
        """m²/s³, ½∫u² over the arcs."""
        return sum(pc.energy() for pc in self.pieces)


def _candidates(
    v0: float, v_m: float, D: float, T: float, b: Bounds
) -> Iterator[tuple[str, list[Piece]]]:
    """Yield (case, pieces) in the order tried: unconstrained first, then the pieced cases."""
    first = [unconstrained_arc(v0, v_m, D, T)]
    yield "unconstrained", first
    bad = check_bounds(first, b)
    if "v_max" in bad:
        pcs = speed_arc(v0, v_m, D, T, b.v_max, "v_max")
        if pcs:
            yield "v_max_arc", pcs
    if "v_min" in bad:
        pcs = speed_arc(v0, v_m, D, T, b.v_min, "v_min")
        if pcs:
            yield "v_min_arc", pcs
    if "u_max" in bad or "u_min" in bad:
        a, bb = unconstrained_coefficients(v0, v_m, D, T)
        if bb > b.u_max:
            pcs = accel_arc(v0, v_m, D, T, b.u_max, "u_max")
            if pcs:
                yield "u_max_arc", pcs
        if bb < b.u_min:
            pcs = accel_arc(v0, v_m, D, T, b.u_min, "u_min")
            if pcs:
                yield "u_min_arc", pcs
        u_T = a * T + bb
        for uc, kind in ((b.u_max, "u_max"), (b.u_min, "u_min")):
            if (kind == "u_max" and u_T > b.u_max) or (kind == "u_min" and u_T < b.u_min):
                rev = accel_arc(v_m, v0, D, T, -uc, kind)
                if rev:
                    yield f"{kind}_arc", reverse_arcs(rev, D, T)


def _meets_boundary(pieces: Sequence[Piece], v0: float, D: float, v_m: float) -> bool:
    p_e, v_e, _ = pieces[-1].end_state()
    tol = 1e-7 * max(1.0, D)
    return abs(pieces[0].v0 - v0) < tol and abs(p_e - D) < tol and abs(v_e - v_m) < tol


Leader = Callable[[np.ndarray], np.ndarray]
"""Position of the vehicle ahead (same lane) in the follower's zone coordinates, t since
the follower's entry."""


def _rear_end_ok(
    plan: ZonePlan, leader: Leader | None, b: Bounds, after: float = 0.0, dt: float = 0.05
) -> bool:
    """The rear-end constraint over the plan and ``after`` s of holding v_m beyond it."""
    if leader is None:
        return True
    t = np.arange(0.0, plan.T + after + dt, dt)
    short = b.gamma + b.h * plan.v(t) - (leader(t) - plan.p(t))
    # a car that entered already closer than δ may not fall further behind it (the deficit it
    # entered with is reported by the violation check, not hidden here)
    return bool(np.all(short <= max(float(short[0]), 0.0) + 1e-6))


def _follower_ok(plan: ZonePlan, follower: Leader | None, b: Bounds, dt: float = 0.05) -> bool:
    """The car behind (committed to its own plan, position in our coordinates, NaN once it is
    free to replan) keeps γ + h·v behind us; a deficit it already has may not grow."""
    if follower is None:
        return True
    t = np.arange(0.0, 30.0, dt)
    f = follower(t)
    ok = np.isfinite(f)
    if not ok.any():
        return True
    t, f = t[ok], f[ok]
    v_f = np.gradient(f, dt) if f.size > 1 else np.zeros_like(f)
    short = b.gamma + b.h * v_f - (plan.p(t) - f)
    return bool(np.all(short <= max(float(short[0]), 0.0) + 1e-6))


def plan_at(
    v0: float,
    D: float,
    T: float,
    v_m: float,
    bounds: Bounds,
    leader: Leader | None = None,
    after: float = 0.0,
    follower: Leader | None = None,
) -> ZonePlan | None:
    """The energy-optimal plan arriving exactly at T, or None when no optimal piecing meets the
    bounds and the rear-end constraint (over the plan and ``after`` s at v_m beyond it; no
    trapezoid, no moving of T)."""
    for case, pieces in _candidates(v0, v_m, D, T, bounds):
        if check_bounds(pieces, bounds) or not _meets_boundary(pieces, v0, D, v_m):
            continue
        plan = ZonePlan(tuple(pieces), T, D, v_m, case, T)
        if _rear_end_ok(plan, leader, bounds, after) and _follower_ok(plan, follower, bounds):
            return plan
    return None


def no_plan_reason(v0: float, D: float, v_m: float, bounds: Bounds) -> str | None:
    """Why no profile within the bounds joins (0, v0) to (D, v_m) at any time, or None when
    one exists (the speed change fits in D at the acceleration bounds, and the speeds are in
    range)."""
    if v0 > bounds.v_max + 1e-9:
        return f"enters at {v0:.2f} m/s, above v_max {bounds.v_max:.2f} m/s"
    if not bounds.v_min - 1e-9 <= v_m <= bounds.v_max + 1e-9:
        return f"zone speed {v_m:.2f} m/s outside [{bounds.v_min:.2f}, {bounds.v_max:.2f}] m/s"
    if v_m < v0:
        need = (v0 * v0 - v_m * v_m) / (2 * -bounds.u_min)
        if need > D + 1e-9:
            return (
                f"braking from {v0:.2f} to {v_m:.2f} m/s at {bounds.u_min:g} m/s² needs "
                f"{need:.2f} m, only {D:.2f} m of control zone left"
            )
    elif v_m > v0:
        need = (v_m * v_m - v0 * v0) / (2 * bounds.u_max)
        if need > D + 1e-9:
            return (
                f"speeding up from {v0:.2f} to {v_m:.2f} m/s at {bounds.u_max:g} m/s² needs "
                f"{need:.2f} m, only {D:.2f} m of control zone left"
            )
    return None


def minimum_time(v0: float, D: float, v_m: float, bounds: Bounds) -> float:
    """s, the time-optimal arrival (bang-bang: u_max up to a peak speed ≤ v_max, cruise, u_min
    down to v_m): a lower bound on every feasible T. Assumes no_plan_reason(...) is None."""
    a, d = bounds.u_max, -bounds.u_min
    peak2 = (D + v0 * v0 / (2 * a) + v_m * v_m / (2 * d)) / (1 / (2 * a) + 1 / (2 * d))
    peak = max(np.sqrt(max(peak2, 0.0)), v0, v_m)
    if peak <= bounds.v_max:
        return float(max((peak - v0) / a + (peak - v_m) / d, 0.0) or D / max(v0, 1e-9))
    vp = bounds.v_max
    d_ramps = (vp * vp - v0 * v0) / (2 * a) + (vp * vp - v_m * v_m) / (2 * d)
    return float((vp - v0) / a + (vp - v_m) / d + (D - d_ramps) / vp)


def earliest_plan(
    v0: float,
    D: float,
    v_m: float,
    bounds: Bounds,
    leader: Leader | None = None,
    not_before: float = 0.0,
    horizon: float = 60.0,
    scan: float = 0.05,
    resolution: float = 0.005,
    after: float = 0.0,
    follower: Leader | None = None,
) -> ZonePlan | None:
    """The energy-optimal plan with the earliest arrival T ≥ ``not_before`` at which one meets
    the bounds and the rear-end constraint: the upper-level time problem of Malikopoulos,
    Beaver and Chremos (Automatica 2021), solved over the pieced arcs of this module.

    Scans T upward from max(minimum_time, not_before) in ``scan`` steps up to ``horizon`` s,
    then bisects the first feasible step to ``resolution``. The rear-end constraint is also
    checked over ``after`` s at v_m beyond T (the conflict zone), and against ``follower``,
    a car behind that is committed to its own plan (plan_at). None when nothing is
    feasible (see no_plan_reason for the geometric causes).
    """
    if D <= 0 or v0 < 0:
        raise ValueError(f"bad boundary conditions: D={D}, v0={v0}")
    if no_plan_reason(v0, D, v_m, bounds) is not None:
        return None
    lo = max(minimum_time(v0, D, v_m, bounds) * (1 + 1e-9), not_before, 1e-6)
    plan = plan_at(v0, D, lo, v_m, bounds, leader, after, follower)
    if plan is not None:
        return plan
    k = 1
    while k * scan <= horizon:
        T = lo + k * scan
        plan = plan_at(v0, D, T, v_m, bounds, leader, after, follower)
        if plan is not None:
            a, b = T - scan, T
            while b - a > resolution:
                mid = (a + b) / 2
                got = plan_at(v0, D, mid, v_m, bounds, leader, after, follower)
                if got is None:
                    a = mid
                else:
                    b, plan = mid, got
            return plan
        k += 1
    return None


def solve(
    v0: float,
    D: float,
    T: float,
    v_m: float,
    bounds: Bounds,
    leader: Leader | None = None,
    max_shift: float = 30.0,
    shift_step: float = 0.1,
) -> ZonePlan:
    """Energy-optimal profile from (0, v0) to (D, v_m) arriving at T (s after entry).

    Tries the unconstrained solution, then the pieced constrained ones; if none is feasible
    (bounds and the rear-end constraint against ``leader``), moves T later (0.5 s scan, then
    ``shift_step`` resolution) up to ``max_shift``; then the same with the feasible trapezoid
    fallback. If still infeasible, returns the unconstrained plan at the requested T with
    ``violations`` filled in.
    """
    if D <= 0 or T <= 0 or v0 < 0:
        raise ValueError(f"bad boundary conditions: D={D}, T={T}, v0={v0}")

    def optimal(Tk: float, moved: bool) -> ZonePlan | None:
        for case, pieces in _candidates(v0, v_m, D, Tk, bounds):
            if check_bounds(pieces, bounds) or not _meets_boundary(pieces, v0, D, v_m):
                continue
            plan = ZonePlan(tuple(pieces), Tk, D, v_m, case + ("+t_m_moved" if moved else ""), T)
            if _rear_end_ok(plan, leader, bounds):
                return plan
        return None

    def trapezoid(Tk: float, moved: bool) -> ZonePlan | None:
        trap = trapezoid_arcs(v0, v_m, D, Tk, bounds)
        if trap and not check_bounds(trap, bounds) and _meets_boundary(trap, v0, D, v_m):
            plan = ZonePlan(
                tuple(trap), Tk, D, v_m, "trapezoid" + ("+t_m_moved" if moved else ""), T
            )
            if _rear_end_ok(plan, leader, bounds):
                return plan
        return None

    # scan later arrival times coarsely, then refine to shift_step inside the first hit
    coarse = max(shift_step, 0.5)
    for attempt in (optimal, trapezoid):
        plan = attempt(T, False)
        if plan:
            return plan
        for k in range(1, int(max_shift / coarse) + 1):
            plan = attempt(T + k * coarse, True)
            if plan:
                base = T + (k - 1) * coarse
                for j in range(1, round(coarse / shift_step)):
                    finer = attempt(base + j * shift_step, True)
                    if finer:
                        return finer
                return plan
    pieces = [unconstrained_arc(v0, v_m, D, T)]
    bad = check_bounds(pieces, bounds)
    plan = ZonePlan(tuple(pieces), T, D, v_m, "infeasible", T)
    if not _rear_end_ok(plan, leader, bounds):
        bad.append("rear_end")
    return ZonePlan(tuple(pieces), T, D, v_m, "infeasible", T, tuple(bad or ["no_feasible_t_m"]))
