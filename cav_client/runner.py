"""The thin runner around CavCore: the UDP socket, the Nano's serial port (polled, never
blocking, reopened after a USB unplug), the 50 Hz loop on absolute deadlines, the logs, sd_notify.
The loop runs blocking in the udssc-cav process (``run_blocking``) or as a coroutine beside other
tasks (``run``, the tests); both run the same step.

The process wakes once per 20 ms step and does all its I/O then: the datagrams that arrived
since the last step are read from the socket with the kernel's receive time (so each keeps the
stamp it would have had if it had been read on arrival), then the serial bytes with one read()
on the port's descriptor. On a loaded Pi every wakeup costs far more than the work it does.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import importlib
import os
import select
import socket
import struct
import termios
import time
from collections.abc import Awaitable, Callable
from typing import Any, Protocol

import serial
import structlog

from cav_client import native
from cav_client.config import CavConfig
from cav_client.core import CavCore
from cav_client.csvlog import RunLog
from cav_client.estimator import PoseEstimator
from cav_client.latency_trace import LatencyTrace
from cav_client.report import StateChange
from cityspec.errors import UdsscError
from cityspec.sdnotify import Notifier

PERIOD = 0.02
"""s, the control period (50 Hz)"""
REOPEN_S = 0.5
"""s, between attempts to reopen a lost serial port"""
READ_CHUNK = 4096
"""bytes, the most read from the port per poll"""
DATAGRAM_MAX = 4096
"""bytes, the largest datagram read (a longer one is truncated, then rejected by the decoder)"""
STAMP_MAX_AGE_S = 1.0
"""s, a kernel receive stamp older than this (or in the future: the wall clock was stepped) is
not trusted; the datagram is stamped with the read time instead"""
# Linux's SO_TIMESTAMPNS (socket.h; the same value on x86 and ARM), which Python does not name:
# each datagram carries its receive time as a struct timespec of two C longs.
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_TIMESTAMPNS = struct.Struct("@ll")
PHASE_LEAD = 0.003
"""s, where the step sits after the mainframe's packet arrives: late enough for its usual jitter,
early enough that a pose waits at most this long for the step that uses it"""
PHASE_SLEW = 0.0002
"""s, the most one step's deadline moves toward that phase (1 % of the period)"""


def phase_correction(next_deadline: float, arrived: float) -> float:
    """s to add to ``next_deadline`` so the steps drift toward PHASE_LEAD after the packets'
    arrivals (``arrived``: the latest one), at most PHASE_SLEW per step. The rate stays 50 Hz:
    only the phase moves, so a fresh pose is used within a few ms instead of up to a period."""
    err = (arrived + PERIOD + PHASE_LEAD - next_deadline + PERIOD / 2) % PERIOD - PERIOD / 2
    return max(-PHASE_SLEW, min(PHASE_SLEW, err))


# What a vanished port raises: pyserial's own errors, the OS's, termios's (tcdrain on a pty whose
# other end closed is termios.error EIO, not an OSError), and a port object pyserial half closed.
PORT_ERRORS = (serial.SerialException, OSError, termios.error, TypeError, AttributeError)

log = structlog.get_logger("udssc-cav")


def _register_url_handlers(url: str) -> None:
    if url.startswith("emu://"):
        try:
            importlib.import_module("arduino_proto.urlhandler")
        except ImportError as exc:
            raise UdsscError(f"emu:// needs arduino_proto.urlhandler: {exc}") from None


