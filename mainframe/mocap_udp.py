"""Motion capture over UDP (Vicon Tracker's object stream, OptiTrack NatNet): one receiver, one
decoder per protocol.

``receive(data, addr, now)`` is the sans-IO core: it drops datagrams from addresses that are not
the configured capture hosts, decodes, stamps every object with its frame's capture time
(mainframe.frameclock, from the frame number, never from the arrival), maps it to the map frame
(mainframe.pose_frame) and hands (capture time, vehicle id, x, y, θ) to the sink. The asyncio
part only binds the sockets (one port, a run of ports for Tracker's "Object Per Port", or a
multicast group) and calls ``receive``.
"""

from __future__ import annotations

import abc
import asyncio
import ipaddress
import socket
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from cityspec.errors import UdsscError
from mainframe.frameclock import FrameClock, FrameClockSettings
from mainframe.natnet import NatNetDecoder
from mainframe.pose_frame import PoseFrame
from mainframe.vicon import ViconDecoder

PoseSink = Callable[[float, int, float, float, float], None]
Clock = Callable[[], float]


@dataclass(frozen=True)
class MocapBody:
    """One tracked object of a decoded frame, in the capture frame."""

    name: str
    """object name (Vicon) or streaming id as text (NatNet)"""
    x: float
    """m"""
    y: float
    """m"""
    theta: float
    """rad, rotation about the vertical axis"""
    occluded: bool
    """True when the capture system did not see it in this frame"""


DRAIN_MAX = 256
"""datagrams read per socket by one ``drain`` (seconds of a backlog are left to the loop)"""
DATAGRAM_MAX = 65535
"""bytes, the longest datagram read by ``drain``"""

Decoded = tuple[int, list[MocapBody]]
"""(frame number, bodies), or None for a datagram that does not decode (counted by the decoder)"""


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, src: MocapUdpSource) -> None:
        self.src = src

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.src.feed(data, addr)


