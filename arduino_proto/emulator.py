"""Emulated Nano: the firmware's behaviour (docs/serial-protocol.md) on the models of ``plant``.

Sans-IO and driven by an injected clock: ``receive(data, now)`` takes bytes from the Pi,
``advance(now)`` runs the 200 Hz control ticks up to ``now`` and returns the bytes the Nano sent
(TELEMETRY at 50 Hz, replies). Times are seconds on any monotonic clock; boot is at ``now``
given to the constructor. A vehicle simulation reads ``wheel_speed``, ``steer_angle`` and
``battery_mv`` and may impose the wheel speed with ``external_wheel_speed`` (the encoder then
integrates that speed instead of the motor model's).
"""

from __future__ import annotations

import binascii
import math
import random
import struct

from arduino_proto.codec import FrameDecoder, cobs_encode, encode_frame
from arduino_proto.limits import HARD_LIMITS
from arduino_proto.messages import (
    PI_TO_NANO,
    PROTO_VERSION,
    Ack,
    AckResult,
    Configure,
    Counters,
    Drive,
    DriveFlags,
    Fault,
    GetCounters,
    Hello,
    Message,
    Status,
    Telemetry,
    Version,
)
from arduino_proto.plant import (
    COUNTS_PER_MM,
    PlantParams,
    adc_counts,
    adc_to_mv,
    open_circuit_mv,
    soc_pct_from_mv,
)

PID_HZ = 200
TELEMETRY_HZ = 50
DT = 1.0 / PID_HZ
TICKS_PER_TELEMETRY = PID_HZ // TELEMETRY_HZ
FW_VERSION = (1, 0, 0)
EMULATOR_BUILD_ID = 0x454D5531  # "EMU1": tells an emulated Nano from a flashed one
STALL_PWM = 100
STALL_TICKS = 100  # 500 ms
RESET_CAUSES = {"power": 0, "wdt": int(Fault.WDT_RESET), "brownout": int(Fault.BROWNOUT_RESET)}

_NOISE_LEN = 4099  # prime, so the noise does not line up with the 4-tick telemetry cycle
_floor = math.floor
_TELEMETRY = struct.Struct("<BBH" + Telemetry.FORMAT[1:])
_CRC = struct.Struct("<H")
_ENABLE, _BRAKE, _CLEAR = (int(f) for f in DriveFlags)
_STALL, _TIMEOUT, _LOWBAT = int(Fault.ENCODER_STALL), int(Fault.CMD_TIMEOUT), int(Fault.LOW_BATTERY)


def _clamp(x: int, lim: int) -> int:
    return -lim if x < -lim else (lim if x > lim else x)


def config_in_range(c: Configure) -> bool:
    """True if every CONFIGURE field is within its documented range and the hard limits."""
    limits = ((c.kp, 100.0), (c.ki, 1000.0), (c.kd, 10.0))
    gains_ok = all(math.isfinite(g) and 0.0 <= g <= hi for g, hi in limits)
    return (
        gains_ok
        and 0 <= c.pwm_limit <= 255
        and 0 <= c.max_speed_mm_s <= HARD_LIMITS.max_speed_mm_s
        and HARD_LIMITS.min_watchdog_ms <= c.watchdog_ms <= HARD_LIMITS.max_watchdog_ms
        and -100 <= c.steer_trim_ddeg <= 100
        and 0 <= c.steer_limit_ddeg <= HARD_LIMITS.max_steer_ddeg
        and 6000 <= c.low_battery_mv <= 8400
    )


