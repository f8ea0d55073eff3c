"""Horizons the fleet supervisor writes itself, for cars whose plan would break its rule: from
each car's command, the plan's speed where the rule allows, accelerating at ``accel``, braking at
no more than ``emergency_brake``, always able to stop behind the car ahead's own stop and
before any stop line."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from mainframe.fleet_rules import SupervisorRules

FloatArray = npt.NDArray[np.float64]

_FEW = 8  # rows up to which Python floats beat numpy's per-call cost


def integrate(
    s0: FloatArray,
    v0: FloatArray,
    target: FloatArray,
    lead: FloatArray,
    v_lead: FloatArray,
    stop: FloatArray,
    rules: SupervisorRules,
    dt: float,
) -> tuple[FloatArray, FloatArray]:
    """s (m) and v (m/s), (rows, k), from commands ``s0``, ``v0`` (rows,): ``target`` the
    speed wanted (m/s), ``lead`` and ``v_lead`` the car ahead's predicted position and speed
    (inf / 0 when none), ``stop`` the stop line at each sample (m, inf when none); all
    (rows, k)."""
    r = rules
    m, k_n = target.shape
    two_b = 2 * r.brake
    lead_g = lead - r.gamma
    # Where the car must be able to stop by: behind the car ahead's own stop, or a line.
    room_all = np.minimum(lead_g + v_lead**2 / two_b, stop)
    # A negative target ends in the same speed as 0: the floor below is max(v − down, 0).
    tgt = np.maximum(target, 0.0)
    v_0 = np.maximum(v0, 0.0)
    if m <= _FEW:
        return _integrate_few(s0, v_0, tgt, lead_g, room_all, r, dt)
    # Time-major, so each step works on contiguous rows. Per step the speeds it can still stop
    # from in the room left and the time gap's speed are worked out side by side in one flat
    # row (one call each: subtract, floor at 0, scale), then the least of them, the target and
    # one step of acceleration, and no less than one step of braking.
    s = np.empty((k_n, m))
    v = np.empty((k_n, m))
    s[0] = s0
    v[0] = v_0
    lims = np.empty((k_n, 2 * m))
    lims[:, :m] = room_all.T
    lims[:, m:] = lead_g.T
    tg = np.ascontiguousarray(tgt.T)
    scale = np.repeat(np.array([two_b, 1.0 / r.h]), m)
    # The constants as arrays: a Python float operand costs numpy a conversion on every call,
    # and these calls are the stepping's whole cost.
    dt_a, zero = np.full(m, dt), np.zeros(2 * m)
    up, down, half = (
        np.full(m, r.accel * dt),
        np.full(m, r.emergency_brake * dt),
        np.full(m, 0.5 * dt),
    )
    s_pred2 = np.empty(2 * m)
    s_pred, s_pred_hi = s_pred2[:m], s_pred2[m:]
    acc, floor, tmp = np.empty(m), np.empty(m), np.empty(m)
    add, sub, mul, lo, hi = np.add, np.subtract, np.multiply, np.minimum, np.maximum
    steps = (v[:-1], v[1:], s[:-1], s[1:], lims[1:], lims[1:, :m], lims[1:, m:], tg[1:])
    for vk, vn, sk, sn, lim, stop_v, gap_v, tg_n in zip(*steps, strict=True):
        mul(vk, dt_a, s_pred)
        add(s_pred, sk, s_pred)
        s_pred_hi[...] = s_pred
        sub(lim, s_pred2, lim)
        hi(lim, zero, out=lim)
        mul(lim, scale, lim)
        np.sqrt(stop_v, stop_v)
        lo(stop_v, gap_v, out=vn)
        add(vk, up, acc)
        lo(acc, tg_n, out=acc)
        lo(vn, acc, out=vn)
        sub(vk, down, floor)
        hi(vn, floor, out=vn)
        add(vk, vn, tmp)
        mul(tmp, half, tmp)
        add(sk, tmp, sn)
    return s.T, v.T


def _integrate_few(
    s0: FloatArray,
    v0: FloatArray,
    tgt: FloatArray,
    lead_g: FloatArray,
    room_all: FloatArray,
    r: SupervisorRules,
    dt: float,
) -> tuple[FloatArray, FloatArray]:
    """The same steps on Python floats (the same IEEE arithmetic), for a few rows."""
    two_b = 2 * r.brake
    inv_h = 1.0 / r.h
    up = r.accel * dt
    down = r.emergency_brake * dt
    half = 0.5 * dt
    s_rows, v_rows = [], []
    for s_k, v_k, tg, lg, ra in zip(
        s0.tolist(), v0.tolist(), tgt.tolist(), lead_g.tolist(), room_all.tolist(), strict=True
    ):
        s_r, v_r = [s_k], [v_k]
        for k in range(1, len(tg)):
            s_pred = s_k + v_k * dt
            vn = min(
                math.sqrt(max(ra[k] - s_pred, 0.0) * two_b),
                max(lg[k] - s_pred, 0.0) * inv_h,
                tg[k],
                v_k + up,
            )
            vn = max(vn, v_k - down)
            s_k = s_k + (v_k + vn) * half
            v_k = vn
            s_r.append(s_k)
            v_r.append(v_k)
        s_rows.append(s_r)
        v_rows.append(v_r)
    k_n = tgt.shape[1]
    return np.array(s_rows).reshape(-1, k_n), np.array(v_rows).reshape(-1, k_n)
