"""The asyncio daemon around MainframeCore: the 50 Hz scheduler, the UDP socket, the pose source,
the control socket, signals, logs and sd_notify. All decisions live in the core."""

from __future__ import annotations

import asyncio
import contextlib
import signal
import socket
import stat
import time
from collections import Counter
from collections.abc import Awaitable, Callable
from typing import Any

from cityspec.errors import UdsscError
from cityspec.sdnotify import Notifier
from cityspec.wire import MAX_PACKET, Status
from mainframe.commands import command, peer_name, safe_command
from mainframe.config import MainframeConfig
from mainframe.control import (
    BACKLOG,
    MAX_REQUEST,
    check_socket_dir,
    error_reply,
    handle_line,
    listening_socket,
)
from mainframe.core import MainframeCore
from mainframe.lateness import Lateness
from mainframe.logs import EventLog, PoseLog, StatusLog
from mainframe.mocap_udp import NatNetSource
from mainframe.observe import LiveFleet, Observers
from mainframe.observer_setup import open_observers
from mainframe.poses import DataStreamSource, PoseSource, SimulatedPoseSource, ViconUdpSource
from mainframe.supervisor import fleet_for

_MAX_CATCH_UP = 10  # ticks of lateness made up by sending back to back; beyond that, skipped
_RECV_BATCH = 512  # datagrams drained per readable event, so a flood cannot starve the ticks


def make_pose_source(cfg: MainframeConfig) -> PoseSource:
    ps = cfg.pose_source
    names = ps.name_map([c.vehicle_id for c in cfg.cavs])
    m = ps.mocap
    if ps.type == "vicon_udp":
        return ViconUdpSource(
            ps.bind,
            names,
            ports=m.ports,
            sources=m.sources,
            clock=m.clock,
            frame=m.frame,
            interface=ps.interface,
        )
    if ps.type == "natnet":
        return NatNetSource(
            ps.bind, names, version=m.natnet_version, up=m.up_axis, group=m.multicast,
            sources=m.sources, clock=m.clock, frame=m.frame, interface=ps.interface,
        )  # fmt: skip
    if ps.type == "datastream":
        return DataStreamSource(ps.server, names)
    return SimulatedPoseSource()


