"""The arcs an energy-optimal profile is pieced from (derivations: docs/planner.md).

An arc has constant jerk: u = u0 + j·τ. The unconstrained optimum is one such arc
(u = a t + b); constrained solutions join it to cruise arcs (v = v_max or v_min, u = 0) or to
saturated ones (u = u_max or u_min), with position and speed continuous at the junctions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_EPS = 1e-9


@dataclass(frozen=True)
class Bounds:
    """Full-scale bounds inside a control zone."""

    v_min: float
    """m/s, minimum speed."""
    v_max: float
    """m/s, maximum speed."""
    u_min: float
    """m/s², maximum deceleration (negative)."""
    u_max: float
    """m/s², maximum acceleration."""
    gamma: float = 0.0
    """m, standstill gap of the rear-end constraint δ = γ + h·v."""
    h: float = 0.0
    """s, time gap of the rear-end constraint."""


@dataclass(frozen=True)
class Piece:
    """One arc with constant jerk: u(τ) = u0 + j·τ for τ = t − t_start in [0, duration]."""

    t_start: float
    """s, start of the arc (relative to control-zone entry)."""
    duration: float
    """s, length of the arc."""
    p0: float
    """m, position at the start."""
    v0: float
    """m/s, speed at the start."""
    u0: float
    """m/s², acceleration at the start."""
    jerk: float
    """m/s³, constant rate of change of u (the paper's a)."""
    kind: str
    """'unconstrained', 'v_max', 'v_min', 'u_max' or 'u_min'."""

    def end_state(self) -> tuple[float, float, float]:
        d = self.duration
        p = self.p0 + self.v0 * d + self.u0 * d * d / 2 + self.jerk * d**3 / 6
        v = self.v0 + self.u0 * d + self.jerk * d * d / 2
        return p, v, self.u0 + self.jerk * d

    def energy(self) -> float:
        d, u0, j = self.duration, self.u0, self.jerk
        return 0.5 * (u0 * u0 * d + u0 * j * d * d + j * j * d**3 / 3)


def unconstrained_coefficients(v0: float, v_m: float, D: float, T: float) -> tuple[float, float]:
    """(a, b) of u = a t + b from p(0)=0, v(0)=v0 to p(T)=D, v(T)=v_m."""
    a = 6 * (v0 + v_m) / T**2 - 12 * D / T**3
    b = 6 * D / T**2 - 2 * (2 * v0 + v_m) / T
    return a, b


def unconstrained_arc(
    v0: float, v_m: float, D: float, T: float, t0: float = 0.0, p0: float = 0.0
) -> Piece:
    """The single u = a t + b arc from (p0, v0) at t0 to (p0 + D, v_m) at t0 + T."""
    a, b = unconstrained_coefficients(v0, v_m, D, T)
    return Piece(t0, T, p0, v0, b, a, "unconstrained")


def check_bounds(pieces: Sequence[Piece], b: Bounds, tol: float = 1e-6) -> list[str]:
    """Speed and acceleration bounds, exactly: u is linear on each arc, v has one extremum."""
    bad: list[str] = []
    for pc in pieces:
        d = pc.duration
        us = [pc.u0, pc.u0 + pc.jerk * d]
        vs = [pc.v0, pc.v0 + pc.u0 * d + pc.jerk * d * d / 2]
        if abs(pc.jerk) > _EPS:
            ts = -pc.u0 / pc.jerk
            if 0 < ts < d:
                vs.append(pc.v0 + pc.u0 * ts + pc.jerk * ts * ts / 2)
        if max(us) > b.u_max + tol and "u_max" not in bad:
            bad.append("u_max")
        if min(us) < b.u_min - tol and "u_min" not in bad:
            bad.append("u_min")
        if max(vs) > b.v_max + tol and "v_max" not in bad:
            bad.append("v_max")
        if min(vs) < b.v_min - tol and "v_min" not in bad:
            bad.append("v_min")
    return bad


def speed_arc(
    v0: float, v_m: float, D: float, T: float, vc: float, kind: str
) -> list[Piece] | None:
    """Unconstrained → cruise at vc → unconstrained, u = 0 at both junctions.

    Arc 1 (t1): v from v0 to vc, ends with u = 0, covers t1(v0 + 2vc)/3. Arc 3 (t3): starts at
    vc with u = 0, ends at v_m, covers t3(2vc + v_m)/3. Minimizing 2d1²/(3t1) + 2d3²/(3t3) under
    t1·d1 + t3·d3 = 3(vc·T − D) gives t1 = c·√|d1|, t3 = c·√|d3|.
    """
    d1, d3 = vc - v0, vc - v_m
    K = 3 * (vc * T - D)
    denom = math.copysign(abs(d1) ** 1.5 + abs(d3) ** 1.5, d1 if abs(d1) > _EPS else d3)
    if abs(denom) < _EPS:
        return None
    c = K / denom
    if c < -_EPS:
        return None
    c = max(c, 0.0)
    t1, t3 = c * math.sqrt(abs(d1)), c * math.sqrt(abs(d3))
    if (t1 <= _EPS < abs(d1)) or (t3 <= _EPS < abs(d3)):
        return None  # a speed jump would be needed: no such arc
    t2 = T - t1 - t3
    if t2 < -1e-9:
        return None
    t2 = max(t2, 0.0)
    pieces: list[Piece] = []
    t, p = 0.0, 0.0
    if t1 > _EPS:
        b1 = 2 * d1 / t1
        pieces.append(Piece(0.0, t1, 0.0, v0, b1, -b1 / t1, "unconstrained"))
        t, p = t1, pieces[-1].end_state()[0]
    if t2 > _EPS:
        pieces.append(Piece(t, t2, p, vc, 0.0, 0.0, kind))
        t, p = t + t2, p + vc * t2
    if t3 > _EPS:
        a3 = 2 * (v_m - vc) / t3**2
        pieces.append(Piece(t, t3, p, vc, 0.0, a3, "unconstrained"))
    return pieces or None


def accel_arc(
    v0: float, v_m: float, D: float, T: float, uc: float, kind: str
) -> list[Piece] | None:
    """u = uc on [0, t1], then the unconstrained arc whose initial u equals uc (continuity)."""
    # Python floats: the bisection's scalar steps cost a fraction of numpy scalars' (same IEEE
    # arithmetic, same results).
    v0, v_m, D, T, uc = float(v0), float(v_m), float(D), float(T), float(uc)

    def residual(t1):  # type: ignore[no-untyped-def]  # float or array
        v1 = v0 + uc * t1
        p1 = v0 * t1 + uc * t1 * t1 / 2
        tau = T - t1
        return 6 * (D - p1) / tau**2 - 2 * (2 * v1 + v_m) / tau - uc

    grid = np.linspace(0.0, T * (1 - 1e-9), 200)
    vals = residual(grid)
    sign = np.sign(vals)
    change = np.nonzero(sign[1:] != sign[0])[0]
    if change.size == 0:
        return None
    a_, b_ = float(grid[change[0]]), float(grid[change[0] + 1])
    # The sign at a_ never changes (a_ only moves to points of that sign), and once the
    # midpoint is an end the bracket cannot shrink further: the same root, fewer evaluations.
    sign_a = _sign(residual(a_))
    for _ in range(80):
        mid = (a_ + b_) / 2
        if mid in (a_, b_):
            break
        if _sign(residual(mid)) == sign_a:
            a_ = mid
        else:
            b_ = mid
    t1 = (a_ + b_) / 2
    v1, p1 = v0 + uc * t1, v0 * t1 + uc * t1 * t1 / 2
    if v1 <= 0:
        return None
    first = Piece(0.0, t1, 0.0, v0, uc, 0.0, kind)
    return [first, unconstrained_arc(v1, v_m, D - p1, T - t1, t0=t1, p0=p1)]


def _sign(x: float) -> int:
    """np.sign of a finite float, as an int."""
    return (x > 0) - (x < 0)


def reverse_arcs(pieces: Sequence[Piece], D: float, T: float) -> list[Piece]:
    """Time reversal t → T − t, p → D − p: an initial u-arc becomes a terminal one."""
    out: list[Piece] = []
    for pc in reversed(pieces):
        p_e, v_e, u_e = pc.end_state()
        out.append(
            Piece(T - pc.t_start - pc.duration, pc.duration, D - p_e, v_e, -u_e, pc.jerk, pc.kind)
        )
    return out


def trapezoid_arcs(v0: float, v_m: float, D: float, T: float, b: Bounds) -> list[Piece] | None:
    """Feasible, not optimal: constant braking/acceleration at 90 % of the bounds to a cruise
    speed vc, then back to v_m. Used only when no pieced optimal solution exists."""
    dec, acc = -0.9 * b.u_min, 0.9 * b.u_max

    def legs(vc):  # type: ignore[no-untyped-def]  # float or array → (t1, t3, distance)
        t1 = np.abs(vc - v0) / np.where(vc > v0, acc, dec)
        t3 = np.abs(v_m - vc) / np.where(v_m > vc, acc, dec)
        cruise = T - t1 - t3
        dist = (v0 + vc) / 2 * t1 + (vc + v_m) / 2 * t3 + vc * cruise
        return t1, t3, np.where(cruise >= 0, dist, np.nan)

    grid = np.linspace(b.v_min, b.v_max, 60)
    f = legs(grid)[2] - D
    ok = np.isfinite(f[:-1]) & np.isfinite(f[1:]) & (f[:-1] * f[1:] <= 0)
    hits = np.nonzero(ok)[0]
    if hits.size == 0:
        return None
    lo, hi = float(grid[hits[0]]), float(grid[hits[0] + 1])
    f_lo = float(legs(lo)[2]) - D
    for _ in range(60):
        mid = (lo + hi) / 2
        f_mid = float(legs(mid)[2]) - D
        if f_lo * f_mid <= 0:
            hi = mid
        else:
            lo, f_lo = mid, f_mid
    vc = (lo + hi) / 2
    t1, t3, _ = (float(x) for x in legs(vc))
    out: list[Piece] = []
    t = p = 0.0
    if t1 > _EPS:
        rate = acc if vc > v0 else -dec
        out.append(Piece(0.0, t1, 0.0, v0, rate, 0.0, "u_max" if rate > 0 else "u_min"))
        t, p = t1, (v0 + vc) / 2 * t1
    cruise = T - t1 - t3
    if cruise > _EPS:
        out.append(Piece(t, cruise, p, vc, 0.0, 0.0, "trapezoid"))
        t, p = t + cruise, p + vc * cruise
    if t3 > _EPS:
        rate = acc if v_m > vc else -dec
        out.append(Piece(t, t3, p, vc, rate, 0.0, "u_max" if rate > 0 else "u_min"))
    return out or None
