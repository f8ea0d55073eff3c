"""Firmware in the loop: the real ELF on a simulated ATmega328P (simavr), its UART on a pty driven
through pyserial and the arduino_proto codec; the harness sets the battery voltage and turns the
motor PWM into an encoder pulse train. Times asserted are simulated (telemetry uptime_ms and the
harness's cycle count), never wall-clock."""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable

import pytest

from arduino_proto import (
    PI_TO_NANO,
    Ack,
    Configure,
    Counters,
    Drive,
    DriveFlags,
    Fault,
    FrameDecoder,
    GetCounters,
    Hello,
    Status,
    Telemetry,
    Version,
    encode_frame,
)

from .conftest import BUILD_ID, VECTORS, NanoSim

pytestmark = pytest.mark.simavr

ENABLE = int(DriveFlags.ENABLE)
MM_PER_COUNT = 2 * math.pi * 16 / (12 * 75.81)
SOC_TABLE = [
    (6000, 0), (6600, 5), (7000, 10), (7200, 20), (7400, 40), (7500, 50),
    (7600, 60), (7700, 70), (7900, 80), (8100, 90), (8400, 100),
]  # fmt: skip

Sim = Callable[..., NanoSim]


def _soc(mv: int) -> int:
    if mv < SOC_TABLE[0][0]:
        return 0
    for (v0, p0), (v1, p1) in itertools.pairwise(SOC_TABLE):
        if mv < v1:
            return p0 + (mv - v0) * (p1 - p0) // (v1 - v0)
    return 100


def _counters(sim: NanoSim) -> Counters:
    sim.send(GetCounters())
    msg = sim.wait_for(lambda m: isinstance(m, Counters))
    assert isinstance(msg, Counters)
    return msg


def _configure(sim: NanoSim, cfg: Configure) -> Ack:
    seq = sim.send(cfg)
    msg = sim.wait_for(lambda m: isinstance(m, Ack) and m.acked_seq == seq)
    assert isinstance(msg, Ack)
    assert msg.acked_type == Configure.TYPE
    return msg


def _drive_for(sim: NanoSim, drive: Drive, seconds: float) -> int:
    """Sends ``drive`` at 50 Hz of simulated time (one per TELEMETRY frame) for ``seconds`` of
    simulated time, whatever the host's speed; returns the last seq."""
    seq = sim.send(drive)
    until = sim.telemetry().uptime_ms + seconds * 1000
    while sim.telemetry().uptime_ms < until:
        seq = sim.send(drive)
    return seq


def test_hello_gets_version(nano_sim: Sim) -> None:
    sim = nano_sim()
    sim.send(Hello())
    msg = sim.wait_for(lambda m: isinstance(m, Version))
    assert msg == Version(1, 1, 0, 0, BUILD_ID, 50, 200)


def test_telemetry_every_20_ms_of_simulated_time(nano_sim: Sim) -> None:
    sim = nano_sim()
    for _ in range(25):
        sim.telemetry()
    tel = [f for f in sim.frames if isinstance(f.msg, Telemetry)]
    assert len(tel) >= 25
    uptimes = [f.msg.uptime_ms for f in tel if isinstance(f.msg, Telemetry)]
    assert all(u % 20 == 0 for u in uptimes)
    assert all(b - a == 20 for a, b in itertools.pairwise(uptimes))
    assert all(b.seq - a.seq == 1 for a, b in itertools.pairwise(tel))
    last = tel[-1].msg
    assert isinstance(last, Telemetry)
    # Boot state: nothing enabled, nothing latched, no watchdog trip before the first DRIVE.
    assert (last.status, last.faults, last.motor_pwm, last.drive_seq) == (0, 0, 0, 0)
    assert last.loop_overruns == 0
    now_ms = sim.stats()["us"] / 1000
    assert last.uptime_ms <= now_ms < last.uptime_ms + 1000


