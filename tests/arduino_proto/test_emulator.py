"""The emulated Nano on an injected clock: protocol behaviour, watchdog, PID, models."""

from __future__ import annotations

import math

from arduino_proto import (
    NANO_TO_PI,
    Ack,
    Configure,
    Counters,
    Drive,
    DriveFlags,
    Fault,
    Frame,
    FrameDecoder,
    GetCounters,
    Hello,
    Message,
    Status,
    Telemetry,
    Version,
    cobs_encode,
    crc16,
    encode_frame,
)
from arduino_proto.emulator import EMULATOR_BUILD_ID, EmulatedNano
from arduino_proto.plant import COUNTS_PER_MM, PlantParams, round_half_away

ENABLE = int(DriveFlags.ENABLE)


class Pi:
    """The Pi side of a test: sends frames at given times, collects what the Nano sends."""

    def __init__(self, nano: EmulatedNano | None = None) -> None:
        self.nano = nano or EmulatedNano(0.0)
        self.dec = FrameDecoder(NANO_TO_PI)
        self.seq = 0
        self.now = 0.0
        self.frames: list[Frame] = []

    def send(self, msg: Message) -> int:
        seq = self.seq
        self.nano.receive(encode_frame(msg, seq), self.now)
        self.seq = (seq + 1) & 0xFFFF
        return seq

    def run(self, until: float) -> list[Frame]:
        self.now = until
        got = self.dec.feed(self.nano.advance(until))
        self.frames += got
        return got

    def drive_for(self, seconds: float, msg: Drive, period: float = 0.02) -> list[Frame]:
        got: list[Frame] = []
        end = self.now + seconds - 1e-9
        while self.now < end:
            self.send(msg)
            got += self.run(self.now + period)
        return got

    def telemetry(self, frames: list[Frame] | None = None) -> list[Telemetry]:
        src = self.frames if frames is None else frames
        return [f.msg for f in src if isinstance(f.msg, Telemetry)]


def test_hello_gets_version() -> None:
    pi = Pi()
    pi.run(0.003)
    pi.send(Hello())
    got = pi.run(0.006)
    assert [f.msg for f in got] == [Version(1, 1, 0, 0, EMULATOR_BUILD_ID, 50, 200)]
    assert got[0].seq == 0


def test_telemetry_at_50_hz_from_boot() -> None:
    pi = Pi()
    got = pi.run(1.0)
    tel = pi.telemetry(got)
    assert [t.uptime_ms for t in tel] == list(range(20, 1001, 20))
    assert [f.seq for f in got] == list(range(50))
    first = tel[0]
    assert first.status == 0 and first.faults == 0 and first.motor_pwm == 0
    assert first.drive_seq == 0 and first.wheel_speed_mm_s == 0 and first.encoder_count == 0
    assert 8050 <= first.battery_mv <= 8200  # initial SOC 0.92 -> 8.16 V open circuit
    assert 88 <= first.soc_pct <= 91


def test_drive_converges_and_steers() -> None:
    pi = Pi()
    got = pi.drive_for(1.5, Drive(300, 100, ENABLE))
    tel = pi.telemetry(got)
    last = tel[-1]
    assert last.drive_seq == pi.seq - 1
    assert abs(last.wheel_speed_mm_s - 300) <= 12
    assert all(abs(t.wheel_speed_mm_s - 300) <= 15 for t in tel[-20:])  # settled for 0.4 s
    assert tel[5].wheel_speed_mm_s < 280  # it had to accelerate first
    assert last.servo_ddeg == 100
    assert last.status == int(Status.ENABLED | Status.MOTOR_ACTIVE)
    assert 60 < last.motor_pwm < 140
    assert abs(pi.nano.wheel_speed - 0.300) < 0.015
    assert math.isclose(pi.nano.steer_angle, math.radians(10.0))
    # the encoder integrates the distance: 1.5 s at up to 0.3 m/s
    assert 0.30 * 1000 * COUNTS_PER_MM < last.encoder_count < 0.45 * 1000 * COUNTS_PER_MM


def test_servo_rate_limit() -> None:
    pi = Pi()
    pi.send(Drive(0, -250, ENABLE))
    pi.run(0.005)  # one tick at 600 deg/s: 3 degrees
    assert math.isclose(pi.nano.steer_angle, math.radians(-3.0))
    pi.run(0.040)  # 25 degrees take 41.7 ms
    assert math.isclose(pi.nano.steer_angle, math.radians(-24.0))
    pi.run(0.045)
    assert math.isclose(pi.nano.steer_angle, math.radians(-25.0))


