"""Authenticated packets (HMAC + replay window) through the core, sd_notify, and the runner's
overrun count."""

from __future__ import annotations

import asyncio
import math
import socket
import time

from cav_client.core import CavCore
from cityspec.sdnotify import Notifier
from cityspec.wire import Mode, Reason, Status, Trajectory, decode, encode_trajectory
from cityspec.wire_auth import KeyRing

from .conftest import Car, straight_route

KEY = bytes(range(32))


MF, CAR = 0x4D460001, 0xCA000002
"""the mainframe's and the car's sessions"""


def _packet(seq: int, t: float, keys: KeyRing | None, **kw: object) -> bytes:
    fields: dict[str, object] = dict(
        vehicle_id=2, seq=seq, tx_us=int(t * 1e6) + 1, t_us=int(t * 1e6), epoch=1, mode=Mode.RUN,
        pose_valid=True, x=0.5, y=1.0, theta=0.0, pose_age_us=0, route="straight", s=0.5,
        v=0.28, start_x=0.5, start_y=1.0, start_theta=0.0, period_us=50_000,
        horizon_ds=tuple(0.014 * k for k in range(41)), horizon_v=(0.28,) * 41,
        session=MF, peer_session=CAR,
    )  # fmt: skip
    fields.update(kw)
    return encode_trajectory(Trajectory(**fields), keys)  # type: ignore[arg-type]


def test_signed_packets_only_and_no_replays():
    keys = KeyRing(KEY)
    core = CavCore(2, straight_route(), keys=keys, session=CAR)
    core.packet(_packet(1, 0.0, keys, peer_session=0), 0.0)  # handshake: learn MF, echo it
    assert core.receiver.rejected["session"] == 1 and core.receiver.peer_session(2) == MF
    core.packet(_packet(2, 0.0, keys), 0.0)
    core.packet(_packet(3, 0.02, None), 0.02)  # unsigned
    core.packet(_packet(4, 0.04, KeyRing(bytes(32))), 0.04)  # wrong key
    core.packet(_packet(2, 0.0, keys), 0.06)  # a replay of the first accepted one
    assert core.receiver.accepted == 1
    assert core.receiver.rejected["auth_missing"] == 1
    assert core.receiver.rejected["auth_bad"] == 1
    assert core.receiver.rejected["replay"] == 1
    assert core.last_rx_seq == 2 and core.epoch == 1
    out = core.step(0.08)
    status = decode(out.status, keys)  # signed with the same key
    assert isinstance(status, Status) and status.rx_rejected == 4 and status.rx_packets == 1
    assert (status.session, status.peer_session) == (CAR, MF)


def test_a_restarted_car_ignores_packets_captured_before():
    """Captured signed packets replayed to a restarted client do not move it."""
    keys = KeyRing(KEY)
    captured = [_packet(k, 0.02 * k, keys) for k in range(1, 60)]  # bound to the old session
    core = CavCore(2, straight_route(), keys=keys, session=CAR + 1)  # after a restart
    for k, data in enumerate(captured):
        core.packet(data, 0.02 * k)
        core.step(0.02 * k)
    assert core.receiver.accepted == 0 and core.epoch is None
    assert core.receiver.rejected["session"] == len(captured)
    assert core.state.name != "TRACK" and core._cmd_v == 0.0
    # The live mainframe, which has learnt the new session, gets through at once.
    core.packet(_packet(100, 1.2, keys, peer_session=CAR + 1), 1.2)
    assert core.receiver.accepted == 1 and core.epoch == 1


def test_far_future_sequence_from_a_key_holder_does_not_blind_the_car():
    keys = KeyRing(KEY)
    core = CavCore(2, straight_route(), keys=keys, session=CAR)
    core.packet(_packet(1, 0.0, keys, peer_session=0), 0.0)
    core.packet(_packet(2, 0.0, keys), 0.0)
    core.packet(_packet(2**32 - 1, 0.02, keys, tx_us=2**64 - 1), 0.02)
    for k in range(3, 203):
        core.packet(_packet(k, 0.02 * k, keys), 0.02 * k)
    assert core.receiver.rejected["replay"] == 1 and core.receiver.accepted == 201


def test_wrong_key_or_no_key_says_not_authenticated():
    for car_keys, mf_keys, why in (
        (KeyRing(KEY), KeyRing(bytes(32)), "auth_bad"),
        (KeyRing(KEY), None, "auth_missing"),
        (None, KeyRing(KEY), "auth_unexpected"),
    ):
        core = CavCore(2, straight_route(), keys=car_keys, session=CAR)
        nano = Car(0.5, 1.0, 0.0)
        nano.receive(core.link_up(0.0), 0.0)
        notes = []
        for k in range(20):
            core.serial_in(nano.telemetry(), 0.02 * k)
            core.packet(_packet(k + 1, 0.02 * k, mf_keys), 0.02 * k)
            out = core.step(0.02 * k)
            nano.receive(out.serial, 0.02 * k)  # the Nano handshake completes
            if out.reason is not None:
                notes.append(out.reason.why)
        assert core.reason is Reason.NOT_AUTHENTICATED, why
        assert notes[-1] == f"not driving: not authenticated: trajectory packets rejected as {why}"
        raw = core._status(0.5)
        assert raw is not None
        status = decode(raw, car_keys)
        assert isinstance(status, Status) and status.reason == Reason.NOT_AUTHENTICATED