def test_drive_shows_up_in_telemetry(nano_sim: Sim) -> None:
    sim = nano_sim()
    # A long command timeout so a slow test host cannot trip it between our 50 Hz commands.
    assert _configure(sim, Configure(watchdog_ms=1000)).result == 0
    seq = _drive_for(sim, Drive(300, 150, ENABLE), 1.5)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.servo_ddeg == 150
    assert tel.status == Status.ENABLED | Status.CONFIGURED | Status.MOTOR_ACTIVE
    assert tel.faults == 0 and tel.loop_overruns == 0
    assert 40 < tel.motor_pwm < 255
    assert tel.encoder_count > 1000
    assert abs(tel.wheel_speed_mm_s - 300) < 60
    st = sim.stats()
    assert st["pwm"] > 0
    assert st["servo_us"] == 1666  # 1500 + 15.0 deg * 10/9 us per 0.1 deg
    # Disabled: PWM 0 at once; once the motor has coasted to a stop the firmware's count equals
    # the number of quadrature steps the harness generated, to the count.
    seq = sim.send(Drive(300, 150, 0))
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.motor_pwm == 0 and tel.status & Status.ENABLED == 0
    start = tel.uptime_ms
    tel = sim.telemetry(lambda t: t.uptime_ms >= start + 500)
    assert tel.wheel_speed_mm_s == 0
    assert tel.encoder_count == sim.stats()["counts"]
    forward_count = tel.encoder_count

    seq = _drive_for(sim, Drive(-200, -400, ENABLE), 1.5)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.servo_ddeg == -250  # clamped to steer_limit
    assert tel.motor_pwm < 0
    assert abs(tel.wheel_speed_mm_s + 200) < 60
    assert sim.stats()["servo_us"] == 1222
    # Backwards the count goes down, again exactly as the harness turned the wheel.
    seq = sim.send(Drive(0, 0, 0))
    start = sim.telemetry(lambda t: t.drive_seq == seq).uptime_ms
    tel = sim.telemetry(lambda t: t.uptime_ms >= start + 500)
    assert tel.wheel_speed_mm_s == 0 and tel.encoder_count < forward_count - 1000
    assert tel.encoder_count == sim.stats()["counts"]


def test_corrupt_frames_are_counted_and_the_next_good_one_accepted(nano_sim: Sim) -> None:
    sim = nano_sim()
    sim.telemetry()
    before = _counters(sim)
    # Every stream of the shared vectors, bad frames and good; what a Nano receiver must make of
    # them is what the Python codec makes of them when it takes only Pi->Nano types.
    reference = FrameDecoder(accept=PI_TO_NANO)
    frames = 0
    for vec in json.loads(VECTORS.read_text())["streams"]:
        wire = bytes.fromhex(vec["wire"])
        sim.write(wire)
        sim.poll(0.01)
        frames += len(reference.feed(wire))
    expect = reference.rejected
    seq = sim.send(Drive(0, 120, 0))
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.servo_ddeg == 120
    after = _counters(sim)
    got = {r: getattr(after, f"rx_{r}") - getattr(before, f"rx_{r}") for r in expect}
    assert got == expect
    assert all(n > 0 for n in got.values())
    # the vectors' good frames, our DRIVE and this GET_COUNTERS
    assert after.rx_ok - before.rx_ok == frames + 2
    assert tel.faults & Fault.RX_OVERFLOW == 0  # no byte lost in the UART ring


def test_watchdog_stops_the_motor_250_ms_after_the_last_drive(nano_sim: Sim) -> None:
    sim = nano_sim()
    sim.telemetry()
    # One DRIVE only: its arrival time is exact in simulated time whatever the host's load.
    seq = sim.send(Drive(300, 100, ENABLE))
    running = sim.telemetry(lambda t: t.drive_seq == seq)
    last_rx_ms = sim.stats()["last_rx_us"] / 1000
    assert running.status & Status.ENABLED and running.servo_ddeg == 100
    stopped = sim.telemetry(lambda t: t.faults & Fault.CMD_TIMEOUT != 0)
    tel = [f.msg for f in sim.frames if isinstance(f.msg, Telemetry)]
    before = [t for t in tel if t.uptime_ms < stopped.uptime_ms and t.drive_seq == seq]
    assert before[-1].motor_pwm > 0  # still running one telemetry period earlier
    # Trip at >= 250 ms (checked every 5 ms PID tick), seen in the next 20 ms telemetry frame.
    assert 250 <= stopped.uptime_ms - last_rx_ms <= 250 + 5 + 20 + 1
    assert before[-1].uptime_ms - last_rx_ms < 250 + 5
    assert stopped.motor_pwm == 0
    assert stopped.status & (Status.ENABLED | Status.MOTOR_ACTIVE) == 0
    assert stopped.servo_ddeg == 0  # centred
    assert sim.stats()["pwm"] == 0
    assert _counters(sim).watchdog_trips == 1
    # Re-enabled by the next DRIVE with ENABLE; the fault stays latched until CLEAR_FAULTS.
    seq = sim.send(Drive(300, 0, ENABLE))
    tel2 = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel2.status & Status.ENABLED and tel2.faults & Fault.CMD_TIMEOUT
    seq = sim.send(Drive(0, 0, int(DriveFlags.CLEAR_FAULTS)))
    tel3 = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel3.faults == 0 and tel3.motor_pwm == 0