def test_steer_trim_and_limit() -> None:
    pi = Pi()
    pi.send(Configure(steer_trim_ddeg=-30, steer_limit_ddeg=200))
    pi.send(Drive(0, 400, ENABLE))
    assert pi.telemetry(pi.run(0.02))[-1].servo_ddeg == 200
    pi.send(Drive(0, -100, ENABLE))
    assert pi.telemetry(pi.run(0.04))[-1].servo_ddeg == -130
    pi.send(Configure(steer_trim_ddeg=50))  # recomputed at once from the last steer request
    assert pi.telemetry(pi.run(0.06))[-1].servo_ddeg == -50


def test_max_speed_clamps_the_target() -> None:
    pi = Pi()
    pi.send(Configure(max_speed_mm_s=400))
    tel = pi.telemetry(pi.drive_for(1.5, Drive(2000, 0, ENABLE)))
    assert abs(tel[-1].wheel_speed_mm_s - 400) <= 12


def test_configure_acks_and_changes_gains() -> None:
    pi = Pi()
    seq = pi.send(Configure(kp=0.2, ki=0.0, kd=0.0))
    acks = [f.msg for f in pi.run(0.001)]
    assert acks == [Ack(seq, 0x20, 0)]
    tel = pi.telemetry(pi.drive_for(1.0, Drive(300, 0, ENABLE)))
    # P only: the PWM is exactly kp x error of the same tick, and the speed stays below target
    for t in tel:
        assert t.motor_pwm == round_half_away(pi.nano.config.kp * (300 - t.wheel_speed_mm_s))
    assert tel[-1].status & Status.CONFIGURED
    assert 60 < tel[-1].wheel_speed_mm_s < 200
    pi.send(Configure())  # back to the PI defaults: the integrator removes the offset
    tel = pi.telemetry(pi.drive_for(1.5, Drive(300, 0, ENABLE)))
    assert abs(tel[-1].wheel_speed_mm_s - 300) <= 12


def test_zero_gains_do_not_move() -> None:
    pi = Pi()
    pi.send(Configure(kp=0.0, ki=0.0))
    tel = pi.telemetry(pi.drive_for(0.5, Drive(300, 0, ENABLE)))
    assert all(t.motor_pwm == 0 and t.wheel_speed_mm_s == 0 for t in tel)
    assert tel[-1].status == int(Status.ENABLED | Status.CONFIGURED)


def test_configure_out_of_range_changes_nothing() -> None:
    pi = Pi()
    for bad in (
        Configure(kp=float("nan")),
        Configure(ki=-1.0),
        Configure(watchdog_ms=20),
        Configure(pwm_limit=300),
        Configure(steer_limit_ddeg=500),
        Configure(low_battery_mv=5000),
    ):
        seq = pi.send(bad)
        assert [f.msg for f in pi.run(pi.now + 0.001)] == [Ack(seq, 0x20, 1)]
    assert pi.nano.config == Configure()
    assert pi.telemetry(pi.run(0.02))[-1].status == 0  # never CONFIGURED


def test_watchdog_stops_motor_250_ms_after_last_drive() -> None:
    pi = Pi()
    pi.drive_for(1.0, Drive(300, 120, ENABLE))
    last_drive = pi.now - 0.02
    pi.run(last_drive + 0.245)
    assert pi.nano.motor_pwm != 0 and pi.nano.status & Status.ENABLED
    tel = pi.telemetry(pi.run(last_drive + 0.26))
    assert pi.nano.motor_pwm == 0
    assert tel[-1].motor_pwm == 0 and tel[-1].servo_ddeg == 0
    assert tel[-1].faults == int(Fault.CMD_TIMEOUT)
    assert not tel[-1].status & Status.ENABLED
    pi.send(GetCounters())
    counters = [f.msg for f in pi.run(pi.now + 0.001) if isinstance(f.msg, Counters)]
    assert counters[0].watchdog_trips == 1
    # the car coasts to a stop
    pi.run(pi.now + 2.0)
    assert abs(pi.nano.wheel_speed) < 0.005
    # a new DRIVE enables again, the fault stays latched until CLEAR_FAULTS
    tel = pi.telemetry(pi.drive_for(0.1, Drive(300, 0, ENABLE)))
    assert tel[-1].status & Status.ENABLED and tel[-1].faults == int(Fault.CMD_TIMEOUT)
    tel = pi.telemetry(pi.drive_for(0.1, Drive(300, 0, ENABLE | int(DriveFlags.CLEAR_FAULTS))))
    assert tel[-1].faults == 0


def test_watchdog_trip_time_is_configurable_and_exact() -> None:
    pi = Pi()
    pi.send(Configure(watchdog_ms=100))
    pi.send(Drive(200, 0, ENABLE))
    pi.run(0.095)
    assert pi.nano.status & Status.ENABLED
    pi.run(0.100)  # the tick at exactly 100 ms trips
    assert not pi.nano.status & Status.ENABLED and pi.nano.faults == int(Fault.CMD_TIMEOUT)


