"""The client's cheap I/O: datagrams read at the step keep their kernel receive time, the serial
port is read and written on its descriptor, the step phase drifts toward the packets' arrival,
and the latency trace records the first DRIVE that uses a new pose."""

from __future__ import annotations

import itertools
import os
import socket
import time
import tty
from pathlib import Path

import pytest

from arduino_proto import Drive, FrameDecoder, Hello
from cav_client.core import CavCore
from cav_client.latency_trace import LatencyTrace
from cav_client.runner import PERIOD, PHASE_LEAD, PHASE_SLEW, Datagrams, SerialLink
from cav_client.runner import phase_correction as corr

from .conftest import straight_route


class _Core:
    def __init__(self) -> None:
        self.got: list[tuple[bytes, float]] = []

    def packet(self, data: bytes, now: float) -> None:
        self.got.append((data, now))


def _read_late(scale: float) -> tuple[list[tuple[bytes, float]], float, float, float]:
    """Two datagrams read 50 ms after they arrived: what the core got, the runner clock at the
    read, and the least and most real age the receive stamps can have, from wall clock reads
    around the send and the read. A stall over half a second is measured again: the stamps are
    only used up to STAMP_MAX_AGE_S old."""
    for _ in range(5):
        d = Datagrams("127.0.0.1", 0, scale=scale)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            addr = d.sock.getsockname()
            w0 = time.time()
            tx.sendto(b"one", addr)
            tx.sendto(b"two", addr)
            w1 = time.time()
            time.sleep(0.05)
            core = _Core()
            now = 1000.0
            w_pre = time.time()
            d.receive(core, now)  # type: ignore[arg-type]
            w2 = time.time()
            d.receive(core, now)  # type: ignore[arg-type]
            assert len(core.got) == 2  # nothing more waiting, nothing blocks
        finally:
            tx.close()
            d.close()
        if w2 - w0 < 0.5:
            return core.got, now, w_pre - w1, w2 - w0
    raise AssertionError("the machine stalled over 0.5 s in each of 5 tries")


def test_datagrams_read_late_keep_their_arrival_time() -> None:
    got, now, least, most = _read_late(1.0)
    assert [g[0] for g in got] == [b"one", b"two"]
    assert least >= 0.049  # the sleep
    for _, t in got:  # stamped at arrival, not at the read
        assert now - most - 1e-3 <= t <= now - least + 1e-3


def test_datagrams_scale_the_age_to_the_runner_clock() -> None:
    got, now, least, most = _read_late(4.0)
    for _, t in got:  # 50 ms real = 200 ms of a 4x clock
        assert now - 4 * most - 1e-3 <= t <= now - 4 * least + 1e-3
        assert t <= now - 4 * 0.049 + 1e-3


def test_datagrams_bind_error_leaves_no_socket() -> None:
    first = Datagrams("127.0.0.1", 0)
    try:
        with pytest.raises(OSError):
            Datagrams("127.0.0.1", first.sock.getsockname()[1])
    finally:
        first.close()


@pytest.mark.parametrize(
    ("deadline", "arrived", "expected"),
    [
        (1.0 + PHASE_LEAD, 1.0 - PERIOD, 0.0),  # already in phase
        (1.0 + PHASE_LEAD + 0.0001, 1.0 - PERIOD, -0.0001),  # a little late: all of it
        (1.0 + PHASE_LEAD - 0.00005, 1.0 - PERIOD, 0.00005),
        (1.0 + PHASE_LEAD + 0.005, 1.0 - PERIOD, -PHASE_SLEW),  # far: the slew limit
        (1.0 + PHASE_LEAD - 0.005, 1.0 - PERIOD, PHASE_SLEW),
        (1.0 + PHASE_LEAD + 0.0001, 1.0 - 3 * PERIOD, -0.0001),  # an older arrival, same phase
    ],
)
def test_phase_correction(deadline: float, arrived: float, expected: float) -> None:
    assert corr(deadline, arrived) == pytest.approx(expected, abs=1e-9)


def test_phase_converges_and_the_rate_stays() -> None:
    # Packets every 20 ms at phase 0; steps start 9 ms after them: they drift to PHASE_LEAD.
    deadline, steps = 0.009, []
    for k in range(200):
        arrived = k * PERIOD
        deadline += PERIOD
        c = corr(deadline, arrived)
        assert abs(c) <= PHASE_SLEW
        deadline += c
        steps.append(deadline)
    assert (steps[-1] - 199 * PERIOD) % PERIOD == pytest.approx(PHASE_LEAD, abs=1e-6)
    gaps = [b - a for a, b in itertools.pairwise(steps)]
    assert min(gaps) >= PERIOD - PHASE_SLEW - 1e-12 and max(gaps) <= PERIOD + PHASE_SLEW + 1e-12


def test_serial_link_reads_and_writes_the_pty_descriptor() -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    link = SerialLink(os.ttyname(slave), 115200)
    try:
        assert link.maintain(0.0)
        assert link.poll() == b""  # idle: empty, still open
        assert link.is_open
        os.write(master, b"telemetry\x00")
        time.sleep(0.02)
        assert link.poll() == b"telemetry\x00"
        assert link.write(b"drive\x00") is True
        time.sleep(0.02)
        assert os.read(master, 100) == b"drive\x00"
        os.close(master)
        master = -1
        assert link.poll() is None  # the other end gone: ready yet empty (a hang-up)
        assert not link.is_open and link.losses == 1 and "no data" in link.last_error
    finally:
        link.close()
        os.close(slave)
        if master >= 0:
            os.close(master)


def test_latency_trace_rows(tmp_path: Path) -> None:
    tr = LatencyTrace(tmp_path / "cav-7.csv")
    tr.drive(40)  # no new pose: nothing
    tr.pose(1.25, 2.5, 7.5)
    tr.drive(41)  # the first DRIVE after the pose
    tr.drive(42)  # the pose is already used
    tr.close()
    lines = (tmp_path / "cav-7.csv").read_text().splitlines()
    assert lines[0] == "seq,x,y,t_write,t_packet"
    assert len(lines) == 2 and lines[1].startswith("41,1.250000,2.500000,")
    assert lines[1].endswith(",7.500000")


def test_last_seq_is_the_steps_drive_frame() -> None:
    """The trace names a DRIVE by ``core.last_seq``: the seq of the last frame a step wrote,
    handshake frames (HELLO at link-up) before it included."""
    core = CavCore(7, straight_route())
    dec = FrameDecoder()
    assert [f.msg for f in dec.feed(core.link_up(0.0))] == [Hello()]
    with_hello = 0
    for k in range(30):  # HELLO is resent every 0.2 s while the Nano does not answer
        frames = dec.feed(core.step(0.02 * (k + 1)).serial)
        assert isinstance(frames[-1].msg, Drive) and frames[-1].seq == core.last_seq
        with_hello += [type(f.msg) for f in frames] == [Hello, Drive]
    assert with_hello == 2  # at 0.2 s and 0.4 s
    assert dec.rejected == dict.fromkeys(dec.rejected, 0)


def test_latency_trace_is_off_unless_asked(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("UDSSC_LATENCY_TRACE", raising=False)
    assert LatencyTrace.from_env(3) is None
    monkeypatch.setenv("UDSSC_LATENCY_TRACE", str(tmp_path))
    tr = LatencyTrace.from_env(3)
    assert tr is not None and tr.path == tmp_path / "cav-3.csv"