def test_configure_changes_the_gains(nano_sim: Sim) -> None:
    sim = nano_sim()
    sim.telemetry()
    # Zero gains: enabled, but the PID puts out nothing.
    ack = _configure(sim, Configure(kp=0.0, ki=0.0, watchdog_ms=1000))
    assert ack.result == 0
    seq = _drive_for(sim, Drive(300, 0, ENABLE), 0.5)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.status & Status.ENABLED and tel.status & Status.CONFIGURED
    assert tel.motor_pwm == 0 and tel.wheel_speed_mm_s == 0
    # A PWM limit of 60 caps the output (too little for 300 mm/s).
    assert _configure(sim, Configure(pwm_limit=60, watchdog_ms=1000)).result == 0
    seq = _drive_for(sim, Drive(300, 0, ENABLE), 1.0)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.motor_pwm == 60
    assert 50 < tel.wheel_speed_mm_s < 250
    # Out of range: result 1 and nothing changes (the limit stays 60).
    assert _configure(sim, Configure(watchdog_ms=10)).result == 1
    assert _configure(sim, Configure(kp=float("nan"))).result == 1
    assert _configure(sim, Configure(pwm_limit=300)).result == 1
    seq = _drive_for(sim, Drive(300, 0, ENABLE), 0.3)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.motor_pwm == 60


def test_battery_voltage_and_soc_follow_the_harness(nano_sim: Sim) -> None:
    lsb_mv = 5000 / 1024 * 14.7 / 4.7  # 15.27 mV per ADC count at the battery
    sim = nano_sim(vbat_mv=7400)
    tel = sim.telemetry()
    assert abs(tel.battery_mv - 7400) <= 2 * lsb_mv
    assert tel.soc_pct == _soc(tel.battery_mv)
    assert tel.faults & Fault.LOW_BATTERY == 0
    sim.command("vbat 6800")
    # 16-sample filter at 50 Hz: within a count after ~1.2 s of simulated time.
    start = tel.uptime_ms
    tel = sim.telemetry(lambda t: t.uptime_ms >= start + 1500, timeout=15.0)
    assert abs(tel.battery_mv - 6800) <= 2 * lsb_mv
    assert tel.soc_pct == _soc(tel.battery_mv)
    assert tel.faults & Fault.LOW_BATTERY  # below the 7250 mV default
    # Latched: back above the threshold it stays set until CLEAR_FAULTS, then it is gone.
    sim.command("vbat 8000")
    start = tel.uptime_ms
    tel = sim.telemetry(lambda t: t.uptime_ms >= start + 1500, timeout=15.0)
    assert abs(tel.battery_mv - 8000) <= 2 * lsb_mv and tel.faults & Fault.LOW_BATTERY
    seq = sim.send(Drive(0, 0, int(DriveFlags.CLEAR_FAULTS)))
    assert sim.telemetry(lambda t: t.drive_seq == seq).faults == 0


def test_encoder_stall_stops_the_motor_until_cleared(nano_sim: Sim) -> None:
    sim = nano_sim()
    assert _configure(sim, Configure(watchdog_ms=1000)).result == 0
    sim.command("stall 1")
    seq = _drive_for(sim, Drive(300, 0, ENABLE), 1.0)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.faults & Fault.ENCODER_STALL
    assert tel.motor_pwm == 0 and tel.status & Status.ENABLED == 0
    sim.command("stall 0")
    seq = _drive_for(sim, Drive(300, 0, ENABLE), 0.3)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.motor_pwm == 0  # latched: ENABLE alone does not restart it
    seq = _drive_for(sim, Drive(300, 0, ENABLE | int(DriveFlags.CLEAR_FAULTS)), 0.5)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.faults == 0 and tel.motor_pwm > 0 and tel.wheel_speed_mm_s > 100


