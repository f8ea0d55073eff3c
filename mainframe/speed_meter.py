"""Each car's speed as motion capture measures it (m/s), for ``ctl status`` and the desk: the
distance between two poses at least ``window_s`` apart over the time between them. Sans-IO and
vectorised: the core feeds it its latest poses once a tick."""

from __future__ import annotations

import numpy as np

FloatArray = np.ndarray


class SpeedMeter:
    """m/s per car from its poses (m) and their capture times (s)."""

    def __init__(self, n: int, window_s: float = 0.1, max_gap_s: float = 0.5) -> None:
        self.window_s = window_s
        """s, the shortest span a speed is measured over (noise: 0.3 mm in 0.1 s is 3 mm/s)"""
        self.max_gap_s = max_gap_s
        """s, a longer gap between poses starts the measurement afresh (occluded, moved)"""
        self._t = np.full(n, -np.inf)
        self._x = np.zeros(n)
        self._y = np.zeros(n)
        self._last = np.full(n, -np.inf)
        self.v = np.full(n, np.nan)
        """m/s, the latest measured speed (NaN: not measured yet)"""

    def update(self, px: FloatArray, py: FloatArray, pstamp: FloatArray) -> None:
        """The cars' latest poses and their capture times (−inf: never seen)."""
        new = np.flatnonzero(pstamp > self._last)
        if not new.size:
            return
        t = pstamp[new]
        self._last[new] = t
        span = t - self._t[new]  # inf when the car had no reference yet
        restart = new[~(span <= self.max_gap_s)]
        ok = (span <= self.max_gap_s) & (span >= self.window_s)
        due, span = new[ok], span[ok]
        if due.size:
            self.v[due] = np.hypot(px[due] - self._x[due], py[due] - self._y[due]) / span
        self.v[restart] = np.nan
        ref = np.concatenate([restart, due])
        self._t[ref] = pstamp[ref]
        self._x[ref] = px[ref]
        self._y[ref] = py[ref]

    def speed(self, i: int, now: float, max_age_s: float) -> float | None:
        """m/s of car ``i`` at ``now``; None when unmeasured or its last pose is older than
        ``max_age_s``."""
        v = float(self.v[i])
        if v != v or now - float(self._last[i]) > max_age_s:
            return None
        return v
