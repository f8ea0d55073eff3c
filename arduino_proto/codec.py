"""Frame codec: message ⇄ COBS frame, sans-IO (bytes in, messages out; never touches a port).

inner = u8 version | u8 type | u16 seq | payload | u16 CRC-16/XMODEM(header + payload), LE;
wire = COBS(inner) + 0x00. See docs/serial-protocol.md.
"""

from __future__ import annotations

import binascii
import dataclasses
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from operator import attrgetter
from typing import Any, cast

from arduino_proto.messages import MESSAGE_TYPES, PROTO_VERSION, Message, field_names

HEADER_SIZE = 4
CRC_SIZE = 2
MIN_INNER = HEADER_SIZE + CRC_SIZE
MAX_INNER = 64
MAX_ENCODED = MAX_INNER + 1  # COBS adds one code byte per 254 data bytes
REJECT_REASONS = ("cobs", "short", "crc", "version", "type", "length", "overflow")

_HEADER = struct.Struct("<BBH")
_CRC = struct.Struct("<H")
_CODE = [bytes((i,)) for i in range(256)]


@dataclass(frozen=True, slots=True)
class Frame:
    """One accepted frame."""

    seq: int
    """1: sender's sequence number, 0..65535, +1 per frame, wraps."""
    msg: Message
    """the decoded message."""


def _maker(cls: type[Any]) -> Callable[..., Any]:
    """A function equal to ``cls(*values)`` for a frozen slots dataclass without
    ``__post_init__``, that sets the slots through their descriptors: the generated ``__init__``
    calls ``object.__setattr__`` per field, 2-3 times the cost, and a Pi decodes TELEMETRY at
    100 Hz. Other classes get ``cls`` itself."""
    names = tuple(f.name for f in dataclasses.fields(cls))
    if hasattr(cls, "__post_init__") or not names or "__slots__" not in cls.__dict__:
        return cast(Callable[..., Any], cls)
    args = ", ".join(f"v{i}" for i in range(len(names)))
    sets = "".join(f"    s{i}(o, v{i})\n" for i in range(len(names)))
    env: dict[str, Any] = {f"s{i}": getattr(cls, n).__set__ for i, n in enumerate(names)}
    env.update(new=object.__new__, cls=cls)
    exec(f"def make({args}):\n    o = new(cls)\n{sets}    return o\n", env)
    return cast(Callable[..., Any], env["make"])


_new_frame: Callable[[int, Message], Frame]


class _Kind:
    """Per-type codec tables, built once."""

    __slots__ = ("cls", "full", "getter", "make", "nfields", "payload", "size")

    def __init__(self, cls: type[Message]) -> None:
        names = field_names(cls)
        self.cls = cls
        self.make = _maker(cls)
        """cls(*values), quicker"""
        self.payload = struct.Struct(cls.FORMAT)
        self.full = struct.Struct("<BBH" + cls.FORMAT[1:])
        self.size = self.payload.size
        self.nfields = len(names)
        self.getter: Callable[[Any], Any] | None = attrgetter(*names) if names else None