class MocapUdpSource(abc.ABC):
    """The shared receiver; subclasses give ``name`` and ``decode``."""

    name = "mocap_udp"

    def __init__(
        self,
        bind: tuple[str, int],
        names: dict[str, int],
        *,
        ports: int = 1,
        sources: Iterable[str] = (),
        group: str | None = None,
        clock: FrameClockSettings | None = None,
        frame: PoseFrame | None = None,
        interface: str | None = None,
    ) -> None:
        """``interface``: receive only datagrams that arrive on this network interface
        (SO_BINDTODEVICE), whatever addresses it shares with others."""
        self.bind = bind
        self.interface = interface
        self.ports = ports
        self.group = group
        self.names = dict(names)
        self.sources = frozenset(ipaddress.ip_address(s).compressed for s in sources)
        """accepted sender addresses; empty = any (the daemon logs a warning)"""
        self.frame = frame or PoseFrame()
        self.frameclock = FrameClock(clock)
        self.poses = 0
        self.unknown_names = 0
        self.occluded = 0
        self.unstamped = 0
        self.foreign: Counter[str] = Counter()
        self._sink: PoseSink | None = None
        self._clock: Clock | None = None
        self._transports: list[asyncio.DatagramTransport] = []
        self._socks: list[socket.socket] = []  # the transports' sockets, read by ``drain``

    @abc.abstractmethod
    def decode(self, data: bytes) -> Decoded | None:
        """One datagram → the frame it completes (or None: incomplete, or rejected)."""

    @abc.abstractmethod
    def decoder_stats(self) -> dict[str, Any]:
        """The decoder's counters for ``ctl status``."""

    async def start(self, sink: PoseSink, clock: Clock) -> None:
        self._sink, self._clock = sink, clock
        loop = asyncio.get_running_loop()
        host, port0 = self.bind
        try:
            for k in range(self.ports):
                sock = self._socket(host, port0 + k if port0 else 0)
                tr, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self), sock=sock)
                self._transports.append(tr)
                self._socks.append(sock)
        except UdsscError:
            await self.close()
            raise
        except OSError as err:
            await self.close()
            raise UdsscError(
                f"cannot bind the {self.name} listener on {host}:{port0}"
                f"{f'..{port0 + self.ports - 1}' if self.ports > 1 else ''}: "
                f"{err.strerror or err}"
            ) from None

    def _socket(self, host: str, port: int) -> socket.socket:
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(fam, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            # Room for seconds of a busy stream (19 objects in 256-byte blocks: 700 datagrams a
            # second), so a stalled daemon finds the frames late, not lost.
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            if self.interface is not None:
                try:
                    sock.setsockopt(
                        socket.SOL_SOCKET, socket.SO_BINDTODEVICE, self.interface.encode()
                    )
                except OSError as err:
                    raise UdsscError(
                        f"cannot listen on interface {self.interface!r}: {err.strerror or err}",
                        where="pose_source.interface",
                    ) from None
            if self.group is not None:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind(("", port))
                iface = socket.inet_aton(host if host not in ("", "0.0.0.0") else "0.0.0.0")
                mreq = socket.inet_aton(self.group) + iface
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
            else:
                sock.bind((host, port))
        except (OSError, UdsscError):
            sock.close()
            raise
        return sock

    @property
    def address(self) -> tuple[str, int]:
        """The first bound (host, port), useful when the config asked for port 0."""
        addr: tuple[str, int] = self._transports[0].get_extra_info("sockname")[:2]
        return addr

    @property
    def addresses(self) -> list[tuple[str, int]]:
        return [tr.get_extra_info("sockname")[:2] for tr in self._transports]

    def feed(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        """One datagram, as received now."""
        assert self._clock is not None
        self.receive(data, addr, self._clock())

    def drain(self) -> int:
        """Read every datagram already waiting, now, rather than when the event loop next gets
        to it: the mainframe calls this right before a tick, so the tick sends the newest
        captured pose (a loop that wakes a task for its tick serves the sockets only after the
        task has run). Returns the datagrams read; at most DRAIN_MAX per socket."""
        n = 0
        for sock in self._socks:
            for _ in range(DRAIN_MAX):
                try:
                    data, addr = sock.recvfrom(DATAGRAM_MAX)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # closed under us, or an ICMP error: the loop's reader reports it
                    break
                n += 1
                self.feed(data, addr)
        return n

    def receive(self, data: bytes, addr: tuple[str | Any, int], now: float) -> None:
        """One datagram from ``addr`` that arrived at ``now`` (s, monotonic)."""
        assert self._sink is not None
        if self.sources:
            try:
                host = ipaddress.ip_address(str(addr[0]).split("%", 1)[0])
                if isinstance(host, ipaddress.IPv6Address) and host.ipv4_mapped is not None:
                    host = host.ipv4_mapped
                known = host.compressed in self.sources
            except ValueError:
                known = False
            if not known:
                key = str(addr[0])
                # Bounded: a flood from spoofed addresses must not grow the table.
                self.foreign[key if key in self.foreign or len(self.foreign) < 64 else "other"] += 1
                return
        decoded = self.decode(data)
        if decoded is None:
            return
        frame_no, bodies = decoded
        stamp = self.frameclock.stamp(frame_no, now)
        if stamp is None:
            self.unstamped += len(bodies)
            return
        identity = self.frame.identity
        for b in bodies:
            vid = self.names.get(b.name)
            if vid is None:
                self.unknown_names += 1
            elif b.occluded:
                self.occluded += 1  # not a measurement: let the pose age out
            else:
                self.poses += 1
                x, y, th = (
                    (b.x, b.y, b.theta) if identity else self.frame.apply(b.name, b.x, b.y, b.theta)
                )
                self._sink(stamp, vid, x, y, th)

    async def close(self) -> None:
        self._socks = []
        for tr in self._transports:
            tr.close()
        if self._transports:
            self._transports = []
            await asyncio.sleep(0)  # let the transports finish closing their sockets

    def stats(self) -> dict[str, Any]:
        fc = self.frameclock
        return {
            **self.decoder_stats(),
            "poses": self.poses,
            "unknown_names": self.unknown_names,
            "occluded": self.occluded,
            "foreign_datagrams": sum(self.foreign.values()),
            "foreign_sources": sorted(self.foreign)[:8],
            "clock": {
                "drift_ppm": round(fc.drift * 1e6, 1),
                "relocks": fc.relocks,
                "unstamped_poses": self.unstamped,
                "wraps": fc.wraps,
            },
        }


class ViconUdpSource(MocapUdpSource):
    """Tracker's UDP object stream; object names map to vehicle ids."""

    name = "vicon_udp"

    def __init__(self, bind: tuple[str, int], names: dict[str, int], **kw: Any) -> None:
        super().__init__(bind, names, **kw)
        self.decoder = ViconDecoder()

    def decode(self, data: bytes) -> Decoded | None:
        fr = self.decoder.feed(data)
        if fr is None:
            return None
        return fr.frame, [MocapBody(o.name, o.x, o.y, o.rz, o.occluded) for o in fr.objects]

    def decoder_stats(self) -> dict[str, Any]:
        d = self.decoder
        return {"frames": d.frames, "rejected": dict(d.rejected), "frame_gaps": d.frame_gaps}


class NatNetSource(MocapUdpSource):
    """Motive's NatNet data stream (unicast, or multicast with ``group``); rigid bodies are
    named by their streaming id as text ("7"), which ``names`` maps to vehicle ids."""

    name = "natnet"

    def __init__(
        self,
        bind: tuple[str, int],
        names: dict[str, int],
        *,
        version: tuple[int, int] = (4, 1),
        up: str = "y",
        **kw: Any,
    ) -> None:
        super().__init__(bind, names, **kw)
        self.decoder = NatNetDecoder(version, up)

    def decode(self, data: bytes) -> Decoded | None:
        fr = self.decoder.feed(data)
        if fr is None:
            return None
        return fr.frame, [MocapBody(str(b.id), b.x, b.y, b.theta, not b.valid) for b in fr.bodies]

    def decoder_stats(self) -> dict[str, Any]:
        d = self.decoder
        return {"frames": d.frames, "rejected": dict(d.rejected), "other": d.other_messages}
