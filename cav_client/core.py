"""The sans-IO control core of one car: packets, telemetry and ``now`` in; serial bytes, status
packets, log rows and state changes out. No sockets, no clocks: the runner (or a simulation)
owns both and calls ``packet``, ``serial_in``, ``link_up``/``link_down`` and ``step``."""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

from arduino_proto import NANO_TO_PI, Ack, Drive, DriveFlags, Fault, FrameDecoder, Hello, Message
from arduino_proto import Telemetry as NanoTelemetry
from arduino_proto import Version as NanoVersion
from arduino_proto.codec import encode_frame, encode_payload_frame
from cav_client import failsafe as fs
from cav_client.estimator import PoseEstimator
from cav_client.failsafe import (
    AT_REST,
    CAR_FAULTS,
    HORIZON_EMPTY,
    LINK_LOST,
    LOW_BATTERY,
    MAINFRAME_STOP,
    NANO_FAULT,
    NEXT,
    NO_RUN,
    PACKET_LATE,
    POSE_STALE,
    RUN_READY,
    State,
)
from cav_client.lateral import SteeringLimiter, stanley
from cav_client.longitudinal import SpeedController, ramp_down
from cav_client.nano_link import FAULT_PHASES, NanoLink
from cav_client.nano_settings import build_configure
from cav_client.params import CarParams
from cav_client.report import LogRow, StateChange, error_code, status_mode
from cav_client.tracker import RouteTracker
from cav_client.trajectory import Horizon
from cityspec.track import Route
from cityspec.wire import (
    MAX_ABS,
    MAX_ABS_S,
    MAX_T_US,
    REASON_WORDS,
    U32,
    ErrorCode,
    Mode,
    MsgType,
    PacketReceiver,
    Reason,
    Status,
    Trajectory,
    encode_status,
)
from cityspec.wire_auth import KeyRing
from cityspec.wire_info import CALIBRATED, NANO_SEEN, CarInfo, encode_car_info
from cityspec.wire_session import new_session

NANO_FAULTS = int(Fault.CMD_TIMEOUT | Fault.ENCODER_STALL | Fault.WDT_RESET | Fault.BROWNOUT_RESET)
"""Nano fault bits that stop the car (a low battery is judged from the voltage instead)"""
STATUS_PERIOD = 0.1
"""s, status packets to the mainframe at 10 Hz"""
INFO_PERIOD = 1.0
"""s, CAR_INFO packets to the mainframe at 1 Hz"""
LOG_PERIOD = 0.05
"""s, CSV log rows at 20 Hz"""
_RAD_TO_DDEG = 1800.0 / math.pi
_FLAG_RUN = int(DriveFlags.ENABLE)
_FLAG_BRAKE = int(DriveFlags.BRAKE)
_FLAG_CLEAR = int(DriveFlags.BRAKE | DriveFlags.CLEAR_FAULTS)
_NO_RUN_MODES = (Mode.IDLE, Mode.ARMED)
# Enum members as plain globals: a class-attribute lookup of an Enum member costs ~0.2 µs here.
_RUN = Mode.RUN
_IDLE, _TRACK, _BUFFER = State.IDLE, State.TRACK, State.BUFFER
_STOPPING, _FAULT = State.STOPPING, State.FAULT
_NOT_READY = POSE_STALE | PACKET_LATE | CAR_FAULTS
_DRIVE_TYPE = Drive.TYPE
_DRIVE_PAYLOAD = struct.Struct(Drive.FORMAT)
# member → name (two tables: State and Mode are IntEnums with equal values); Enum.name is a
# property, slow on the 20 Hz log path
_STATE_NAMES = {s: s.name for s in State}
_NOT_DRIVING = (
    (LINK_LOST, "no telemetry from the Nano"),
    (NANO_FAULT, "the Nano reports a fault (watchdog, reset or encoder stall)"),
    (LOW_BATTERY, "the battery is low"),
    (NO_RUN, "the mainframe is not running an experiment"),
    (MAINFRAME_STOP, "the mainframe ordered a stop or hold"),
    (POSE_STALE, "no fresh pose from motion capture"),
    (PACKET_LATE, "no packets from the mainframe"),
    (HORIZON_EMPTY, "the trajectory horizon ran out"),
)
_MODE_NAMES = {m: m.name for m in Mode}