def test_no_motion_capture_is_said_in_status_and_events(make_rig):
    rig = make_rig(straight_route())
    rig.drop_poses = lambda t: True
    rig.run(1.0)
    assert rig.core.reason is Reason.NO_POSE
    notes = [o.reason.why for o in rig.outputs if o.reason is not None]
    assert notes == ["not driving: no pose (no motion capture for this car)"]
    last = [o.status for o in rig.outputs if o.status is not None][-1]
    status = decode(last)
    assert isinstance(status, Status) and status.reason == Reason.NO_POSE
    # Poses come back: the car drives, and says so.
    rig.drop_poses = lambda t: False
    rig.run(1.0)
    assert rig.core.state.name == "TRACK" and rig.core.reason is Reason.NONE
    assert [o.reason.why for o in rig.outputs if o.reason is not None][-1] == "driving"


def test_baseline_from_the_first_run_packet():
    core = CavCore(2, straight_route())
    core.packet(_packet(1, 12.5, None), 100.0)  # a client that joins 12.5 s into a run
    assert core.t0 == 87.5
    assert math.isclose(core.experiment_time(101.0), 13.5)


def test_sd_notify_datagrams(tmp_path):
    path = str(tmp_path / "notify")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sd:
        sd.bind(path)
        n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "3000000"})
        try:
            assert n.enabled and n.watchdog_s == 3.0
            assert n.notify("READY=1") and n.notify("WATCHDOG=1")
            assert sd.recv(64) == b"READY=1" and sd.recv(64) == b"WATCHDOG=1"
        finally:
            n.close()
    off = Notifier({})
    assert not off.enabled and not off.notify("READY=1") and off.watchdog_s is None


async def test_runner_counts_overruns_and_keeps_its_deadlines(tmp_path):
    from cav_client.cli import build
    from cav_client.config import load_config
    from cav_client.runner import CavRunner

    from .conftest import Car
    from .realtime import PtyNano, free_udp_port, write_config

    path = str(tmp_path / "notify")
    sd = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sd.bind(path)
    sd.setblocking(False)
    nano = PtyNano(tmp_path / "ttyNano", Car(0.0, 0.0, 0.0))
    cfg = load_config(write_config(tmp_path, str(nano.link), free_udp_port(), free_udp_port()))
    core, runlog = build(cfg)
    notifier = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "400000"})
    reads = [0]

    def clock() -> float:
        # Once at the start, then twice a step (its time, then the delay to the next): the 22nd
        # read begins step 11, which so takes 3.5 periods.
        reads[0] += 1
        if reads[0] == 22:
            time.sleep(0.07)
        return time.monotonic()

    runner = CavRunner(cfg, core, runlog, notifier=notifier, clock=clock)
    nano.start()
    task = asyncio.create_task(runner.run())
    try:
        await asyncio.sleep(1.5)
    finally:
        runner.request_stop()
        assert await task == 0
        await nano.stop()
    messages = []
    while True:
        try:
            messages.append(sd.recv(64))
        except BlockingIOError:
            break
    sd.close()
    assert core.overruns >= 1 and runner.late_max >= 0.04
    # the lost ticks are skipped, not run in a burst: about 1.5 s × 50 Hz − 3 ticks
    assert 55 <= runner.steps <= 76
    assert messages[0] == b"READY=1"
    assert messages.count(b"WATCHDOG=1") >= 4  # every 0.2 s (half of WatchdogSec)
    assert messages[-1] == b"STOPPING=1"


def test_low_battery_is_the_reason(make_rig):
    rig = make_rig(straight_route(), battery_mv=7000)
    rig.run(1.0)
    assert rig.core.reason is Reason.BATTERY_LOW
    assert [o.reason.why for o in rig.outputs if o.reason is not None][-1] == (
        "not driving: battery low"
    )


def test_armed_and_stopped_are_reasons_too(make_rig):
    rig = make_rig(straight_route())
    rig.stream.mode = Mode.ARMED
    rig.run(0.5)
    assert rig.core.reason is Reason.WAITING_FOR_START
    rig.stream.mode = Mode.STOP
    rig.run(0.5)
    assert rig.core.reason is Reason.STOPPED
    notes = [o.reason.why for o in rig.outputs if o.reason is not None]
    assert notes[-2:] == ["not driving: waiting for start (armed)",
                          "not driving: stopped by the mainframe"]  # fmt: skip