class SerialLink:
    """A pyserial port used without blocking: ``poll`` reads what is there, ``write`` never
    waits. Any error closes the port; ``maintain`` reopens it every REOPEN_S."""

    def __init__(self, url: str, baudrate: int) -> None:
        _register_url_handlers(url)
        self.url = url
        self.baudrate = baudrate
        self.port: Any = None
        self.opens = 0
        """count, successful opens"""
        self.losses = 0
        """count, times the open port failed and was closed"""
        self._next_try = -1.0
        self.missing = False
        """the last open failed because the device does not exist"""
        self._fd: int | None = None  # a real serial device or pty: read and written directly
        self.last_error = ""
        """what the port raised when it was last lost"""

    @property
    def is_open(self) -> bool:
        """True while the port is usable."""
        return self.port is not None

    def maintain(self, now: float) -> bool:
        """Try to (re)open when closed and due; True when the port has just opened."""
        if self.port is not None or now < self._next_try:
            return False
        self._next_try = now + REOPEN_S
        try:
            self.port = serial.serial_for_url(
                self.url, baudrate=self.baudrate, timeout=0, write_timeout=0
            )
        except (serial.SerialException, OSError, ValueError) as err:
            self.port = None
            self.missing = getattr(err, "errno", None) == errno.ENOENT
            return False
        self.missing = False
        fd = getattr(self.port, "fd", None)
        if isinstance(self.port, serial.Serial) and isinstance(fd, int):
            # pyserial's read() costs a select(), a timeout object and a copy on every call;
            # one non-blocking read() on the descriptor does the same job.
            os.set_blocking(fd, False)
            self._fd = fd
        self.opens += 1
        return True

    def poll(self) -> bytes | None:
        """The bytes waiting on the port (maybe empty); None when the port has just failed."""
        if self.port is None:
            return b""
        if self._fd is not None:
            try:
                data = os.read(self._fd, READ_CHUNK)
            except BlockingIOError:
                return b""
            except OSError as err:
                self._lost(err)
                return None
            if not data and select.select([self._fd], [], [], 0)[0]:
                # A tty in raw mode reads as empty when idle. Bytes may have come since: read
                # again; ready yet still empty is pyserial's sign of a device gone (unplugged).
                try:
                    data = os.read(self._fd, READ_CHUNK)
                except BlockingIOError:
                    return b""
                except OSError as err:
                    self._lost(err)
                    return None
                if not data:
                    self._lost(serial.SerialException("the port is ready but returned no data"))
                    return None
            return data
        try:
            return bytes(self.port.read(READ_CHUNK))
        except PORT_ERRORS as err:
            self._lost(err)
            return None

    def write(self, data: bytes) -> bool:
        """Queue ``data``; False (and the port closed) on an error. A full buffer drops it."""
        if self.port is None:
            return False
        if self._fd is not None:
            try:
                os.write(self._fd, data)
            except BlockingIOError:
                return True
            except OSError as err:
                self._lost(err)
                return False
            return True
        try:
            self.port.write(data)
        except serial.SerialTimeoutException:
            return True
        except PORT_ERRORS as err:
            self._lost(err)
            return False
        return True

    def drain(self) -> bool:
        """Wait until what was written has left; False (and the port closed) on an error."""
        if self.port is None:
            return False
        try:
            self.port.flush()
        except PORT_ERRORS as err:
            self._lost(err)
            return False
        return True

    def _lost(self, err: BaseException) -> None:
        self.losses += 1
        self.last_error = f"{type(err).__name__}: {err}"
        self.close()

    def close(self) -> None:
        """Close the port (idempotent)."""
        port, self.port = self.port, None
        self._fd = None
        if port is not None:
            with contextlib.suppress(*PORT_ERRORS):
                port.close()


class PacketSink(Protocol):
    """What ``Datagrams.receive`` feeds: CavCore (the tests use a recorder)."""

    estimator: PoseEstimator

    def packet(self, data: bytes, now: float) -> None:
        """A datagram received at ``now`` (s, runner clock)."""


class Datagrams:
    """The client's UDP socket, non-blocking, read once per step: ``receive`` hands each waiting
    datagram to the core stamped with its kernel receive time on the runner's clock."""

    def __init__(self, host: str, port: int, scale: float = 1.0) -> None:
        """``scale``: runner-clock seconds per real second (the time base's scale)."""
        self.scale = scale
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setblocking(False)
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self.sock.bind((host, port))
        except BaseException:
            self.sock.close()
            raise
        self._anc = socket.CMSG_SPACE(_TIMESTAMPNS.size)
        # Readiness from poll(0) rather than reading until EAGAIN: an empty recvmsg raises, and
        # building that exception costs more than the poll on every step.
        self._poller = select.poll()
        self._poller.register(self.sock.fileno(), select.POLLIN)

    def receive(self, core: PacketSink, now: float, trace: LatencyTrace | None = None) -> None:
        """Every datagram waiting, to ``core.packet`` (``now``: the runner clock, read now)."""
        waiting = self._poller.poll
        if not waiting(0):
            return
        wall = time.time()
        sock = self.sock
        while True:
            try:
                data, anc, _flags, _addr = sock.recvmsg(DATAGRAM_MAX, self._anc)
            except BlockingIOError:
                return
            except OSError:  # an ICMP error from an earlier send, reported once: go on
                continue
            t = now
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                    sec, nsec = _TIMESTAMPNS.unpack_from(payload)
                    age = (wall - sec - nsec * 1e-9) * self.scale
                    if 0.0 <= age <= STAMP_MAX_AGE_S:
                        t = now - age
            if trace is None:
                core.packet(data, t)
            else:
                est = core.estimator
                before = est.t_meas
                core.packet(data, t)
                if est.t_meas != before:
                    trace.pose(est.x, est.y, t)
            if not waiting(0):
                return

    def sendto(self, data: bytes, dest: tuple[str, int]) -> None:
        """Send, never blocking; an unreachable host or a full buffer loses the datagram."""
        with contextlib.suppress(OSError):
            self.sock.sendto(data, dest)

    def close(self) -> None:
        """Close the socket (idempotent)."""
        self.sock.close()