class EmulatedNano:
    """One emulated Nano with its car's motor, encoder, servo and battery."""

    __slots__ = (
        "_alpha",
        "_alpha_coast",
        "_aux_w",
        "_batt_mv",
        "_boot",
        "_braking",
        "_cfg",
        "_configured",
        "_count",
        "_dec",
        "_drive_seq",
        "_emf",
        "_enabled",
        "_enc_pos",
        "_f16",
        "_faults",
        "_gain",
        "_hist",
        "_integ",
        "_inv_r",
        "_k",
        "_last_drive",
        "_load_v",
        "_max_catchup",
        "_meas",
        "_meas_prev",
        "_noise",
        "_noise_i",
        "_ocv",
        "_out",
        "_overruns",
        "_p",
        "_pid",
        "_pwm",
        "_r_int",
        "_rng",
        "_rx_ok",
        "_servo_cmd",
        "_servo_idle_a",
        "_servo_moving_a",
        "_servo_pos",
        "_servo_step",
        "_soc",
        "_soc_pct",
        "_soc_per_amp",
        "_stall_ticks",
        "_steer_req",
        "_target",
        "_trips",
        "_tx_seq",
        "_v",
        "_vbat",
        "_wd_deadline",
        "build_id",
        "external_wheel_speed",
    )  # fmt: skip

    def __init__(
        self,
        now: float = 0.0,
        *,
        seed: int | None = None,
        params: PlantParams | None = None,
        max_catchup_s: float | None = None,
        build_id: int = EMULATOR_BUILD_ID,
    ) -> None:
        """``seed`` turns on deterministic noise (motor speed, ADC); None: noise-free.
        ``max_catchup_s``: if the clock jumps further than this, the extra ticks are skipped and
        counted as loop overruns (real-time hosts); None simulates every tick."""
        p = params or PlantParams()
        self._p = p
        self._rng = random.Random(seed) if seed is not None else None
        # wheel-speed noise drawn ahead (mm/s per tick): a table lookup costs less than a gauss()
        self._noise = [self._rng.gauss(0.0, 2.0) for _ in range(_NOISE_LEN)] if self._rng else []
        self._noise_i = 0
        self._max_catchup = None if max_catchup_s is None else max(1, int(max_catchup_s * PID_HZ))
        self._alpha = 1.0 - math.exp(-DT / p.tau_s)
        self._alpha_coast = 1.0 - math.exp(-DT / p.coast_tau_s)
        self._gain = p.no_load_mm_s / p.nominal_v
        self._servo_step = p.servo_rate_dps * 10.0 * DT
        # per-tick constants, so the tick reads plain floats
        self._load_v = p.load_v
        self._emf = p.emf_v_per_mm_s
        self._inv_r = 1.0 / p.winding_ohm
        self._aux_w = p.aux_w / p.regulator_eff
        self._soc_per_amp = DT / (p.capacity_mah * 3.6)
        self._r_int = p.internal_ohm
        self._servo_idle_a = p.servo_idle_a
        self._servo_moving_a = p.servo_moving_a
        self.build_id = build_id
        self.external_wheel_speed: float | None = None
        """m/s: if set, the wheel turns at this speed whatever the motor does."""
        self._v = 0.0
        self._enc_pos = 0.0
        self._servo_pos = 0.0
        self._soc = p.initial_soc
        self._ocv = open_circuit_mv(self._soc) / 1000.0
        self._vbat = self._ocv
        self._boot_firmware(now, 0)

    def _boot_firmware(self, now: float, faults: int) -> None:
        self._boot = now
        self._k = 0
        self._dec = FrameDecoder(PI_TO_NANO)
        self._out = bytearray()
        self._cfg = Configure()
        self._pid = self._pid_constants(self._cfg)
        self._configured = False
        self._enabled = False
        self._target = 0
        self._integ = 0.0
        self._meas = 0
        self._meas_prev = 0
        self._pwm = 0
        self._braking = False
        self._steer_req = 0
        self._servo_cmd = 0
        self._drive_seq = 0
        self._last_drive = now
        self._wd_deadline = now
        self._faults = faults
        self._overruns = 0
        self._trips = 0
        self._rx_ok = 0
        self._tx_seq = 0
        self._stall_ticks = 0
        self._count = math.floor(self._enc_pos)
        self._hist = [self._count] * TICKS_PER_TELEMETRY
        self._f16 = adc_to_mv(adc_counts(self._vbat)) * 16  # the firmware samples once at boot
        self._batt_mv = -1
        self._soc_pct = 0
        self._apply_servo()

    # -- the Nano's I/O ---------------------------------------------------------------------

    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the Pi arriving at ``now`` (the control loop first runs up to ``now``)."""
        self._run(now)
        dec = self._dec
        start = 0
        while start < len(data):
            # frame by frame, so counters read by GET_COUNTERS include exactly what came before
            end = data.find(0, start)
            stop = len(data) if end < 0 else end + 1
            for frame in dec.feed(data[start:stop]):
                self._rx_ok += 1
                self._handle(frame.msg, frame.seq, now)
            start = stop

    def advance(self, now: float) -> bytes:
        """Run the control loop up to ``now``; the bytes the Nano sent since the last call."""
        self._run(now)
        out = bytes(self._out)
        self._out.clear()
        return out

    def reset(self, now: float, cause: str = "power") -> None:
        """Reboot the firmware at ``now`` (``cause``: power, wdt, brownout); the car is kept."""
        self._boot_firmware(now, RESET_CAUSES[cause])

    # -- state for a vehicle simulation and tests ---------------------------------------------

    @property
    def wheel_speed(self) -> float:
        """m/s: actual wheel rim speed, + forward."""
        return self._v / 1000.0

    @property
    def wheel_target(self) -> float:
        """m/s: the wheel-speed target the speed loop holds (0 when disabled)."""
        return self._target / 1000.0

    @property
    def steer_angle(self) -> float:
        """rad: actual servo angle (rate-limited), + left."""
        return math.radians(self._servo_pos / 10.0)

    @property
    def battery_mv(self) -> float:
        """mV: actual battery terminal voltage under the present load."""
        return self._vbat * 1000.0

    @property
    def soc(self) -> float:
        """1: actual battery state of charge, 0..1."""
        return self._soc

    @property
    def motor_pwm(self) -> int:
        """PWM counts: motor output now, −255..255."""
        return self._pwm

    @property
    def encoder_count(self) -> int:
        """counts: encoder count since power-up."""
        return self._count

    @property
    def faults(self) -> int:
        """bits: latched Fault flags."""
        return self._faults

    @property
    def status(self) -> int:
        """bits: Status flags."""
        return (
            (int(Status.ENABLED) if self._enabled else 0)
            | (int(Status.CONFIGURED) if self._configured else 0)
            | (int(Status.MOTOR_ACTIVE) if self._pwm else 0)
        )

    @property
    def config(self) -> Configure:
        """The configuration in force."""
        return self._cfg

    @property
    def uptime_ms(self) -> int:
        """ms: time since boot, in whole control ticks."""
        return self._k * 1000 // PID_HZ

    def counters(self) -> Counters:
        """The COUNTERS the Nano would send now."""
        r = self._dec.rejected
        return Counters(
            self._rx_ok & 0xFFFF,
            r["cobs"] & 0xFFFF,
            r["short"] & 0xFFFF,
            r["crc"] & 0xFFFF,
            r["version"] & 0xFFFF,
            r["type"] & 0xFFFF,
            r["length"] & 0xFFFF,
            r["overflow"] & 0xFFFF,
            self._trips & 0xFFFF,
            self._tx_seq & 0xFFFF,
        )

    # -- command handling ---------------------------------------------------------------------

    def _send(self, msg: Message) -> None:
        self._out += encode_frame(msg, self._tx_seq)
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF

    def _handle(self, msg: Message, seq: int, now: float) -> None:
        if isinstance(msg, Drive):
            self._on_drive(msg, seq, now)
        elif isinstance(msg, Hello):
            self._send(Version(PROTO_VERSION, *FW_VERSION, self.build_id, TELEMETRY_HZ, PID_HZ))
        elif isinstance(msg, Configure):
            self._on_configure(msg, seq)
        elif isinstance(msg, GetCounters):
            self._send(self.counters())

    def _on_drive(self, msg: Drive, seq: int, now: float) -> None:
        self._drive_seq = seq
        self._last_drive = now
        self._wd_deadline = now + self._cfg.watchdog_ms * 0.001 - 1e-9
        flags = msg.flags
        if flags & _CLEAR:
            self._faults = 0
        self._braking = bool(flags & _BRAKE)  # the driver shorts the motor until a DRIVE without
        if flags & _ENABLE and not flags & _BRAKE and not self._faults & _STALL:
            self._enabled = True
            self._target = _clamp(msg.wheel_speed_mm_s, self._cfg.max_speed_mm_s)
        else:
            self._disable()
        self._steer_req = msg.steer_ddeg
        self._apply_servo()

    def _on_configure(self, msg: Configure, seq: int) -> None:
        if not config_in_range(msg):
            self._send(Ack(seq, Configure.TYPE, AckResult.OUT_OF_RANGE))
            return
        self._cfg = msg
        self._pid = self._pid_constants(msg)
        self._wd_deadline = self._last_drive + msg.watchdog_ms * 0.001 - 1e-9
        self._configured = True
        lim = float(msg.pwm_limit)
        self._integ = min(max(self._integ, -lim), lim)
        if self._enabled:
            self._target = _clamp(self._target, msg.max_speed_mm_s)
        self._apply_servo()
        self._send(Ack(seq, Configure.TYPE, AckResult.OK))

    @staticmethod
    def _pid_constants(cfg: Configure) -> tuple[float, float, float, float]:
        """kp, ki·dt, kd/dt and the output limit, as the tick uses them."""
        return (cfg.kp, cfg.ki * DT, cfg.kd * PID_HZ, float(cfg.pwm_limit))

    def _disable(self) -> None:
        self._enabled = False
        self._target = 0
        self._pwm = 0
        self._integ = 0.0
        self._stall_ticks = 0

    def _apply_servo(self) -> None:
        cfg = self._cfg
        self._servo_cmd = _clamp(self._steer_req + cfg.steer_trim_ddeg, cfg.steer_limit_ddeg)

    # -- the 200 Hz loop ----------------------------------------------------------------------

    def _run(self, now: float) -> None:
        due = int((now - self._boot) * PID_HZ + 1e-6) - self._k
        if due <= 0:
            return
        cap = self._max_catchup
        if cap is not None and due > cap:
            self._k += due - cap
            self._overruns += due - cap
            due = cap
        tick = self._tick
        for _ in range(due):
            tick()

    def _tick(self) -> None:
        k = self._k + 1
        self._k = k
        # plant over the last period, under the PWM that was in force
        pwm = self._pwm
        vbat = self._vbat
        v_app = pwm * vbat / 255.0
        ext = self.external_wheel_speed
        if ext is not None:
            v = ext * 1000.0
        else:
            v = self._v
            load = self._load_v
            if v_app > load:
                v += ((v_app - load) * self._gain - v) * self._alpha
            elif v_app < -load:
                v += ((v_app + load) * self._gain - v) * self._alpha
            elif pwm or self._braking:
                v -= v * self._alpha  # PWM below the rolling loss, or short brake
            else:
                v -= v * self._alpha_coast  # driver off: only the gear friction stops the car
            if pwm and self._noise:
                i = self._noise_i
                v += self._noise[i]
                self._noise_i = (i + 1) % _NOISE_LEN
        self._v = v
        pos = self._enc_pos + v * (DT * COUNTS_PER_MM)
        self._enc_pos = pos
        count = _floor(pos)
        moved = count != self._count
        self._count = count
        sp = self._servo_pos
        cmd = self._servo_cmd
        if sp != cmd:
            step = self._servo_step
            sp = float(cmd) if abs(cmd - sp) <= step else (sp + step if cmd > sp else sp - step)
            self._servo_pos = sp
            amps = self._servo_moving_a
        else:
            amps = self._servo_idle_a
        if pwm:
            # motor current from the back-EMF; a driver in coast (PWM 0) draws nothing
            i_m = (v_app - self._emf * v) * self._inv_r
            if pwm < 0:
                i_m = -i_m
            if i_m > 0.0:
                amps += i_m
        amps += self._aux_w / vbat
        self._soc -= amps * self._soc_per_amp
        self._vbat = self._ocv - amps * self._r_int
        # firmware: measure, watchdog, PID, stall check
        hist = self._hist
        slot = k & 3
        delta = count - hist[slot]
        hist[slot] = count
        # round(delta x 5.52539) with the firmware's integers: (|delta| x 22632 + 2048) >> 12
        meas = (delta * 22632 + 2048) >> 12 if delta >= 0 else -((-delta * 22632 + 2048) >> 12)
        self._meas = meas
        if self._enabled:
            if self._boot + k * DT >= self._wd_deadline:
                self._trip()
            elif self._target == 0 and meas == 0:
                # told to stand and standing: no residual integral (the firmware's rule)
                self._integ = 0.0
                self._pwm = 0
                self._stall_ticks = 0
            else:
                kp, ki_dt, kd_hz, lim = self._pid
                e = self._target - meas
                d = -kd_hz * (meas - self._meas_prev)
                integ = self._integ
                i_new = integ + ki_dt * e
                i_new = -lim if i_new < -lim else (lim if i_new > lim else i_new)
                u = kp * e + i_new + d
                if (u > lim and e > 0) or (u < -lim and e < 0):
                    i_new = integ
                    u = kp * e + integ + d
                self._integ = i_new
                u = -lim if u < -lim else (lim if u > lim else u)
                pwm = int(u + 0.5) if u >= 0.0 else -int(0.5 - u)
                self._pwm = pwm
                if (pwm >= STALL_PWM or pwm <= -STALL_PWM) and not moved:
                    self._stall_ticks += 1
                    if self._stall_ticks >= STALL_TICKS:
                        self._faults |= _STALL
                        self._disable()
                else:
                    self._stall_ticks = 0
        self._meas_prev = meas
        if slot == 0:
            self._telemetry(k)

    def _trip(self) -> None:
        self._disable()
        self._braking = False
        self._steer_req = 0
        self._apply_servo()
        self._faults |= _TIMEOUT
        self._trips += 1

    def _telemetry(self, k: int) -> None:
        vbat = self._vbat
        if self._rng is not None:
            adc = adc_counts(vbat + self._rng.gauss(0.0, 0.01))
        else:
            adc = adc_counts(vbat)
        raw = adc_to_mv(adc)
        f16 = self._f16
        f16 = f16 - f16 // 16 + raw
        self._f16 = f16
        mv = f16 // 16
        if mv != self._batt_mv:
            self._batt_mv = mv
            self._soc_pct = soc_pct_from_mv(mv)
        if mv < self._cfg.low_battery_mv:
            self._faults |= _LOWBAT
        if k % PID_HZ == 0:  # the charge changes slowly: refresh the open-circuit voltage at 1 Hz
            self._ocv = open_circuit_mv(self._soc) / 1000.0
        count = self._count
        meas = self._meas
        seq = self._tx_seq
        body = _TELEMETRY.pack(
            PROTO_VERSION,
            Telemetry.TYPE,
            seq,
            self._drive_seq,
            ((count + 0x80000000) & 0xFFFFFFFF) - 0x80000000,
            -32768 if meas < -32768 else (32767 if meas > 32767 else meas),
            mv,
            self._soc_pct,
            self._servo_cmd,
            self._pwm,
            (1 if self._enabled else 0) | (2 if self._configured else 0) | (4 if self._pwm else 0),
            self._faults,
            self._overruns & 0xFFFF,
            (k * 1000 // PID_HZ) & 0xFFFFFFFF,
        )
        self._out += cobs_encode(body + _CRC.pack(binascii.crc_hqx(body, 0)))
        self._out.append(0)
        self._tx_seq = (seq + 1) & 0xFFFF
