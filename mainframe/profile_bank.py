"""All CAVs' speed profiles as one flat table of quadratic pieces, evaluated for the whole fleet
in a few numpy calls per tick (a per-CAV ``SpeedProfile.s_at`` call would cost more than the 20 ms
tick at 2,000 CAVs).

Each piece is (t_start, s, v, a): s(t) = s + v·τ + a·τ²/2 with τ = t − t_start. The pieces
reproduce ``SpeedProfile`` exactly: rest at s0 before the first knot, the knot segments, then
either the held last speed or the braking arc of ``after="stop"`` and rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from cityspec.profiles import SpeedProfile

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_ROW_SHIFT = 40  # key = row << 40 | (t_us + 2**39): exact integer ordering of (row, time)
_T_OFFSET = 1 << 39  # µs; times within ±6.3 days of the start


def _start_us(t: float) -> int:
    """The first whole µs at or after a piece's start time: an integer-µs query q lies in the
    piece exactly when q ≥ this (the 1e-6 µs margin absorbs float noise of t·1e6)."""
    return math.ceil(t * 1e6 - 1e-6)


def _pieces(p: SpeedProfile) -> list[tuple[float, float, float, float]]:
    t, v = p.t.tolist(), p.v.tolist()
    s = p.s_at(p.t).tolist() if len(t) > 1 else [p.s0]
    # Rest before the first knot; its start time is only a sort key (v = a = 0).
    out = [(-float(_T_OFFSET) * 1e-6, p.s0, 0.0, 0.0)]
    for k in range(len(t) - 1):
        out.append((t[k], s[k], v[k], (v[k + 1] - v[k]) / (t[k + 1] - t[k])))
    t_end, s_end, v_end = t[-1], p.s_end, v[-1]
    if p.after == "hold" or v_end == 0.0:
        out.append((t_end, s_end, v_end, 0.0))
    else:
        t_stop = v_end / p.stop_decel
        out.append((t_end, s_end, v_end, -p.stop_decel))
        out.append((t_end + t_stop, s_end + 0.5 * v_end * t_stop, 0.0, 0.0))
    return out


class ProfileBank:
    """Profiles of rows 0..N−1 (one per CAV, in the core's order), evaluated together."""

    def __init__(self, profiles: Sequence[SpeedProfile]) -> None:
        keys, ts, ss, vs, as_ = [], [], [], [], []
        for row, p in enumerate(profiles):
            for t0, s0, v0, a0 in _pieces(p):
                keys.append((row << _ROW_SHIFT) | (_start_us(t0) + _T_OFFSET))
                ts.append(t0)
                ss.append(s0)
                vs.append(v0)
                as_.append(a0)
        self.n = len(profiles)
        self._keys = np.array(keys, dtype=np.int64)
        self._t = np.array(ts)
        self._s = np.array(ss)
        self._v = np.array(vs)
        self._a = np.array(as_)
        self._row_keys = (np.arange(self.n, dtype=np.int64) << _ROW_SHIFT) + _T_OFFSET
        self.s0 = np.array([p.s0 for p in profiles])
        """m, each row's start position"""
        self.t_last = np.array([float(p.t[-1]) for p in profiles])
        """s, each row's last knot"""
        # Time after which the row rests for good (∞ when it holds a non-zero speed).
        self.t_rest = np.array(
            [
                (float(p.t[-1]) + float(p.v[-1]) / p.stop_decel if p.after == "stop" else np.inf)
                if p.v[-1] > 0.0
                else float(p.t[-1])
                for p in profiles
            ]
        )

    def eval(self, t_us: IntArray, rows: IntArray | None = None) -> tuple[FloatArray, FloatArray]:
        """m and m/s: s and v at experiment times ``t_us`` (µs, shape (k,)) for every row
        (or the given ``rows``): arrays of shape (rows, k)."""
        base = self._row_keys if rows is None else self._row_keys[rows]
        q = base[:, None] + t_us[None, :]
        idx = self._keys.searchsorted(q, side="right") - 1
        tau = t_us[None, :] * 1e-6 - self._t[idx]
        a = self._a[idx]
        v = self._v[idx] + a * tau
        s = self._s[idx] + (self._v[idx] + 0.5 * a * tau) * tau
        return s, v

    def eval_rows(
        self, t_us: IntArray, rows: IntArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """m and m/s: s and v of every row (or the given ``rows``) at its own times ``t_us``
        (µs, shape (rows, k))."""
        base = self._row_keys if rows is None else self._row_keys[rows]
        q = base[:, None] + t_us
        idx = self._keys.searchsorted(q, side="right") - 1
        tau = t_us * 1e-6 - self._t[idx]
        a = self._a[idx]
        v = self._v[idx] + a * tau
        s = self._s[idx] + (self._v[idx] + 0.5 * a * tau) * tau
        return s, v


class HorizonSampler:
    """The bank sampled on every tick's horizon grid t + k·period, reusing earlier ticks.

    With 20 ms ticks and 50 ms samples, the grid of the tick 100 ms ago (lcm of the two) shares
    all but its first two sample times with this tick's grid, so each tick evaluates only the 2
    new columns instead of 41. s(t) is a pure function of the integer time, so reused values
    are bit-identical to a fresh evaluation (the tests check it); any other tick time (a skipped
    tick, a new start, another cadence) falls back to a full evaluation.
    """

    def __init__(self, bank: ProfileBank, n_samples: int, period_us: int, tick_us: int) -> None:
        self.bank = bank
        self.n = n_samples
        self.grid = np.arange(n_samples, dtype=np.int64) * period_us
        lcm = period_us * tick_us // math.gcd(period_us, tick_us)
        self.lag_us = lcm
        self.shift = lcm // period_us
        self._cache: dict[int, tuple[FloatArray, FloatArray]] = {}
        self._keep = max(1, lcm // tick_us)
        self.reused = 0
        self.full = 0

    def at(self, t_us: int) -> tuple[FloatArray, FloatArray]:
        """m and m/s of shape (rows, n_samples) at t_us + k·period."""
        prev = self._cache.get(t_us - self.lag_us)
        if prev is not None and self.shift < self.n:
            k = self.n - self.shift
            s_new, v_new = self.bank.eval(t_us + self.grid[k:])
            s = np.concatenate((prev[0][:, self.shift :], s_new), axis=1)
            v = np.concatenate((prev[1][:, self.shift :], v_new), axis=1)
            self.reused += 1
        else:
            s, v = self.bank.eval(t_us + self.grid)
            self.full += 1
        self._cache[t_us] = (s, v)
        while len(self._cache) > self._keep:
            del self._cache[next(iter(self._cache))]  # oldest insertion first
        return s, v