def _clamp(x: float, lim: float) -> float:
    """x limited to ±lim; NaN stays NaN (the encoder refuses it: the packet is not sent)."""
    return lim if x > lim else (-lim if x < -lim else x)


class StepOutput(NamedTuple):
    """What one control step produced (an immutable record; a NamedTuple because it is built
    50 times a second on a Pi and a frozen dataclass costs several times more to construct)."""

    serial: bytes
    """the DRIVE frame to write to the Nano (always one per step)"""
    status: bytes | None
    """a status packet for the mainframe (10 Hz), else None"""
    log: LogRow | None
    """a CSV log row (20 Hz), else None"""
    changes: tuple[StateChange, ...]
    """failsafe state changes this step (usually none)"""
    reason: StateChange | None = None
    """a change of the reason the car is not driving (old = new = the state), else None"""


# tuple.__new__ with the fields in order: the NamedTuple's generated __new__ without its
# argument parsing (the same object), once per step.
_new_output = tuple.__new__
_new_row = tuple.__new__


class CavCore:
    """One car's tracking loop. Every method takes ``now`` (s, the car's monotonic clock)."""

    def __init__(
        self,
        vehicle_id: int,
        route: Route,
        params: CarParams | None = None,
        keys: KeyRing | None = None,
        session: int | None = None,
    ) -> None:
        self.vehicle_id = vehicle_id
        self.route = route
        self.params = p = params if params is not None else CarParams()
        self._fsl = p.failsafe
        self._gains, self._geo = p.gains, p.geometry
        self._trim = p.geometry.trim
        self._wheelbase = p.geometry.wheelbase
        self._l_r = p.geometry.ref_from_rear
        # Sessions (and the replay window) only with a key: unsigned packets prove nothing.
        self.receiver = PacketReceiver(
            keys,
            accept_types=(MsgType.TRAJECTORY,),
            vehicles={vehicle_id},
            session=session if session is not None else (new_session() if keys else None),
            learn=True,
        )
        self.decoder = FrameDecoder(accept=NANO_TO_PI)
        self.estimator = PoseEstimator(p.geometry.wheelbase, p.geometry.ref_from_rear)
        self.horizon = Horizon()
        self.speed = SpeedController(p.gains)
        self.steer = SteeringLimiter(p.geometry)
        self.tracker = RouteTracker(route)
        # Per-step constants, read once here rather than through attribute chains 50 times a
        # second on the Pi (params and routes are immutable).
        self._closed, self._length = route.closed, route.length
        self._half = 0.5 * route.length
        fsl = p.failsafe
        self._tel_timeout, self._pose_stale = fsl.telemetry_timeout_s, fsl.pose_stale_s
        self._packet_timeout, self._stopped = fsl.packet_timeout_s, fsl.stopped_speed
        self._along_max, self._recover = fsl.recover_along_max, fsl.recover_s - 1e-9
        self._low_v, self._low_v_clear = (
            fsl.low_battery_v,
            fsl.low_battery_v + fsl.battery_hysteresis_v,
        )
        self.state = State.IDLE
        self.error = ErrorCode.NONE
        self.conditions = 0
        """the failsafe condition bits of the last step"""
        # mainframe side
        self.mf_mode = Mode.IDLE
        self.epoch: int | None = None
        self.t0 = 0.0
        """s, car-clock time of experiment t = 0 (valid once ``epoch`` is set)"""
        self.last_packet = -math.inf
        self.last_rx_seq = 0
        self.route_mismatch = 0
        self.reason = Reason.IDLE
        """why the car is not driving (reported in status, logged when it changes)"""
        self.serial_missing = False
        """set by the runner: the serial device does not exist (not just silent)"""
        self.serial_port = ""
        """the serial port's URL, for the event log"""
        self.tx_unrepresentable = 0
        """count, status packets not sent because a value could not go on the wire"""
        self._reject_at = -math.inf
        self._reject_why = ""
        # Nano side
        self.link_open = False
        self.last_telemetry = -math.inf
        self.telemetry: NanoTelemetry | None = None
        self.version: NanoVersion | None = None
        self._link_since = -math.inf
        self._tx_seq = 0
        self._battery_low = False
        geo = p.geometry
        self.nano_link = NanoLink(
            build_configure(p.nano, geo.max_steer_deg, geo.trim_deg, fsl.low_battery_v),
            self._framed,
        )
        """the HELLO/CONFIGURE handshake; the car drives only while it is ready"""
        self._nano_ready = False
        self._pending = b""  # handshake frames to send before the next DRIVE
        self.link_events: list[StateChange] = []
        """the handshake's phase changes (old = new = the failsafe state, why = in words), for
        the runner to log; it clears the list"""
        # m/s per reported mm/s, and back: the calibrated wheel-speed scale
        self._mm_to_v = 1e-3 * geo.speed_scale
        self._v_to_mm = 1000.0 / geo.speed_scale
        # loop bookkeeping
        self.overruns = 0
        """count, loop deadlines missed (set by the runner, reported in status)"""
        self._last_step: float | None = None
        self._ready_since: float | None = None
        self._ramp = 0.0
        self._cmd_v = 0.0
        self._cmd_steer = 0.0
        self._flags = _FLAG_BRAKE
        self._proj_s = 0.0
        self._lateral = self._heading = self._along = 0.0
        self._v_meas = 0.0
        self._des_s = self._des_v = 0.0
        self._next_status = -math.inf
        self._next_info = -math.inf
        self._info_seq = 0
        self._next_log = -math.inf
        self._status_seq = 0

    # -- inputs --------------------------------------------------------------------------------

    def packet(self, data: bytes, now: float) -> None:
        """A datagram from the mainframe; bad ones are counted in ``receiver.rejected``."""
        rx = self.receiver
        msg = rx.feed(data, now)
        if type(msg) is not Trajectory:  # the receiver only takes trajectories (or None)
            self._reject_at, self._reject_why = now, rx.last_reject
            return
        if msg.route != self.route.id:
            self.route_mismatch += 1
            self.error = ErrorCode.ROUTE_MISMATCH
            return
        self.last_packet = now
        self.last_rx_seq = msg.seq
        self.mf_mode = msg.mode
        t_exp = msg.t_us * 1e-6
        if msg.mode is _RUN:
            horizon = self.horizon
            if msg.epoch != self.epoch:
                # The start message: the temporal baseline, once per experiment.
                self.epoch = msg.epoch
                self.t0 = now - t_exp
                horizon.clear()
            horizon.offer(t_exp, msg.period_us * 1e-6, msg.s, msg.horizon_ds, msg.horizon_v)
        if msg.pose_valid:
            self.estimator.measured(msg.x, msg.y, msg.theta, now - msg.pose_age_us * 1e-6)

    def serial_in(self, data: bytes, now: float) -> None:
        """Bytes read from the Nano."""
        link = self.nano_link
        for frame in self.decoder.feed(data):
            msg = frame.msg
            if isinstance(msg, NanoTelemetry):
                self.telemetry = msg
                self.last_telemetry = now
                if msg.status & 2 or not self._nano_ready:  # 2: CONFIGURED
                    continue
            elif isinstance(msg, NanoVersion):
                self.version = msg
            elif not isinstance(msg, Ack):
                continue
            self._pending += link.on_message(msg, now)
            self._nano_ready = link.ready
            if link.events:
                self._drain_link()
        tel = self.telemetry
        if tel is not None:
            volts = tel.battery_mv * 1e-3
            if volts < self._low_v:
                self._battery_low = True
            elif volts >= self._low_v_clear:
                self._battery_low = False

    def link_up(self, now: float) -> bytes:
        """The serial port (re)opened: returns the HELLO frame to write first."""
        self.link_open = True
        self._link_since = now
        self.decoder.reset()
        self._pending = b""
        self._nano_ready = False
        out = self.nano_link.start(now)
        self._drain_link()
        return out

    def link_down(self, now: float) -> None:
        """The serial port closed or vanished."""
        self.link_open = False
        self.decoder.reset()
        self._pending = b""
        self._nano_ready = False
        self.nano_link.stop(now)
        self._drain_link()

    # -- the control step -------------------------------------------------------------------

    @property
    def lateral(self) -> float:
        """m, the last lateral error (+ left of the path)"""
        return self._lateral

    @property
    def heading_error(self) -> float:
        """rad, the last heading error (θ − path heading)"""
        return self._heading

    @property
    def along(self) -> float:
        """m, the last along-path error (s_des − s, + behind)"""
        return self._along

    @property
    def last_seq(self) -> int:
        """the sequence number of the last frame built: after ``step``, its DRIVE's (the last
        frame of its output; handshake frames go before it)"""
        return (self._tx_seq - 1) & 0xFFFF

    def experiment_time(self, now: float) -> float:
        """s, experiment time on the car's clock (0 before the first start)."""
        return now - self.t0 if self.epoch is not None else 0.0

    def step(self, now: float) -> StepOutput:
        """One 50 Hz control step at ``now``."""
        # The Pi's hot path (a Pi 3B is ~10× slower than a PC): constants are read from self
        # once, small helpers are inlined where it measurably pays (bench/bench_cav.py).
        last = self._last_step
        if last is None:
            dt = 0.02
        else:
            dt = now - last
            dt = 0.0 if dt < 0.0 else (0.1 if dt > 0.1 else dt)
        self._last_step = now
        tel = self.telemetry
        if tel is not None:
            v_meas = tel.wheel_speed_mm_s * self._mm_to_v
            steer_now = tel.servo_ddeg / _RAD_TO_DDEG - self._trim
        else:
            v_meas = steer_now = 0.0
        self._v_meas = v_meas
        est = self.estimator
        est.advance(now, v_meas, steer_now)
        des = self.horizon.sample(now - self.t0) if self.epoch is not None else None
        if est.valid:
            s, lat, hdg, kappa = self.tracker.update(est.x, est.y, est.theta)
            self._proj_s, self._lateral, self._heading = s, lat, hdg
            if des is not None:
                along = des.s - s
                if self._closed:  # route.delta(route.wrap(des.s), s), inline
                    total = self._length
                    w = math.fmod(des.s, total)
                    if w < 0.0:
                        w += total
                    if w >= total:
                        w = 0.0
                    half = self._half
                    along = math.fmod(w - s + half, total)
                    if along <= 0.0:
                        along += total
                    along -= half
                self._along = along
        else:
            kappa = 0.0
        if des is not None:
            self._des_s, self._des_v = des.s, des.v

        cond = self._conditions(now, des is not None, v_meas)
        self.conditions = cond
        changes: tuple[StateChange, ...] = ()
        new, row = NEXT[self.state][cond]  # fs.step, without the call: cond has table bits only
        if row is not None and new is not self.state:
            changes = (self._enter(new, row.why, cond, now),)
        if not self._nano_ready:
            link = self.nano_link
            self._pending += link.poll(now)
            if link.events:
                self._drain_link()

        # Outputs by state.
        state = self.state
        if state is _TRACK or state is _BUFFER:
            if now - est.t_meas < 0.1:
                yaw = est.yaw_rate
            else:
                yaw = v_meas * math.tan(steer_now) / self._wheelbase  # the model's yaw rate
            delta = stanley(
                self._lateral, self._heading, kappa, v_meas, yaw, self._gains, self._geo
            )
            steer = self.steer.limit(delta, dt)
            if des is not None:
                # The path speed is the reference point's; the rear wheel runs slower by cos β.
                lk = self._l_r * kappa
                cos_b = math.sqrt(1.0 - lk * lk) if lk * lk < 1.0 else 0.0
                v_cmd = self.speed.step(self._along, des.v * cos_b, des.a * cos_b, v_meas, dt)
            else:
                v_cmd = self._cmd_v
            self._ramp = v_cmd
            flags = _FLAG_RUN
        elif state is _STOPPING or (state is _FAULT and self._ramp_in_fault()):
            self._ramp = v_cmd = ramp_down(self._ramp, self._fsl.brake_decel, dt)
            if est.valid:
                model_yaw = v_meas * math.tan(steer_now) / self._wheelbase
                delta = stanley(
                    self._lateral, self._heading, kappa, v_meas, model_yaw, self._gains, self._geo
                )
                steer = self.steer.limit(delta, dt)
            else:
                steer = self.steer.limit(self.steer.last, dt)
            flags = _FLAG_RUN if v_cmd > 0.0 else _FLAG_BRAKE
        else:
            self._ramp = v_cmd = 0.0
            hold = 0.0 if state is _IDLE or state is _FAULT else self.steer.last
            steer = self.steer.limit(hold, dt)
            flags = _FLAG_CLEAR if state is _FAULT and self.link_open else _FLAG_BRAKE
        self._cmd_v, self._cmd_steer, self._flags = v_cmd, steer, flags
        speed_mm_s, steer_ddeg = round(v_cmd * self._v_to_mm), round(steer * _RAD_TO_DDEG)
        seq = self._tx_seq
        self._tx_seq = (seq + 1) & 0xFFFF
        # The DRIVE payload packed straight from the values (no Drive object), by the message's
        # own layout; the same bytes as encode_frame(Drive(...), seq).
        try:
            payload = _DRIVE_PAYLOAD.pack(speed_mm_s, steer_ddeg, flags, 0)
        except struct.error:  # out of range: the codec's own ValueError
            encode_frame(Drive(speed_mm_s, steer_ddeg, flags), seq)
            raise
        frame = encode_payload_frame(_DRIVE_TYPE, payload, seq)
        if self._pending:
            frame, self._pending = self._pending + frame, b""

        status = None
        note = None
        if now >= self._next_status:
            self._next_status = max(self._next_status + STATUS_PERIOD, now)
            reason = self._reason(now, cond)
            if reason is not self.reason:
                self.reason = reason
                note = self._reason_change(now, cond)
            status = self._status(now)
        log = None
        if now >= self._next_log:
            self._next_log = max(self._next_log + LOG_PERIOD, now)
            log = self._log_row(now)
        return _new_output(StepOutput, (frame, status, log, changes, note))

    def brake_frame(self) -> bytes:
        """A DRIVE frame with BRAKE: motor to zero now (on shutdown)."""
        self._cmd_v = self._ramp = 0.0
        return self._frame(Drive(0, round(self.params.geometry.trim * _RAD_TO_DDEG), _FLAG_BRAKE))

    # -- helpers ---------------------------------------------------------------------------

    def _conditions(self, now: float, have_des: bool, v_meas: float) -> int:
        cond = 0
        link_since = self._link_since
        last_tel = self.last_telemetry
        fresh = last_tel if last_tel > link_since else link_since  # max(), inline: every step
        if not self.link_open or now - fresh > self._tel_timeout:
            cond = LINK_LOST
        elif not self._nano_ready:
            link = self.nano_link
            if link.phase in FAULT_PHASES:
                cond = NANO_FAULT
            elif link.rebooted or now - link.since > self._tel_timeout:
                cond = LINK_LOST  # not usable until configured
        tel = self.telemetry
        if tel is not None and tel.faults & NANO_FAULTS and last_tel >= link_since:
            cond |= NANO_FAULT
        if self._battery_low:
            cond |= LOW_BATTERY
        mode = self.mf_mode
        run = mode is _RUN
        if not run:
            cond |= MAINFRAME_STOP | (NO_RUN if mode in _NO_RUN_MODES else 0)
        if self.epoch is not None and not have_des:
            cond |= HORIZON_EMPTY
        if now - self.estimator.t_meas > self._pose_stale:
            cond |= POSE_STALE
        if now - self.last_packet > self._packet_timeout:
            cond |= PACKET_LATE
        stopped = self._stopped
        if self._ramp <= 0.0 and -stopped < v_meas < stopped:
            cond |= AT_REST
        along_max = self._along_max
        ready = (
            run
            and self._nano_ready
            and have_des
            and not cond & _NOT_READY
            and self.estimator.valid
            and -along_max <= self._along <= along_max
        )
        if not ready:
            self._ready_since = None
        elif self._ready_since is None:
            self._ready_since = now
        if self._ready_since is not None and now - self._ready_since >= self._recover:
            cond |= RUN_READY
        return cond

    def _reason(self, now: float, cond: int) -> Reason:
        """Why the car is not driving, the most important cause first (Reason's order)."""
        if cond & LINK_LOST:
            return Reason.SERIAL_MISSING if self.serial_missing else Reason.SERIAL_LOST
        if cond & PACKET_LATE:
            if self._reject_at > self.last_packet and now - self._reject_at < 1.0:
                why = self._reject_why
                if why.startswith("auth"):
                    return Reason.NOT_AUTHENTICATED
                if why == "session":
                    return Reason.SESSION_PENDING
            return Reason.NO_TRAJECTORY
        if cond & LOW_BATTERY:
            return Reason.BATTERY_LOW
        if cond & NANO_FAULT:
            return Reason.NANO_FAULT
        if cond & POSE_STALE or not self.estimator.valid:
            return Reason.NO_POSE
        state, mode = self.state, self.mf_mode
        if state is _TRACK or state is _BUFFER:
            return Reason.NONE
        if mode is Mode.STOP:
            return Reason.STOPPED
        if mode is Mode.ARMED:
            return Reason.WAITING_FOR_START
        if mode is Mode.HOLD:
            return Reason.PROFILE_DONE
        if mode is Mode.IDLE:
            return Reason.IDLE
        return Reason.NONE

    def _reason_change(self, now: float, cond: int) -> StateChange:
        words = REASON_WORDS[self.reason]
        if self.reason is Reason.SERIAL_MISSING:
            words = f"serial device {self.serial_port or '?'} does not exist"
        elif self.reason is Reason.SERIAL_LOST and self.serial_port:
            words = f"serial lost on {self.serial_port} (no Nano telemetry)"
        elif self.reason is Reason.NOT_AUTHENTICATED:
            words = f"not authenticated: trajectory packets rejected as {self._reject_why}"
        name = self.state.name
        why = "driving" if self.reason is Reason.NONE else f"not driving: {words}"
        return StateChange(self.experiment_time(now), name, name, why, fs.describe(cond))

    def _ramp_in_fault(self) -> bool:
        """In FAULT only a low battery (alone) ramps down; other faults cut the motor at once."""
        c = self.conditions
        return bool(c & LOW_BATTERY) and not c & (LINK_LOST | NANO_FAULT)

    def _enter(self, new: State, why: str, cond: int, now: float) -> StateChange:
        old = self.state
        self.state = new
        if new is State.TRACK:
            self.speed.reset()
            self.error = ErrorCode.NONE
        elif new is State.STOPPING or new is State.FAULT:
            self._ramp = self._cmd_v
            self.speed.reset()
        if new is not State.TRACK:
            code = error_code(cond, new)
            if code is not None:
                self.error = code
        return StateChange(self.experiment_time(now), old.name, new.name, why, fs.describe(cond))

    def _frame(self, msg: Drive | Hello) -> bytes:
        seq = self._tx_seq
        self._tx_seq = (seq + 1) & 0xFFFF
        return encode_frame(msg, seq)

    def _framed(self, msg: Message) -> tuple[bytes, int]:
        seq = self._tx_seq
        self._tx_seq = (seq + 1) & 0xFFFF
        return encode_frame(msg, seq), seq

    def _drain_link(self) -> None:
        """The handshake's phase changes as event records (the state stays as it is)."""
        link = self.nano_link
        name, text = self.state.name, fs.describe(self.conditions)
        self.link_events += [
            StateChange(self.experiment_time(t), name, name, why, text) for t, why in link.events
        ]
        link.events.clear()

    def car_info(self, now: float) -> bytes | None:
        """A CAR_INFO packet when one is due (1 Hz), else None."""
        if now < self._next_info:
            return None
        self._next_info = max(self._next_info + INFO_PERIOD, now)
        self._info_seq = seq = (self._info_seq + 1) & 0xFFFFFFFF
        ver = self.nano_link.version
        flags = (CALIBRATED if self.params.calibrated else 0) | (NANO_SEEN if ver else 0)
        msg = CarInfo(
            vehicle_id=self.vehicle_id,
            seq=seq,
            tx_us=min(max(int(now * 1e6), 0), (1 << 64) - 1),
            fw_major=ver.fw_major if ver else 0,
            fw_minor=ver.fw_minor if ver else 0,
            fw_patch=ver.fw_patch if ver else 0,
            nano_link=self.nano_link.phase.value,
            build_id=ver.build_id if ver else 0,
            flags=flags,
            reason=self.not_driving_reason(now),
            session=self.receiver.sessions.own if self.receiver.sessions is not None else 0,
            peer_session=self.receiver.peer_session(self.vehicle_id),
        )
        try:
            return encode_car_info(msg, self.receiver.keys)
        except ValueError:  # never sent, counted
            self.tx_unrepresentable += 1
            return None

    def not_driving_reason(self, now: float) -> str:
        """Why the car is not driving, in words ('' while it tracks)."""
        if self.state is State.TRACK or self.state is State.BUFFER:
            return ""
        if not self.link_open:
            return "the Nano's serial port is closed"
        if not self._nano_ready:
            return self.nano_link.reason()
        c = self.conditions
        for bit, words in _NOT_DRIVING:
            if c & bit:
                return words
        return f"failsafe state {self.state.name.lower()}"

    def _status(self, now: float) -> bytes | None:
        tel = self.telemetry
        self._status_seq = seq = (self._status_seq + 1) & 0xFFFFFFFF
        t_us = int(self.experiment_time(now) * 1e6)
        rx = self.receiver
        msg = Status(
            vehicle_id=self.vehicle_id,
            seq=seq,
            tx_us=min(max(int(now * 1e6), 0), (1 << 64) - 1),
            t_us=0 if t_us < 0 else (MAX_T_US if t_us > MAX_T_US else t_us),
            last_rx_seq=self.last_rx_seq,
            mode=status_mode(self.state, self.mf_mode, self.error),
            error=self.error,
            soc=min(tel.soc_pct, 100) if tel is not None else 0,
            s=_clamp(self._proj_s, MAX_ABS_S),
            v=_clamp(self._v_meas, MAX_ABS),
            lateral=_clamp(self._lateral, MAX_ABS),
            heading=_clamp(self._heading, MAX_ABS),
            along=_clamp(self._along, MAX_ABS),
            battery_mv=tel.battery_mv if tel is not None else 0,
            nano_faults=tel.faults if tel is not None else 0,
            loop_overruns=self.overruns & U32,
            rx_packets=rx.accepted & U32,
            rx_rejected=sum(rx.rejected.values()) & U32,
            reason=self.reason,
            session=rx.sessions.own if rx.sessions is not None else 0,
            peer_session=rx.peer_session(self.vehicle_id),
        )
        try:
            return encode_status(msg, rx.keys)
        except ValueError:  # e.g. a NaN from a broken estimate: never sent, counted
            self.tx_unrepresentable += 1
            return None

    def _log_row(self, now: float) -> LogRow:
        tel = self.telemetry
        dx, dy, _ = self.route.pose_at(self._des_s)
        est = self.estimator
        # Positional, in LogRow field order, through tuple.__new__: 2 of 5 steps build a row and
        # the NamedTuple's keyword __new__ costs several times more (the same record).
        return _new_row(LogRow, (
            now - self.t0 if self.epoch is not None else 0.0,  # t
            self._des_s, dx, dy, self._des_v,  # s_des, x_des, y_des, v_des
            est.x, est.y, est.theta, self._v_meas, self._proj_s,  # x, y, theta, v, s
            self._lateral, self._heading, self._along,  # lateral, heading, along
            self._cmd_steer, self._cmd_v, self._flags,  # steer_cmd, v_cmd, flags
            tel.soc_pct if tel is not None else -1,  # soc
            tel.battery_mv if tel is not None else 0,  # battery_mv
            tel.faults if tel is not None else 0,  # faults
            _STATE_NAMES[self.state], _MODE_NAMES[self.mf_mode],  # mode, mf_mode
            now - est.t_meas if est.valid else math.inf,  # pose_age
        ))  # fmt: skip
