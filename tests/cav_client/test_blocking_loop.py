"""The udssc-cav process's own loop (no event loop, time.sleep between steps): READY, WATCHDOG and
STOPPING to systemd, one DRIVE frame per step on a real pty, and SIGINT ending it like SIGTERM
with the BRAKE frame last."""

from __future__ import annotations

import contextlib
import itertools
import os
import select
import signal
import socket
import subprocess
import sys
import time
import tty
from pathlib import Path

from arduino_proto import Drive, DriveFlags, FrameDecoder, Hello

from .realtime import free_udp_port, write_config

UDSSC_CAV = Path(sys.executable).parent / "udssc-cav"


def _pump(
    notify: socket.socket, master: int, got: list[bytes], wire: bytearray, until: float
) -> None:
    """Collect notifications and the bytes the client writes to the pty until ``until``."""
    while (left := until - time.monotonic()) > 0:
        ready, _, _ = select.select([notify, master], [], [], left)
        if notify in ready:
            got.append(notify.recv(256))
        if master in ready:
            with contextlib.suppress(OSError):
                wire += os.read(master, 4096)


def test_the_process_loop_notifies_drives_and_stops_on_sigint(tmp_path: Path) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify_path = tmp_path / "notify"
    notify.bind(str(notify_path))
    cfg = write_config(tmp_path, os.ttyname(slave), free_udp_port(), free_udp_port())
    env = dict(os.environ, NOTIFY_SOCKET=str(notify_path), WATCHDOG_USEC="400000")
    env.pop("WATCHDOG_PID", None)
    proc = subprocess.Popen(
        [str(UDSSC_CAV), "--config", str(cfg)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    got: list[bytes] = []
    wire = bytearray()
    try:
        deadline = time.monotonic() + 30.0
        while b"READY=1" not in got and time.monotonic() < deadline:
            _pump(notify, master, got, wire, time.monotonic() + 0.1)
        assert b"READY=1" in got, got
        # Until a few watchdog pings have come (every 0.2 s: half of WatchdogSec).
        while got.count(b"WATCHDOG=1") < 3 and time.monotonic() < deadline:
            _pump(notify, master, got, wire, time.monotonic() + 0.1)
        assert got.count(b"WATCHDOG=1") >= 3, got
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        _pump(notify, master, got, wire, time.monotonic() + 0.2)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        notify.close()
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, err
    assert got[0] == b"READY=1" and got[-1] == b"STOPPING=1"
    assert '"event": "stopped"' in err and '"brake_sent": true' in err
    frames = FrameDecoder().feed(bytes(wire))
    assert isinstance(frames[0].msg, Hello)  # the handshake starts the link
    drives = [f for f in frames if isinstance(f.msg, Drive)]
    assert len(drives) >= 10
    # One DRIVE per step, numbered on with the client's sequence: nothing dropped or doubled
    # between steps (HELLO resends take numbers of their own).
    seqs = [f.seq for f in frames]
    assert all((b - a) & 0xFFFF == 1 for a, b in itertools.pairwise(seqs))
    # No Nano answered: never enabled, and the shutdown BRAKE is the last frame written.
    assert all(not f.msg.flags & DriveFlags.ENABLE for f in drives)
    assert frames[-1].msg == Drive(0, 0, int(DriveFlags.BRAKE))