class CavRunner:
    """Runs one car until ``stop`` is set; then BRAKE to the Nano, logs closed, sockets closed."""

    def __init__(
        self,
        cfg: CavConfig,
        core: CavCore,
        runlog: RunLog,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], Awaitable[None]] = asyncio.sleep,
        notifier: Notifier | None = None,
        clock_scale: float = 1.0,
    ) -> None:
        """``clock`` and ``sleep`` share one time base (cityspec.timebase for a faster demo);
        ``clock_scale`` is its seconds per real second."""
        self.cfg = cfg
        self.core = core
        self.runlog = runlog
        self.clock = clock
        self.sleep = sleep
        self.clock_scale = clock_scale
        self.notifier = notifier if notifier is not None else Notifier()
        self.link = SerialLink(cfg.serial.url, cfg.serial.baudrate)
        self.stop = asyncio.Event()
        self.steps = 0
        """count, control steps run"""
        self.late_max = 0.0
        """s, the worst lateness of a step against its deadline"""
        self.trace = LatencyTrace.from_env(core.vehicle_id)
        """the capture → DRIVE trace, when UDSSC_LATENCY_TRACE asks for it"""
        # the loop's bookkeeping, set by _open
        self._dest = (cfg.mainframe.host, cfg.mainframe.port)
        self._wd_period = 1.0
        self._next_wd = 0.0
        self._deadline = 0.0
        self._last_packet = core.last_packet

    def request_stop(self) -> None:
        """Ask the loop to end (the SIGTERM handler)."""
        self.stop.set()

    async def run(self) -> int:
        """The 50 Hz loop as a coroutine (tests run it beside fake peers); returns 0."""
        transport = self._open()
        try:
            while not self.stop.is_set():
                await self.sleep(self._cycle(transport))
        finally:
            self.notifier.notify("STOPPING=1")
            self.shutdown(transport)
        return 0

    def run_blocking(self) -> int:
        """The same loop without an event loop, sleeping in time.sleep between steps: the
        process's own loop (udssc-cav); an asyncio loop making the same system calls at 50 Hz
        costs nearly twice the CPU (bench_realtime's floor). It sleeps ``delay / clock_scale``
        real seconds (``sleep`` is not used). A signal handler that calls ``request_stop`` ends
        it within one period. Returns 0."""
        transport = self._open()
        sleep, scale, stop = time.sleep, self.clock_scale, self.stop
        try:
            while not stop.is_set():
                delay = self._cycle(transport)
                if delay > 0.0:
                    sleep(delay / scale)
        finally:
            self.notifier.notify("STOPPING=1")
            self.shutdown(transport)
        return 0

    def _open(self) -> Datagrams:
        """The socket bound, the start logged, READY=1; the loop's bookkeeping reset."""
        host, port = self.cfg.listen.host, self.cfg.listen.port
        try:
            transport = Datagrams(host, port, self.clock_scale)
        except OSError as err:  # a runtime failure (exit 1), naming the address
            why = f"listen: cannot listen on {host}:{port}: {err.strerror or err}"
            raise OSError(err.errno, why) from None
        if self.core.receiver.keys is None:
            log.warning("insecure", vehicle=self.core.vehicle_id,
                        detail="INSECURE: no key_file; trajectory packets are not "
                        "authenticated and anyone on the network can drive this car")  # fmt: skip
        self._dest = dest = (self.cfg.mainframe.host, self.cfg.mainframe.port)
        self._wd_period = self.notifier.watchdog_interval_s or 1.0
        self._next_wd = 0.0
        log.debug("config", file=str(self.cfg.file), mainframe=f"{dest[0]}:{dest[1]}",
                  listen=f"{self.cfg.listen.host}:{self.cfg.listen.port}",
                  serial=self.cfg.serial.url, baudrate=self.cfg.serial.baudrate,
                  log_dir=str(self.cfg.log_dir), signed=self.cfg.key_file is not None)  # fmt: skip
        log.info("started", vehicle=self.core.vehicle_id, listen=self.cfg.listen.port,
                 serial=self.cfg.serial.url, log=str(self.runlog.path),
                 native=native.describe())  # fmt: skip
        self.notifier.notify("READY=1")
        self._deadline = self.clock()
        self._last_packet = self.core.last_packet
        return transport

    def _cycle(self, transport: Datagrams) -> float:
        """One step: the datagrams and serial bytes that came, the control step, its outputs
        written; returns s (runner clock, >= 0) to sleep until the next step's deadline."""
        core = self.core
        now = self.clock()
        transport.receive(core, now, self.trace)
        self._service_serial(now)
        out = core.step(now)
        self.steps += 1
        if self.link.port is not None:
            self.link.write(out.serial)
            if self.trace is not None:
                self.trace.drive(core.last_seq)
        if out.status is not None:
            # The mainframe host unreachable: keep driving, keep logging.
            transport.sendto(out.status, self._dest)
            info = core.car_info(now)
            if info is not None:
                transport.sendto(info, self._dest)
        if out.log is not None:
            self.runlog.row(out.log, now)
        for ch in out.changes:
            self.runlog.event(ch)
            log.info("state", t=round(ch.t, 3), old=ch.old, new=ch.new, why=ch.why,
                     conditions=ch.conditions, error=core.error.name)  # fmt: skip
        if out.reason is not None:
            self.runlog.event(out.reason)
            log.info("reason", t=round(out.reason.t, 3), state=out.reason.new,
                     why=out.reason.why, conditions=out.reason.conditions)  # fmt: skip
        if core.link_events:
            self._log_link_events()
        if now >= self._next_wd:
            self._next_wd = now + self._wd_period
            self.notifier.notify("WATCHDOG=1")
        deadline = self._deadline + PERIOD
        if core.last_packet != self._last_packet:
            self._last_packet = last_packet = core.last_packet
            deadline += phase_correction(deadline, last_packet)
        delay = deadline - self.clock()
        if delay < 0.0:
            core.overruns += 1
            self.late_max = max(self.late_max, -delay)
            if delay < -PERIOD:  # far behind: skip the lost ticks, keep the phase
                deadline += PERIOD * int(-delay / PERIOD)
            delay = 0.0
        self._deadline = deadline
        return delay

    def _log_link_events(self) -> None:
        """The Nano handshake's phase changes: in the events CSV and the journal."""
        for ch in self.core.link_events:
            self.runlog.event(ch)
            if "ready" in ch.why or "hello" in ch.why or "configure:" in ch.why:
                log.info("nano_link", t=round(ch.t, 3), why=ch.why)
            else:
                log.warning("nano_link", t=round(ch.t, 3), why=ch.why)
        self.core.link_events.clear()

    def _service_serial(self, now: float) -> None:
        link = self.link
        if link.port is None and not self._reopen(now):
            return
        data = link.poll()
        if data is None:
            log.warning("serial_lost", url=link.url, losses=link.losses)
            self.core.link_down(now)
        elif data:
            self.core.serial_in(data, now)

    def _reopen(self, now: float) -> bool:
        """The port closed: try to open it when due; True when it is open now."""
        link = self.link
        core = self.core
        core.serial_port = link.url
        was_missing = core.serial_missing
        if link.maintain(now):
            log.info("serial_open", url=link.url, opens=link.opens)
            link.write(self.core.link_up(now))
        # Only maintain() changes these, and only while the port is closed.
        core.serial_missing = link.missing and not link.is_open
        if core.serial_missing and not was_missing:
            log.warning("serial_missing", url=link.url, detail="the device does not exist")
        return link.is_open

    def shutdown(self, transport: Datagrams | None = None) -> None:
        """Motor to zero (a BRAKE frame), logs flushed and closed, port and socket closed. A
        port that has gone (USB unplugged, the pty's other end closed) cannot take the BRAKE:
        that is logged as an event (the Nano's own watchdog stops the motor) and the exit stays
        clean."""
        was_open = self.link.is_open
        delivered = self.link.write(self.core.brake_frame()) and self.link.drain()
        if not delivered:
            why = f"port lost ({self.link.last_error})" if was_open else "port not open"
            self._brake_not_sent(why)
        self.link.close()
        self.runlog.close()
        if self.trace is not None:
            with contextlib.suppress(OSError):
                self.trace.close()
        if transport is not None:
            transport.close()
        self.notifier.close()
        log.info("stopped", brake_sent=delivered, steps=self.steps, overruns=self.core.overruns,
                 late_max_ms=round(self.late_max * 1e3, 2))  # fmt: skip

    def _brake_not_sent(self, why: str) -> None:
        now = self.clock()
        state = self.core.state.name
        self.runlog.event(
            StateChange(
                self.core.experiment_time(now), state, state, f"shutdown BRAKE not sent: {why}", ""
            )
        )
        log.warning("brake_not_sent", url=self.link.url, why=why, losses=self.link.losses)
