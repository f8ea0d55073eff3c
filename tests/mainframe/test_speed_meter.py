"""The speed motion capture measures for ``ctl status`` and the desk: distance over at least
the window between poses, restarted after a gap, None for a car unseen or stale."""

from __future__ import annotations

import numpy as np
import pytest

from mainframe.speed_meter import SpeedMeter


def test_speed_over_the_window_restart_after_a_gap_and_staleness() -> None:
    m = SpeedMeter(2, window_s=0.1, max_gap_s=0.5)
    px, py, stamp = np.zeros(2), np.zeros(2), np.full(2, -np.inf)
    assert m.speed(0, 0.0, 0.1) is None  # never seen
    for k in range(31):  # car 0 drives along x at 0.3 m/s, 100 Hz; car 1 stands
        t = 0.01 * k
        px[0], stamp[:] = 0.3 * t, t
        m.update(px, py, stamp)
        m.update(px, py, stamp)  # the same poses again: nothing new
    assert m.speed(0, 0.3, 0.1) == pytest.approx(0.3, rel=1e-6)
    assert m.speed(1, 0.3, 0.1) == 0.0
    assert m.speed(0, 0.5, 0.1) is None  # its last pose is 0.2 s old
    # After a 1 s gap (occluded, moved by hand) the measurement starts afresh.
    px[0], stamp[0] = 2.0, 1.3
    m.update(px, py, stamp)
    assert m.speed(0, 1.3, 0.1) is None
    px[0], stamp[0] = 2.0 + 0.05 * 0.12, 1.42
    m.update(px, py, stamp)
    assert m.speed(0, 1.42, 0.1) == pytest.approx(0.05, rel=1e-6)
