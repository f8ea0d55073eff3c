"""The inverse of every car's plan, s → the first plan time it reaches s, for the fleet
supervisor: tabulated once every 50 ms, then one searchsorted per query for the whole fleet."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
PlanEval = Callable[[IntArray, IntArray | None], tuple[FloatArray, FloatArray]]
"""(µs times of shape (rows, k), the rows or None for all) → planned (s m, v m/s), (rows, k)"""

_STEP_S = 0.05  # s between tabulated plan times


class PlanInverse:
    """Plan times (s) at which each row first reaches given route positions (m, unwrapped)."""

    def __init__(self, plan: PlanEval, n: int, plan_t_last: float) -> None:
        t_tab = np.arange(0.0, plan_t_last + 2.0, _STEP_S)
        s_tab, v_tab = plan(
            np.broadcast_to(np.rint(t_tab * 1e6).astype(np.int64), (n, t_tab.size)), None
        )
        self._t = t_tab
        self._s = np.maximum.accumulate(s_tab, axis=1)
        self._v_end = v_tab[:, -1]
        # All rows in one increasing table: row r's positions shifted by r × span.
        self._span = float(np.max(self._s[:, -1] - self._s[:, 0])) + 1e3
        self._flat = (self._s + np.arange(n)[:, None] * self._span).ravel()
        self._s_flat = self._s.ravel()
        self._first = self._s[:, 0].copy()
        self._last = self._s[:, -1].copy()

    def time_at(self, rows: IntArray, s: FloatArray) -> FloatArray:
        """s, the first plan time at which each row reaches ``s`` (m, unwrapped); beyond the
        table at the plan's last speed (inf when it ends at rest)."""
        t = self._t
        m = t.size
        base = rows * m
        q = s + rows * self._span
        j = self._flat.searchsorted(q, side="left") - base
        np.maximum(j, 1, out=j)
        np.minimum(j, m - 1, out=j)
        at = base + j
        s_a, s_b = self._s_flat[at - 1], self._s_flat[at]
        frac = (s - s_a) / np.maximum(s_b - s_a, 1e-12)
        np.maximum(frac, 0.0, out=frac)
        np.minimum(frac, 1.0, out=frac)
        t_a = t[j - 1]
        out = t_a + frac * (t[j] - t_a)
        last = self._last[rows]
        beyond = s > last
        if beyond.any():
            v = self._v_end[rows]
            extra = np.where(v > 1e-9, (s - last) / np.maximum(v, 1e-9), math.inf)
            out = np.where(beyond, t[-1] + extra, out)
        return np.where(s <= self._first[rows], 0.0, out)