def test_watchdog_idle_does_not_trip() -> None:
    pi = Pi()
    pi.run(2.0)
    pi.drive_for(0.2, Drive(0, 0, 0))  # disabled drives, then silence
    pi.run(pi.now + 1.0)
    assert pi.nano.faults == 0
    assert pi.nano.counters().watchdog_trips == 0


def test_disable_and_brake_cut_pwm_at_once() -> None:
    for flags in (0, ENABLE | int(DriveFlags.BRAKE)):
        pi = Pi()
        pi.drive_for(0.5, Drive(300, 0, ENABLE))
        assert pi.nano.motor_pwm > 0
        pi.send(Drive(300, 0, flags))
        assert pi.nano.motor_pwm == 0
        tel = pi.telemetry(pi.run(pi.now + 0.02))
        assert tel[-1].motor_pwm == 0 and not tel[-1].status & Status.ENABLED


def test_brake_stops_faster_than_coasting() -> None:
    speeds = {}
    for flags in (0, int(DriveFlags.BRAKE)):
        pi = Pi()
        pi.drive_for(1.0, Drive(300, 0, ENABLE))
        pi.send(Drive(0, 0, flags))
        pi.run(pi.now + 0.2)
        speeds[flags] = pi.nano.wheel_speed
    assert speeds[int(DriveFlags.BRAKE)] < 0.06 < 0.09 < speeds[0] < 0.2


def test_measured_speed_uses_the_firmware_integers() -> None:
    pi = Pi()
    pi.nano.external_wheel_speed = 0.3141  # 56.85 counts per 20 ms
    speeds = {t.wheel_speed_mm_s for t in pi.telemetry(pi.run(0.5))[-10:]}
    assert speeds <= {309, 315} and len(speeds) == 2  # (56 or 57) x 22632 + 2048 >> 12


def test_counters_count_rejections_in_order() -> None:
    pi = Pi()
    good = encode_frame(Drive(0, 0, 0), 1)
    bad_crc = good[:2] + bytes([good[2] ^ 0x01]) + good[3:]
    foreign = encode_frame(Telemetry(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0), 9)  # wrong direction
    pi.nano.receive(b"garbage\x00" + bad_crc + foreign + b"\x01\x00" + b"\x05" * 80 + b"\x00", 0.0)
    pi.nano.receive(_frame(2, 0x30, b"") + _frame(1, 0x10, bytes(7)), 0.0)  # version, length
    pi.nano.receive(good + encode_frame(GetCounters(), 2) + bad_crc, 0.0)
    got = [f.msg for f in pi.run(0.001)]
    assert got == [Counters(2, 1, 1, 1, 1, 1, 1, 1, 0, 0)]
    assert pi.nano.counters().rx_crc == 2  # the CRC error after the request came later
    tel = pi.telemetry(pi.run(0.02))
    assert tel[-1].drive_seq == 1
    pi.send(GetCounters())
    assert pi.run(0.021)[-1].msg == Counters(3, 1, 1, 2, 1, 1, 1, 1, 0, 2)


def _frame(version: int, mtype: int, payload: bytes) -> bytes:
    body = bytes([version, mtype, 0, 0]) + payload
    return cobs_encode(body + crc16(body).to_bytes(2, "little")) + b"\x00"


def test_external_wheel_speed_drives_the_encoder() -> None:
    pi = Pi()
    pi.nano.external_wheel_speed = 0.2
    tel = pi.telemetry(pi.run(1.0))
    assert abs(tel[-1].encoder_count - 200 * COUNTS_PER_MM) <= 1
    assert abs(tel[-1].wheel_speed_mm_s - 200) <= 6
    assert pi.nano.wheel_speed == 0.2
    pi.nano.external_wheel_speed = -0.1
    tel = pi.telemetry(pi.run(2.0))
    assert abs(tel[-1].encoder_count - 100 * COUNTS_PER_MM) <= 1
    assert abs(tel[-1].wheel_speed_mm_s + 100) <= 6


def test_encoder_stall_cuts_the_motor() -> None:
    pi = Pi()
    pi.nano.external_wheel_speed = 0.0  # wheel blocked (or encoder unplugged)
    pi.drive_for(0.3, Drive(300, 0, ENABLE))
    assert pi.nano.motor_pwm >= 100 and pi.nano.faults == 0
    tel = pi.telemetry(pi.drive_for(0.5, Drive(300, 0, ENABLE)))
    assert tel[-1].faults == int(Fault.ENCODER_STALL)
    assert tel[-1].motor_pwm == 0 and not tel[-1].status & Status.ENABLED
    pi.nano.external_wheel_speed = None
    tel = pi.telemetry(pi.drive_for(0.1, Drive(300, 0, ENABLE)))
    assert tel[-1].motor_pwm == 0  # latched until CLEAR_FAULTS
    tel = pi.telemetry(pi.drive_for(0.2, Drive(300, 0, ENABLE | int(DriveFlags.CLEAR_FAULTS))))
    assert tel[-1].faults == 0 and tel[-1].motor_pwm > 0