def test_a_car_told_to_stand_keeps_no_drive_when_its_wheel_is_freed(nano_sim: Sim) -> None:
    # A blocked wheel (shorter than the stall check) winds the integrator up; told to stand
    # and standing, the firmware must leave no drive that moves the car once the wheel is free.
    sim = nano_sim()
    assert _configure(sim, Configure(watchdog_ms=1000)).result == 0
    sim.command("stall 1")
    seq = _drive_for(sim, Drive(300, 0, ENABLE), 0.3)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.motor_pwm > 0 and tel.faults == 0
    seq = _drive_for(sim, Drive(0, 0, ENABLE), 0.2)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.motor_pwm == 0 and tel.status & Status.ENABLED
    sim.command("stall 0")
    seq = _drive_for(sim, Drive(0, 0, ENABLE), 0.5)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.motor_pwm == 0 and tel.wheel_speed_mm_s == 0 and tel.faults == 0
    seq = _drive_for(sim, Drive(300, 0, ENABLE), 0.5)
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.motor_pwm > 0 and tel.wheel_speed_mm_s > 100


def test_a_hang_resets_the_chip_through_the_hardware_watchdog(nano_sim: Sim) -> None:
    sim = nano_sim()
    assert _configure(sim, Configure(watchdog_ms=1000)).result == 0
    first = sim.telemetry(lambda t: t.uptime_ms >= 200)
    assert first.faults == 0 and first.status & Status.CONFIGURED
    sim.command("hang")
    # After the reset: uptime restarts, configuration is back to boot values, WDT_RESET latched.
    tel = sim.telemetry(lambda t: t.uptime_ms < first.uptime_ms, timeout=15.0)
    assert tel.faults == Fault.WDT_RESET
    assert tel.status == 0
    st = sim.stats()
    assert st["resets"] == 1
    # The main loop stopped feeding the 120 ms WDT; telemetry was silent in between.
    gap_ms = st["us"] / 1000 - tel.uptime_ms - first.uptime_ms
    assert gap_ms >= 100
    seq = sim.send(Drive(0, 0, int(DriveFlags.CLEAR_FAULTS)))
    assert sim.telemetry(lambda t: t.drive_seq == seq).faults == 0


@pytest.mark.parametrize(
    ("mcusr", "faults"),
    [
        (0x04, Fault.BROWNOUT_RESET),
        (0x08, Fault.WDT_RESET),
        (0x0C, Fault.WDT_RESET | Fault.BROWNOUT_RESET),
        (0x02, 0),
    ],
)
def test_reset_cause_from_mcusr_is_reported(nano_sim: Sim, mcusr: int, faults: int) -> None:
    # 0x02 = external reset (the DTR pulse of a port open): not a fault.
    sim = nano_sim(mcusr=mcusr)
    assert sim.telemetry().faults == faults
    seq = sim.send(Drive(0, 0, int(DriveFlags.CLEAR_FAULTS)))
    assert sim.telemetry(lambda t: t.drive_seq == seq).faults == 0


def test_a_busy_main_loop_counts_missed_pid_ticks(nano_sim: Sim) -> None:
    sim = nano_sim()
    before = sim.telemetry(lambda t: t.uptime_ms >= 100)
    assert before.loop_overruns == 0
    sim.command("freeze 50")  # the main loop spins for 50 ms: no PID tick, no telemetry
    after = sim.telemetry(lambda t: t.loop_overruns > 0)
    # 50 ms is 10 slots of 5 ms; the first slot after the freeze runs, the others were missed.
    assert 8 <= after.loop_overruns <= 11
    assert after.faults == 0  # the 120 ms hardware watchdog did not fire
    uptimes = [f.msg.uptime_ms for f in sim.frames if isinstance(f.msg, Telemetry)]
    gaps = [b - a for a, b in itertools.pairwise(uptimes)]
    assert max(gaps) >= 40 and sorted(gaps)[-2] == 20  # one late frame, no other gap
    assert sim.stats()["resets"] == 0
    later = sim.telemetry(lambda t: t.uptime_ms >= after.uptime_ms + 100)
    assert later.loop_overruns == after.loop_overruns


