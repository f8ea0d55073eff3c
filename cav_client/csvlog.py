"""The per-run CSV logs: 20 Hz tracking rows and the state changes, flushed at least once a
second so a kill loses at most one second. Rows are kept as records and formatted at each flush,
all together: one formatting pass every half second costs a Pi less than ten cold ones."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TextIO

from cav_client.report import LOG_HEADER, LogRow, StateChange, format_row

FLUSH_PERIOD = 0.5
"""s, the longest a written row waits in the buffer"""
EVENT_HEADER = "t,old,new,why,conditions\n"


class RunLog:
    """``<dir>/cav-<id>-<UTC time>.csv`` (rows) and ``...-events.csv`` (state changes)."""

    def __init__(self, directory: Path, vehicle_id: int, stamp: str | None = None) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        stamp = stamp or time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        base = directory / f"cav-{vehicle_id}-{stamp}"
        n = 1
        while base.with_suffix(".csv").exists():  # two runs in one second
            n += 1
            base = directory / f"cav-{vehicle_id}-{stamp}-{n}"
        self.path = base.with_suffix(".csv")
        """the tracking log"""
        self.events_path = Path(f"{base}-events.csv")
        """the state-change log"""
        self._rows: TextIO | None = self.path.open("w", buffering=65536)
        self._events: TextIO | None = self.events_path.open("w", buffering=8192)
        self._pending: list[LogRow] = []  # rows not yet formatted (at most FLUSH_PERIOD)
        self._rows.write(",".join(LOG_HEADER) + "\n")
        self._events.write(EVENT_HEADER)
        self._last_flush = time.monotonic()
        self.flush()

    @property
    def closed(self) -> bool:
        """True after ``close``."""
        return self._rows is None

    def row(self, row: LogRow, now: float) -> None:
        """Append a tracking row; flushes when the last flush is FLUSH_PERIOD old."""
        if self._rows is None:
            return
        self._pending.append(row)
        if now - self._last_flush >= FLUSH_PERIOD:
            self.flush(now)

    def event(self, change: StateChange) -> None:
        """Append a state change and flush it at once (they are rare and matter)."""
        if self._events is None:
            return
        self._events.write(
            f"{change.t:.3f},{change.old},{change.new},{change.why},{change.conditions}\n"
        )
        self._events.flush()

    def flush(self, now: float | None = None) -> None:
        """Push both files to the OS."""
        if self._pending:
            rows, self._pending = self._pending, []
            if self._rows is not None:
                self._rows.writelines(map(format_row, rows))
        for fh in (self._rows, self._events):
            if fh is not None:
                fh.flush()
        self._last_flush = time.monotonic() if now is None else now

    def close(self) -> None:
        """Flush and close both files."""
        self.flush()
        for fh in (self._rows, self._events):
            if fh is not None:
                fh.close()
        self._rows = self._events = None