def test_low_battery_fault_is_relatched() -> None:
    pi = Pi(EmulatedNano(0.0, params=PlantParams(initial_soc=0.15)))
    tel = pi.telemetry(pi.run(0.1))
    assert tel[-1].battery_mv < 7250 and tel[-1].faults == int(Fault.LOW_BATTERY)
    assert 10 <= tel[-1].soc_pct <= 16
    pi.send(Drive(0, 0, int(DriveFlags.CLEAR_FAULTS)))
    assert pi.nano.faults == 0
    pi.run(0.12)
    assert pi.nano.faults == int(Fault.LOW_BATTERY)  # the next sample sets it again


def test_reset_causes_and_sequence_restart() -> None:
    pi = Pi()
    pi.drive_for(0.2, Drive(300, 0, ENABLE))
    pi.nano.reset(pi.now, "wdt")
    pi.dec.reset()
    got = pi.run(pi.now + 0.02)
    assert got[0].seq == 0
    tel = pi.telemetry(got)[0]
    assert tel.uptime_ms == 20 and tel.faults == int(Fault.WDT_RESET) and tel.motor_pwm == 0


def test_noise_is_seeded() -> None:
    def trace(seed: int | None) -> bytes:
        nano = EmulatedNano(0.0, seed=seed)
        out = b""
        t = 0.0
        for i in range(50):
            nano.receive(encode_frame(Drive(250, 0, ENABLE), i), t)
            t += 0.02
            out += nano.advance(t)
        return out

    assert trace(1) == trace(1)
    assert trace(1) != trace(2)
    assert trace(None) == trace(None) != trace(1)


def test_catchup_limit_counts_overruns() -> None:
    pi = Pi(EmulatedNano(0.0, max_catchup_s=0.1))
    tel = pi.telemetry(pi.run(1.0))
    assert tel[-1].loop_overruns == 180 and tel[-1].uptime_ms == 1000
    assert len(tel) == 5  # only the simulated 100 ms sent telemetry


def test_battery_drops_over_two_hours() -> None:
    pi = Pi()
    pi.send(Configure(watchdog_ms=1000))
    start = pi.telemetry(pi.drive_for(2.0, Drive(300, 0, ENABLE), period=0.5))[-1]
    assert 8000 <= start.battery_mv <= 8200
    for _ in range(120):  # minutes
        pi.frames.clear()
        pi.drive_for(60.0, Drive(300, 0, ENABLE), period=0.5)
    end = pi.telemetry()[-1]
    assert end.uptime_ms >= 7_200_000 and end.faults == 0
    assert abs(end.wheel_speed_mm_s - 300) <= 15  # still holding speed on a weaker battery
    assert 7300 <= end.battery_mv <= start.battery_mv - 300
    assert end.soc_pct <= start.soc_pct - 25
    assert 0.35 < pi.nano.soc < 0.65


def test_a_car_told_to_stand_keeps_no_drive_when_its_wheel_is_freed() -> None:
    # A weak wheel (a slow fault, a hand on the car) winds the speed integrator up; the car is
    # then told to stand and stands. When the wheel is freed it must not creep off.
    pi = Pi()
    pi.nano.external_wheel_speed = 0.12  # m/s, less than the 0.3 m/s asked for
    pi.drive_for(0.6, Drive(300, 0, ENABLE))
    assert pi.nano.motor_pwm > 0
    pi.nano.external_wheel_speed = 0.0
    tel = pi.telemetry(pi.drive_for(0.2, Drive(0, 0, ENABLE)))
    assert tel[-1].motor_pwm == 0 and tel[-1].status & Status.ENABLED
    pi.nano.external_wheel_speed = None  # freed
    tel = pi.telemetry(pi.drive_for(0.5, Drive(0, 0, ENABLE)))
    assert {t.motor_pwm for t in tel} == {0}
    assert {t.wheel_speed_mm_s for t in tel} == {0}
    assert tel[-1].encoder_count == tel[0].encoder_count
    # asked to go again, it drives as before
    tel = pi.telemetry(pi.drive_for(0.5, Drive(300, 0, ENABLE)))
    assert tel[-1].motor_pwm > 0 and tel[-1].wheel_speed_mm_s > 200