def test_brake_shorts_the_motor_and_disables(nano_sim: Sim) -> None:
    sim = nano_sim()
    assert _configure(sim, Configure(watchdog_ms=1000)).result == 0
    seq = _drive_for(sim, Drive(300, 0, ENABLE), 0.5)
    assert sim.telemetry(lambda t: t.drive_seq == seq).motor_pwm > 0
    seq = sim.send(Drive(300, 50, ENABLE | int(DriveFlags.BRAKE)))
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.motor_pwm == 0 and tel.status & Status.ENABLED == 0
    assert tel.servo_ddeg == 50  # steering still follows
    st = sim.stats()
    assert st["brake"] == 1 and st["pwm"] == 0
    # It stays braked (no watchdog while not enabled) until a DRIVE without BRAKE.
    start = tel.uptime_ms
    tel = sim.telemetry(lambda t: t.uptime_ms >= start + 300)
    assert tel.faults == 0 and tel.wheel_speed_mm_s == 0 and sim.stats()["brake"] == 1
    seq = sim.send(Drive(0, 0, 0))
    sim.telemetry(lambda t: t.drive_seq == seq)
    assert sim.stats()["brake"] == 0


def test_rx_ring_overflow_is_latched_and_the_link_recovers(nano_sim: Sim) -> None:
    sim = nano_sim()
    sim.telemetry()
    # The main loop is frozen (the harness answers once it is) before the first byte arrives, so
    # the RX interrupt fills the 64-byte ring (63 usable) with the burst's first 63 bytes and
    # drops the rest: HELLO (8 bytes) and three DRIVEs (48) fit, the fourth DRIVE is cut after
    # 7 bytes. 200 bytes take 17 ms on the line; the freeze lasts 60 ms.
    sim.command("freeze 60")
    burst = encode_frame(Hello(), 1999)
    burst += b"".join(encode_frame(Drive(0, 10 * i, 0), 2000 + i) for i in range(12))
    assert len(burst) == 8 + 12 * 16
    sim.write(burst)
    tel = sim.telemetry(lambda t: t.faults & Fault.RX_OVERFLOW != 0)
    assert tel.drive_seq == 2002
    # No lone 0x00 from us: the firmware ends the frame the gap cut by itself, so the very next
    # frame (this GET_COUNTERS) is intact and answered.
    counters = _counters(sim)
    assert counters.rx_ok == 1 + 3 + 1  # HELLO, three DRIVEs, this GET_COUNTERS
    assert counters.rx_cobs + counters.rx_crc + counters.rx_short + counters.rx_length == 1
    assert counters.rx_overflow == 0  # no frame was too long: the cut one ended at the gap
    seq = sim.send(Drive(0, 77, int(DriveFlags.CLEAR_FAULTS)))
    tel = sim.telemetry(lambda t: t.drive_seq == seq)
    assert tel.servo_ddeg == 77 and tel.faults == 0


def test_uptime_keeps_time_with_the_crystal(nano_sim: Sim) -> None:
    # Timer2 slots alternate 78 and 79 counts of 64 us (7 x 78 + 79 = 625 = 40 ms): over 10 s
    # the firmware's clock must stay within one 5 ms slot of simulated time (an all-78 clock
    # would lose 16 ms).
    sim = nano_sim(speed=5.0)

    def peek() -> tuple[int, float]:
        fields = dict(kv.split("=") for kv in sim.command("peek slot_ms", "peek ").split()[2:])
        return int(fields["value"]), int(fields["us"]) / 1000

    # A slot lasts 78 x 64 us = 4.992 ms or 79 x 64 us = 5.056 ms, and within each 40 ms cycle
    # the count runs up to 56 us ahead: a peek sees the firmware's ms within (-0.06, 5.06) ms of
    # simulated time, never the 16 ms an all-78 clock would lose.
    slot = 79 * 0.064
    v1, t1 = peek()
    assert -0.06 < t1 - v1 < slot
    sim.telemetry(lambda t: t.uptime_ms >= v1 + 10_000, timeout=30.0)
    v2, t2 = peek()
    assert -0.06 < t2 - v2 < slot
    assert abs((v2 - v1) - (t2 - t1)) < slot + 0.06
