"""What the car reports: CSV log rows (20 Hz), state-change records, and the mapping of the
failsafe state onto the status packet's mode and error code."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from cav_client import failsafe as fs
from cav_client.failsafe import State
from cityspec.wire import ErrorCode, Mode


class LogRow(NamedTuple):
    """One row of the per-run CSV log (a NamedTuple: 20 per second, formatted as a tuple)."""

    t: float
    """s, experiment time on the car's clock (0 before the start)"""
    s_des: float
    """m, desired route position (not wrapped)"""
    x_des: float
    """m, desired x on the route"""
    y_des: float
    """m, desired y on the route"""
    v_des: float
    """m/s, desired speed"""
    x: float
    """m, estimated x (measured pose carried to now)"""
    y: float
    """m, estimated y"""
    theta: float
    """rad, estimated heading"""
    v: float
    """m/s, measured wheel speed (encoder)"""
    s: float
    """m, projected route position (wrapped)"""
    lateral: float
    """m, lateral error, + left of the path"""
    heading: float
    """rad, heading error θ − path heading"""
    along: float
    """m, along-path error s_des − s, + behind"""
    steer_cmd: float
    """rad, steering command sent (trim included)"""
    v_cmd: float
    """m/s, wheel-speed command sent"""
    flags: int
    """bits, DRIVE flags sent (1 ENABLE, 2 BRAKE, 4 CLEAR_FAULTS)"""
    soc: int
    """%, state of charge from the Nano (−1 before telemetry)"""
    battery_mv: int
    """mV, battery voltage from the Nano"""
    faults: int
    """bits, the Nano's fault flags"""
    mode: str
    """the failsafe state"""
    mf_mode: str
    """the mainframe's ordered mode"""
    pose_age: float
    """s, age of the last measured pose (inf before the first)"""


LOG_HEADER: tuple[str, ...] = LogRow._fields
_FORMATS = {
    "t": "{:.3f}",
    "flags": "{:d}",
    "soc": "{:d}",
    "battery_mv": "{:d}",
    "faults": "{:d}",
    "mode": "{}",
    "mf_mode": "{}",
    "pose_age": "{:.3f}",
}
_ROW_FORMAT = ",".join(_FORMATS.get(n, "{:.5f}") for n in LOG_HEADER) + "\n"


def format_row(row: LogRow) -> str:
    """The CSV line of ``row`` (with its newline)."""
    return _ROW_FORMAT.format(*row)  # a NamedTuple: its fields in LOG_HEADER order


@dataclass(frozen=True)
class StateChange:
    """One failsafe state change, logged and reported."""

    t: float
    """s, experiment time on the car's clock"""
    old: str
    """previous state"""
    new: str
    """new state"""
    why: str
    """the transition-table row's reason"""
    conditions: str
    """the condition bits set at the change"""


_CAUSES = (
    (fs.LINK_LOST, ErrorCode.SERIAL_LOST),
    (fs.NANO_FAULT, ErrorCode.NANO_FAULT),
    (fs.LOW_BATTERY, ErrorCode.LOW_BATTERY),
    (fs.HORIZON_EMPTY, ErrorCode.HORIZON_EXHAUSTED),
    (fs.POSE_STALE, ErrorCode.POSE_STALE),
    (fs.MAINFRAME_STOP, ErrorCode.MAINFRAME_STOP),
)


def error_code(cond: int, new: State) -> ErrorCode | None:
    """The status error code for entering ``new`` under ``cond``; None keeps the previous one."""
    if new is State.BUFFER:
        return ErrorCode.LINK_TIMEOUT
    if new is State.FAULT:
        for bit, code in _CAUSES[:3]:
            if cond & bit:
                return code
    if new is State.STOPPING:
        for bit, code in _CAUSES[3:]:
            if cond & bit:
                return code
    return None


def status_mode(state: State, mf_mode: Mode, error: ErrorCode) -> Mode:
    """The mode the status packet reports for the failsafe ``state``."""
    if state is State.TRACK or state is State.BUFFER:
        return Mode.RUN
    if state is State.FAULT:
        return Mode.FAULT
    if state is State.IDLE:
        return mf_mode if mf_mode in (Mode.IDLE, Mode.ARMED) else Mode.IDLE
    # STOPPING and HALT: the mainframe's own stop or hold, else a failsafe stop.
    if error is ErrorCode.MAINFRAME_STOP:
        return Mode.HOLD if mf_mode is Mode.HOLD else Mode.STOP
    return Mode.FAULT