_new_frame = _maker(Frame)
_BY_CLASS: dict[type[Message], _Kind] = {cls: _Kind(cls) for cls in MESSAGE_TYPES}
_BY_TYPE: dict[int, _Kind] = {kind.cls.TYPE: kind for kind in _BY_CLASS.values()}
PAYLOAD_SIZE: dict[int, int] = {t: k.size for t, k in _BY_TYPE.items()}


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (no delimiter appended). The result contains no 0x00."""
    if len(data) < 254:
        # every piece between zeros is shorter than 254: code = length + 1, zero implied
        return b"".join([_CODE[len(piece) + 1] + piece for piece in data.split(b"\x00")])
    out = bytearray()
    for chunk in data.split(b"\x00"):
        # a run of 254 non-zero bytes becomes a 0xFF block, which implies no zero
        while len(chunk) >= 254:
            out.append(0xFF)
            out += chunk[:254]
            chunk = chunk[254:]
        out.append(len(chunk) + 1)
        out += chunk
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Decode one COBS block (without its delimiter); None if the encoding is invalid."""
    n = len(data)
    if not n or 0 in data:
        return b"" if not n else None
    if n <= 254:
        # no 0xFF block fits, so every code byte after the first stands for a zero
        out = bytearray(data)
        i = data[0]
        while i < n:
            out[i] = 0
            i += data[i]
        return bytes(out[1:]) if i == n else None
    out = bytearray()
    i = 0
    while i < n:
        code = data[i]
        end = i + code
        if end > n:
            return None
        out += data[i + 1 : end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def crc16(data: bytes) -> int:
    """CRC-16/XMODEM (poly 0x1021, init 0, no reflection, no final xor); b"123456789" → 0x31C3."""
    return binascii.crc_hqx(data, 0)


def encode_inner(msg: Message, seq: int) -> bytes:
    """header + payload + CRC of ``msg`` (before COBS)."""
    kind = _BY_CLASS[type(msg)]
    getter = kind.getter
    try:
        if getter is None:
            inner = kind.full.pack(PROTO_VERSION, kind.cls.TYPE, seq)
        elif kind.nfields == 1:
            inner = kind.full.pack(PROTO_VERSION, kind.cls.TYPE, seq, getter(msg))
        else:
            inner = kind.full.pack(PROTO_VERSION, kind.cls.TYPE, seq, *getter(msg))
    except struct.error as err:
        raise ValueError(f"{type(msg).__name__} (seq {seq}): field out of range: {err}") from None
    return inner + _CRC.pack(binascii.crc_hqx(inner, 0))


def encode_frame(msg: Message, seq: int) -> bytes:
    """The wire bytes of ``msg`` with sequence number ``seq`` (0..65535): COBS(inner) + 0x00."""
    inner = encode_inner(msg, seq)
    if 0 not in inner:  # one COBS block: code byte = length + 1
        return bytes((len(inner) + 1,)) + inner + b"\x00"
    return cobs_encode(inner) + b"\x00"


def encode_payload_frame(mtype: int, payload: bytes, seq: int) -> bytes:
    """The wire bytes of a message whose payload is already packed (``encode_inner(msg, s)[4:-2]``
    for any ``s``), with sequence number ``seq``: the same bytes as ``encode_frame(msg, seq)``.

    For a sender that repeats one message under new sequence numbers (the Pi's 50 Hz DRIVE):
    it packs the message once and only adds the header, CRC and COBS per frame."""
    inner = _HEADER.pack(PROTO_VERSION, mtype, seq) + payload
    inner += _CRC.pack(binascii.crc_hqx(inner, 0))
    if 0 not in inner:  # one COBS block: code byte = length + 1
        return _CODE[len(inner) + 1] + inner + b"\x00"
    return cobs_encode(inner) + b"\x00"


def decode_inner(inner: bytes, accept: Iterable[int] | None = None) -> Frame | str:
    """Check and decode an inner frame; the Frame, or the rejection reason."""
    n = len(inner)
    if n < MIN_INNER:
        return "short"
    if _CRC.unpack_from(inner, n - 2)[0] != binascii.crc_hqx(inner[:-2], 0):
        return "crc"
    version, mtype, seq = _HEADER.unpack_from(inner)
    if version != PROTO_VERSION:
        return "version"
    kind = _BY_TYPE.get(mtype)
    if kind is None or (accept is not None and mtype not in accept):
        return "type"
    if n - MIN_INNER != kind.size:
        return "length"
    return _new_frame(seq, kind.make(*kind.payload.unpack_from(inner, HEADER_SIZE)))


class FrameDecoder:
    """Incremental decoder: ``feed`` bytes as they arrive, get the accepted frames back.

    After any error it drops bytes up to the next 0x00, so it resynchronizes within one frame.
    Empty frames (0x00 right after 0x00) are ignored and not counted: a sender may send a lone
    0x00 to flush a receiver's partial frame. ``accept`` limits the types taken (others count as
    ``type``); None takes every v1 type.
    """

    __slots__ = ("_accept", "_buf", "_discarding", "accepted", "rejected")

    def __init__(self, accept: Iterable[int] | None = None) -> None:
        self._accept: frozenset[int] | None = None if accept is None else frozenset(accept)
        self._buf = bytearray()
        self._discarding = False  # inside an over-long frame, waiting for its delimiter
        self.accepted = 0
        """frames: accepted since creation."""
        self.rejected: dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)
        """frames: rejected since creation, by reason."""

    def reset(self) -> None:
        """Forget any partial frame (counters are kept)."""
        self._buf.clear()
        self._discarding = False

    def feed(self, data: bytes) -> list[Frame]:
        """Take received bytes; return the frames completed by them, in order."""
        out: list[Frame] = []
        buf = self._buf
        start = 0
        n = len(data)
        while start < n:
            end = data.find(0, start)
            if end < 0:
                if not self._discarding:
                    if len(buf) + n - start > MAX_ENCODED:  # never buffer more than one frame
                        self.rejected["overflow"] += 1
                        buf.clear()
                        self._discarding = True
                    else:
                        buf += data[start:]
                break
            if self._discarding:
                self._discarding = False
                start = end + 1
                continue
            if buf:
                buf += data[start:end]
                block = bytes(buf)
                buf.clear()
            else:
                block = data[start:end]
            start = end + 1
            if not block:
                continue
            if len(block) > MAX_ENCODED:
                self.rejected["overflow"] += 1
                continue
            inner = cobs_decode(block)
            if inner is None:
                self.rejected["cobs"] += 1
                continue
            result = decode_inner(inner, self._accept)
            if isinstance(result, str):
                self.rejected[result] += 1
            else:
                self.accepted += 1
                out.append(result)
        return out