class MainframeDaemon:
    def __init__(
        self,
        cfg: MainframeConfig,
        *,
        pose_source: PoseSource | None = None,
        echo_logs: bool = True,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], Awaitable[None]] = asyncio.sleep,
        wall_us: Callable[[], int] = lambda: time.time_ns() // 1000,
        environ: dict[str, str] | None = None,
    ) -> None:
        """``clock`` and ``sleep`` share one time base (cityspec.timebase for a faster demo)."""
        self.cfg = cfg
        self.clock, self.sleep, self.wall_us = clock, sleep, wall_us
        fleet = fleet_for(cfg.scenario, cfg.live) if cfg.supervise else None
        self.core = MainframeCore(cfg.cavs, cfg.core, fleet=fleet)
        self.pose_source = pose_source or make_pose_source(cfg)
        self.lateness = Lateness()
        self.send_counts: Counter[str] = Counter()
        self.notifier = Notifier(environ)
        self._echo = echo_logs
        self._stop_requested = False
        self._sock: socket.socket | None = None
        self._addresses: list[Any] = []
        self._server: asyncio.AbstractServer | None = None
        self._pose_log: PoseLog | None = None
        self._status_log: StatusLog | None = None
        self._events: EventLog | None = None
        self._links_up: set[int] = set()
        self._last_errors: dict[int, int] = {}
        self._alarm_at: dict[tuple[int, str], float] = {}  # last warning per car, reason
        self.status_address: tuple[str, int] | None = None
        self.observers = Observers(LiveFleet(cfg.cavs))
        self.desk_url: str | None = None
        self.ready = asyncio.Event()

    # -- lifecycle ----------------------------------------------------------------------------

    def request_stop(self) -> None:
        """SIGTERM/SIGINT: stop every CAV, flush, exit."""
        self._stop_requested = True

    async def run(self) -> int:
        cfg = self.cfg
        loop = asyncio.get_running_loop()
        try:
            self._events = EventLog(cfg.log_dir, echo=self._echo)
            self._status_log = StatusLog(cfg.log_dir / "status.csv")
        except OSError as err:
            if self._events is not None:
                self._events.close()
            raise UdsscError(
                f"cannot write logs in {cfg.log_dir}: {err.strerror or err}",
                file=str(cfg.path),
                where="log_dir",
            ) from None
        log = self._events.log
        signals: list[signal.Signals] = []
        try:
            # First of all: a SIGTERM during start-up (after the control socket appears, say)
            # must end in the controlled stop, not in the default action.
            for sig in (signal.SIGTERM, signal.SIGINT):
                with contextlib.suppress(ValueError, RuntimeError):  # not the main thread
                    loop.add_signal_handler(sig, self.request_stop)
                    signals.append(sig)
            self._sock = self._open_udp()
            self._addresses = self._resolve(self._sock.family)
            loop.add_reader(self._sock.fileno(), self._on_readable)
            try:
                await self.pose_source.start(self._on_pose, self.clock)
            except UdsscError as err:  # name the config file the source came from
                if err.file is not None:
                    raise
                raise UdsscError(err.message, file=str(cfg.path), where=err.where) from None
            self._server = await self._open_control()
            shown = await self._open_observers(log)
            log.info(
                "ready",
                cavs=self.core.n,
                human=[c.vehicle_id for c in cfg.cavs if c.human],
                status=f"{self.status_address}",
                control=str(cfg.control_socket),
                pose_source=self.pose_source.name,
                horizon_samples=self.core.n_samples,
                rate_hz=cfg.core.rate_hz,
                **shown,
            )
            unsigned = [c.vehicle_id for c in cfg.cavs if c.key is None and not c.human]
            if unsigned:
                log.warning(
                    "insecure",
                    detail="INSECURE: packets of these CAVs are not authenticated; anyone on "
                    "the network can drive them (insecure: true in the config)",
                    vehicles=unsigned,
                )
            if getattr(self.pose_source, "sources", None) == frozenset():
                log.warning(
                    "mocap_any_sender",
                    message="pose_source.sources is not set: motion capture is accepted "
                    "from any address",
                )
            self.notifier.notify("READY=1")
            self.ready.set()
            await self._schedule(log)
            log.info(
                "stopped",
                **self.lateness.summary(),
                sent=dict(self.send_counts),
                status_rejected=dict(self.core.status_rejected),
            )
            return 0
        finally:
            self.notifier.notify("STOPPING=1")
            for sig in signals:
                loop.remove_signal_handler(sig)
            await self._close()

    def _resolve(self, family: int) -> list[Any]:
        """CAV addresses as numeric socket addresses, resolved once (a host name in sendto
        would be a DNS lookup per packet)."""
        out: list[Any] = []
        for i, cav in enumerate(self.cfg.cavs):
            if cav.address is None:  # human-driven: never sent a packet
                out.append(None)
                continue
            host, port = cav.address
            try:
                info = socket.getaddrinfo(host, port, family, socket.SOCK_DGRAM)
            except OSError as err:
                raise UdsscError(
                    f"cannot resolve {host}: {err}",
                    file=str(self.cfg.path),
                    where=f"cavs[{i}].address",
                ) from None
            out.append(info[0][4])
        return out

    def _open_udp(self) -> socket.socket:
        host, port = self.cfg.status_bind
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(fam, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            # Room for one tick of 2,000 packets even if the kernel drains slowly.
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.bind((host, port))
        except OSError as err:
            sock.close()
            raise UdsscError(
                f"cannot bind {host}:{port}: {err.strerror}",
                file=str(self.cfg.path),
                where="status_bind",
            ) from None
        self.status_address = sock.getsockname()[:2]
        return sock

    async def _open_control(self) -> asyncio.AbstractServer:
        path = self.cfg.control_socket
        check_socket_dir(path, str(self.cfg.path))
        if path.exists() or path.is_symlink():
            if not stat.S_ISSOCK(path.lstat().st_mode):
                raise UdsscError(
                    "exists and is not a socket",
                    file=str(self.cfg.path),
                    where=f"control_socket ({path})",
                )
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                probe.connect(str(path))
            except OSError:
                path.unlink()  # left over from a daemon that died
            else:
                raise UdsscError(
                    "another mainframe daemon is listening there",
                    file=str(self.cfg.path),
                    where=f"control_socket ({path})",
                )
            finally:
                probe.close()
        try:
            sock = listening_socket(path)
        except OSError as err:
            raise UdsscError(
                f"cannot listen: {err.strerror or err}",
                file=str(self.cfg.path),
                where=f"control_socket ({path})",
            ) from None
        return await asyncio.start_unix_server(
            self._on_control, sock=sock, limit=MAX_REQUEST + 1, backlog=BACKLOG
        )

    async def _close(self) -> None:
        loop = asyncio.get_running_loop()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
            with contextlib.suppress(OSError):
                self.cfg.control_socket.unlink()
        await self.observers.close()
        await self.pose_source.close()
        if self._sock is not None:
            loop.remove_reader(self._sock.fileno())
            self._sock.close()
            self._sock = None
        for f in (self._pose_log, self._status_log):
            if f is not None:
                f.close()
        if self._events is not None:
            self._events.close()
        self.notifier.close()

    # -- the 50 Hz scheduler ------------------------------------------------------------------

    async def _schedule(self, log: Any) -> None:
        period = 1.0 / self.cfg.core.rate_hz
        spin = self.cfg.spin_s
        work = 0.0  # s, CPU-bound time of the last tick (build + send)
        base = self.clock()
        k = 0
        stop_ticks_left: int | None = None
        wd = self.notifier.watchdog_interval_s
        next_wd = base
        next_flush = base + 1.0
        next_report = base + 10.0
        # Motion capture read right before each tick (mainframe.mocap_udp: the loop would serve
        # it only after the tick), so a tick sends the newest pose there is.
        drain = getattr(self.pose_source, "drain", None)
        while True:
            k += 1
            deadline = base + k * period
            # Sleep to just before the deadline, then spin: timers wake up late (epoll rounds
            # up to whole ms, and the kernel may not run us at once), the spin absorbs that at
            # a cost of at most spin_s per tick. A tick whose work takes half the period (a big
            # fleet) gets no spin: then the CPU is worth more than sub-ms precision.
            # Always yield once, so status packets and ctl are served even when ticks run late.
            delay = deadline - self.clock() - (spin if work < 0.5 * period else 0.0)
            await self.sleep(delay if delay > 0 else 0)
            while self.clock() < deadline:
                pass
            now = self.clock()
            late = now - deadline
            if late >= _MAX_CATCH_UP * period:
                # A long stall (suspend, swap): skip the missed ticks rather than burst stale
                # packets. Shorter delays are caught up (the next deadlines are already due),
                # which keeps the average at exactly rate_hz.
                missed = int(late // period)
                k += missed
                self.lateness.skipped += missed
                deadline += missed * period
                late = now - deadline
            self.lateness.add(late)
            if self._stop_requested and stop_ticks_left is None:
                res = self.core.command(deadline, "stop")
                log.info("shutdown", state=res.state, stop_burst=self.cfg.stop_burst)
                stop_ticks_left = self.cfg.stop_burst
            if drain is not None:
                drain()
            out = self.core.tick(deadline, self.wall_us())
            self._send(out, log)
            self.observers.on_tick(deadline, self.core.experiment_time(deadline), out)
            work = self.clock() - now
            if stop_ticks_left is not None:
                stop_ticks_left -= 1
                if stop_ticks_left <= 0:
                    return
            if wd is not None and now >= next_wd:
                self.notifier.notify("WATCHDOG=1")
                next_wd = now + wd
            if now >= next_flush:
                next_flush = now + 1.0
                self._housekeeping(now, log)
            if now >= next_report:
                next_report = now + 10.0
                log.info(
                    "tick_report",
                    **self.lateness.summary(),
                    sent=dict(self.send_counts),
                    status_accepted=self.core.status_accepted,
                    status_rejected=dict(self.core.status_rejected),
                    poses=self.pose_source.stats(),
                )

    def _send(self, out: Any, log: Any) -> None:
        sock = self._sock
        assert sock is not None
        sendto = sock.sendto
        ok = dropped = errors = 0
        for pkt, addr in zip(out.packets, self._addresses, strict=True):
            if addr is None:
                continue
            try:
                sendto(pkt, addr)
                ok += 1
            except BlockingIOError:
                dropped += 1
            except OSError:
                errors += 1
        self.send_counts["sent"] += ok
        if dropped:
            self.send_counts["dropped_buffer_full"] += dropped
        if errors:
            self.send_counts["errors"] += errors
        if out.started:
            self._open_pose_log()
            log.info("experiment_started", epoch=self.core.epoch)

    def _open_pose_log(self) -> None:
        path = self.cfg.log_dir / "poses.csv"
        if self._pose_log is not None:
            self._pose_log.close()
        if path.exists() and self.core.epoch > 1:
            path.rename(self.cfg.log_dir / f"poses-epoch{self.core.epoch - 1}.csv")
        self._pose_log = PoseLog(path)

    def _housekeeping(self, now: float, log: Any) -> None:
        for f in (self._pose_log, self._status_log, self._events):
            if f is not None:
                f.flush()
        self.observers.flush()
        timeout = self.cfg.core.link_timeout_s
        for link in self.core.links:
            up = link.alive(now, timeout)
            if up and link.vehicle_id not in self._links_up:
                self._links_up.add(link.vehicle_id)
                log.info("link_up", vehicle=link.vehicle_id)
                self.observers.on_event(now, "info", "link_up", f"car {link.vehicle_id}")
            elif not up and link.vehicle_id in self._links_up:
                self._links_up.discard(link.vehicle_id)
                log.warning("link_down", vehicle=link.vehicle_id)
                self.observers.on_event(now, "warning", "link_down", f"car {link.vehicle_id}")

    # -- inputs -------------------------------------------------------------------------------

    def _on_readable(self) -> None:
        sock = self._sock
        if sock is None:
            return
        for _ in range(_RECV_BATCH):
            try:
                data = sock.recv(2 * MAX_PACKET)  # longer datagrams arrive cut, still oversize
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.core.status_rejected["socket_error"] += 1
                return
            now = self.clock()
            st = self.core.on_status(now, data)
            if st is not None:
                self.observers.on_status(now, self.core.experiment_time(now), st)
            if st is not None and self._status_log is not None:
                self._status_log.write(self.core.experiment_time(now), st)
                self._log_status_error(st)

    def _log_status_error(self, st: Status) -> None:
        # One event per change of a CAV's failsafe cause, not one per status packet.
        if self._last_errors.get(st.vehicle_id, 0) != st.error and self._events is not None:
            self._events.log.warning(
                "cav_error",
                vehicle=st.vehicle_id,
                error=st.error.name.lower(),
                mode=st.mode.name.lower(),
            )
            self.observers.on_event(
                self.clock(),
                "warning",
                "cav_error",
                f"car {st.vehicle_id}: {st.error.name.lower()}",
            )
        self._last_errors[st.vehicle_id] = int(st.error)

    def _on_pose(self, now: float, vehicle_id: int, x: float, y: float, theta: float) -> None:
        core = self.core
        if core.on_pose(now, vehicle_id, x, y, theta):
            t = core.experiment_time(now)
            self.observers.on_pose(now, t, vehicle_id, x, y, theta)
            if t is not None and self._pose_log is not None:
                self._pose_log.write(t, vehicle_id, x, y, theta)
        elif core.last_pose_reject is not None:
            self._pose_alarm(core.last_pose_reject, x, y, theta)
            core.last_pose_reject = None

    def _pose_alarm(self, what: tuple[int, str, int], x: float, y: float, theta: float) -> None:
        # An implausible pose: one warning per car and reason a second, with the count so far.
        now = self.clock()
        vid, reason, count = what
        if self._events is None or now - self._alarm_at.get((vid, reason), -1e9) < 1.0:
            return
        self._alarm_at[(vid, reason)] = now
        self._events.log.warning(
            "pose_implausible", vehicle=vid, reason=reason, count=count,
            x=f"{x:.4g}", y=f"{y:.4g}", theta=f"{theta:.4g}",
        )  # fmt: skip

    async def _on_control(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            try:
                line = await asyncio.wait_for(reader.readline(), 5.0)
            except TimeoutError:
                reply = error_reply("no complete request line within 5 s")
            except ValueError:  # no newline within the reader's limit
                reply = error_reply(f"request longer than {MAX_REQUEST} bytes")
            else:
                origin = peer_name(writer)
                reply = handle_line(line, lambda cmd: self._safe_command(cmd, origin))
            writer.write(reply)
            await writer.drain()
        except ConnectionError:
            pass
        finally:
            writer.close()
            with contextlib.suppress(ConnectionError):
                await writer.wait_closed()

    def _safe_command(self, cmd: str, origin: str = "ctl") -> dict[str, Any]:
        return safe_command(self, cmd, origin)

    def _command(self, cmd: str, origin: str = "ctl") -> dict[str, Any]:
        return command(self, cmd, origin)

    @property
    def events(self) -> EventLog | None:
        """The event log while the daemon runs."""
        return self._events

    async def _open_observers(self, log: Any) -> dict[str, Any]:
        return await open_observers(self, log)
