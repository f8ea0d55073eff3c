"""An optional trace of the motion-capture → DRIVE path, for measuring end-to-end latency.

Off unless ``UDSSC_LATENCY_TRACE`` names a directory (a benchmark sets it; a car never does).
When on, the client notes each DRIVE frame that is the first to use a newly measured pose: the
frame's sequence number, the pose (m) and the monotonic time it was written. The world of a demo
writes the matching capture times and the times its Nanos received each DRIVE, so the latency is
joined from the three files afterwards (bench/bench_realtime.py). Rows are kept in memory and
written once, at close: nothing of this runs on the 50 Hz path while it is off.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

ENV = "UDSSC_LATENCY_TRACE"


class LatencyTrace:
    """Rows ``drive_seq, x (m), y (m), t_write (s, CLOCK_MONOTONIC)`` and ``t_packet`` (s, the
    runner clock's receive stamp of the packet that carried the pose), written at ``close``."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[tuple[int, float, float, float, float]] = []
        self._pose: tuple[float, float, float] | None = None

    @classmethod
    def from_env(cls, vehicle_id: int) -> LatencyTrace | None:
        """A trace to ``$UDSSC_LATENCY_TRACE/cav-ID.csv``, or None when the variable is unset."""
        d = os.environ.get(ENV)
        return cls(Path(d) / f"cav-{vehicle_id}.csv") if d else None

    def pose(self, x: float, y: float, t_packet: float) -> None:
        """A new measured pose (m) has arrived at ``t_packet``; the next DRIVE is the first to
        use it."""
        self._pose = (x, y, t_packet)

    def drive(self, seq: int) -> None:
        """The step's DRIVE frame, sequence number ``seq``, has just been written to the Nano."""
        if self._pose is None:
            return
        x, y, tp = self._pose
        self.rows.append((seq, x, y, time.monotonic(), tp))
        self._pose = None

    def close(self) -> None:
        """Write the rows (once)."""
        rows, self.rows = self.rows, []
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("w") as f:
            f.write("seq,x,y,t_write,t_packet\n")
            f.writelines(f"{s},{x:.6f},{y:.6f},{t:.6f},{p:.6f}\n" for s, x, y, t, p in rows)
