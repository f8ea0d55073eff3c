"""Vicon Tracker framing (fixed-size zero-padded blocks, split frames, Object Per Port) and the
UDP receiver: sender filter, stamps from frame numbers, the map frame, a stalled receiver."""

from __future__ import annotations

import asyncio
import itertools
import math
import socket
import struct
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mainframe.mocap_udp import ViconUdpSource
from mainframe.pose_frame import ObjectOffset, PoseFrame
from mainframe.vicon import (
    BLOCK_SIZES,
    decode_vicon,
    encode_vicon_blocks,
    encode_vicon_per_port,
    objects_per_block,
)


def third_party_parse(data: bytes) -> tuple[int, list[tuple[str, float, float, float]]]:
    """The rules public Tracker receivers apply (UoBFlightLab/vicon_udp, bob_robotics): only
    datagrams of 256, 512 or 1024 bytes; u32 frame, u8 items, then per item u8 id, u16 size and
    its data; an object is char[24] + six f64 (mm, rad). Written from the format, for the test."""
    assert len(data) in (256, 512, 1024), len(data)
    frame, count = struct.unpack_from("<IB", data, 0)
    off, out = 5, []
    for _ in range(count):
        item_id, size = struct.unpack_from("<BH", data, off)
        assert off + 3 + size <= len(data)
        if item_id == 0:
            name, x, y, _z, _rx, _ry, rz = struct.unpack_from("<24s6d", data, off + 3)
            out.append((name.rstrip(b"\0").decode(), x, y, rz))
        off += 3 + size
    assert data[off:] == bytes(len(data) - off)  # zero padding after the last item
    return frame, out


def cars(n: int) -> list[tuple[str, float, float, float, float, float, float]]:
    return [(f"cav{i:02d}", 1000.0 + i, 2000.0 - i, 0.0, 0.0, 0.0, 0.01 * i) for i in range(n)]


def test_block_capacity_follows_from_the_layout() -> None:
    # 5-byte frame header, 75 bytes an object item (3 + 24 + 6 × 8).
    assert [objects_per_block(b) for b in BLOCK_SIZES] == [3, 6, 13]
    for b in BLOCK_SIZES:
        n = objects_per_block(b)
        assert 5 + 75 * n <= b < 5 + 75 * (n + 1)


@pytest.mark.parametrize(("block", "sizes"), [(256, [3] * 6 + [1]), (512, [6, 6, 6, 1]),
                                              (1024, [13, 6])])  # fmt: skip
def test_a_19_car_frame_split_across_padded_blocks(block: int, sizes: list[int]) -> None:
    grams = encode_vicon_blocks(77, cars(19), block)
    assert [len(g) for g in grams] == [block] * len(sizes)
    parsed = [third_party_parse(g) for g in grams]
    assert [len(objs) for _, objs in parsed] == sizes
    assert {f for f, _ in parsed} == {77}
    names = [o[0] for _, objs in parsed for o in objs]
    assert names == [f"cav{i:02d}" for i in range(19)]
    # Our decoder reads the same objects from the padded blocks.
    ours = [o for g in grams for o in decode_vicon(g).objects]
    assert [(o.name, o.x, o.rz) for o in ours] == [(n, (1000.0 + i) * 1e-3, 0.01 * i)
                                                   for i, n in enumerate(names)]  # fmt: skip


def test_object_per_port_and_empty_frames() -> None:
    grams = encode_vicon_per_port(9, cars(4), 256)
    assert [third_party_parse(g)[1][0][0] for g in grams] == ["cav00", "cav01", "cav02", "cav03"]
    (empty,) = encode_vicon_blocks(10, [], 256)
    assert third_party_parse(empty) == (10, [])
    with pytest.raises(ValueError):
        encode_vicon_blocks(1, cars(1), 300)


class Sink:
    def __init__(self) -> None:
        self.got: list[tuple[float, int, float, float, float]] = []

    def __call__(self, *a: float) -> None:
        self.got.append(a)  # type: ignore[arg-type]


async def started(src: ViconUdpSource, clock: float = 0.0) -> Sink:
    sink = Sink()
    src._sink, src._clock = sink, lambda: clock  # the sans-IO part only: no sockets
    return sink


async def test_stamps_come_from_frame_numbers_not_arrivals() -> None:
    src = ViconUdpSource(("127.0.0.1", 0), {"cav01": 1, "cav02": 2})
    sink = await started(src)
    t = 50.0
    for k in range(300):
        # Arrivals 1-9 ms after capture, blocks of one frame 0.3 ms apart.
        arrival = t + 0.01 * k + 0.001 + 0.008 * ((k * 7919) % 13) / 12
        for j, g in enumerate(encode_vicon_blocks(1000 + k, cars(4)[1:3], 256)):
            src.receive(g, ("10.0.0.5", 51001), arrival + 0.0003 * j)
    by_car = {v: [g[0] for g in sink.got if g[1] == v] for v in (1, 2)}
    for stamps in by_car.values():
        assert len(stamps) == 300
        steps = [b - a for a, b in itertools.pairwise(stamps)]
        assert max(steps[1:]) - min(steps[1:]) < 1e-6 and steps[-1] == pytest.approx(0.01)
    assert by_car[1] == by_car[2]  # one frame, one stamp
    assert sink.got[-1][2:] == pytest.approx((1.002, 1.998, 0.02))


async def test_only_configured_senders_are_heard() -> None:
    src = ViconUdpSource(("0.0.0.0", 0), {"cav01": 1}, sources=["192.168.10.5", "fd00::7"])
    sink = await started(src)
    g = encode_vicon_blocks(5, cars(2)[1:], 256)[0]
    src.receive(g, ("192.168.10.6", 51001), 1.0)
    src.receive(g, ("::ffff:192.168.10.9", 51001, 0, 0), 1.0)
    assert sink.got == [] and src.stats()["foreign_datagrams"] == 2
    assert src.stats()["foreign_sources"] == ["192.168.10.6", "::ffff:192.168.10.9"]
    src.receive(g, ("192.168.10.5", 51001), 1.0)
    src.receive(encode_vicon_blocks(6, cars(2)[1:], 256)[0], ("::ffff:192.168.10.5", 1), 1.01)
    src.receive(encode_vicon_blocks(7, cars(2)[1:], 256)[0], ("fd00:0::7", 1, 0, 0), 1.02)
    assert [s[1] for s in sink.got] == [1, 1, 1]
    assert src.stats()["frames"] == 3


async def test_the_map_frame_and_object_offsets_are_applied() -> None:
    frame = PoseFrame(origin=(2.0, 1.0), rotation=math.pi / 2, flip="y",
                      offsets={"cav01": ObjectOffset(forward=0.05, left=0.0, yaw=0.1)})  # fmt: skip
    src = ViconUdpSource(("127.0.0.1", 0), {"cav01": 1, "cav02": 2}, frame=frame)
    sink = await started(src)
    objs = [("cav01", 1000.0, 500.0, 0.0, 0.0, 0.0, 0.3), ("cav02", 1000.0, 500.0, 0, 0, 0, 0.3)]
    src.receive(encode_vicon_blocks(1, objs, 512)[0], ("127.0.0.1", 1), 3.0)
    (_, _, x1, y1, th1), (_, _, x2, y2, th2) = sink.got
    # flip y: (1, -0.5, -0.3); rotate 90°: (0.5, 1, π/2 − 0.3); move origin: (2.5, 2).
    assert (x2, y2, th2) == pytest.approx((2.5, 2.0, math.pi / 2 - 0.3))
    h = math.pi / 2 - 0.3 + 0.1
    assert th1 == pytest.approx(h)
    assert (x1, y1) == pytest.approx((2.5 + 0.05 * math.cos(h), 2.0 + 0.05 * math.sin(h)))


def consecutive_free_ports(n: int) -> int:
    for base in range(40000, 60000, 97):
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no run of free ports")


async def test_object_per_port_over_udp() -> None:
    base = consecutive_free_ports(3)
    src = ViconUdpSource(("127.0.0.1", base), {f"cav{i:02d}": i for i in range(3)}, ports=3)
    sink = Sink()
    await src.start(sink, time.monotonic)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert [a[1] for a in src.addresses] == [base, base + 1, base + 2]
        for k in range(5):
            for i, g in enumerate(encode_vicon_per_port(100 + k, cars(3), 512)):
                tx.sendto(g, ("127.0.0.1", base + i))
            await asyncio.sleep(0.01)
        for _ in range(100):
            if len(sink.got) == 15:
                break
            await asyncio.sleep(0.01)
    finally:
        tx.close()
        await src.close()
    assert sorted(g[1] for g in sink.got) == [0] * 5 + [1] * 5 + [2] * 5
    assert src.stats()["frames"] == 15 and src.stats()["frame_gaps"] == 0


async def test_frames_queued_during_a_stall_stay_stale() -> None:
    src = ViconUdpSource(("127.0.0.1", 0), {"cav01": 1})
    sink = Sink()
    await src.start(sink, time.monotonic)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        obj = cars(2)[1:]
        for k in range(30):  # 0.3 s at 100 Hz, received as they come
            tx.sendto(encode_vicon_blocks(k, obj, 256)[0], src.address)
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.05)
        n_before = len(sink.got)
        t_stall = time.monotonic()
        # The receiver's loop is blocked for 1 s while the sender goes on at 100 Hz.
        for k in range(30, 130):
            tx.sendto(encode_vicon_blocks(k, obj, 256)[0], src.address)
            time.sleep(0.01)
        t_resume = time.monotonic()
        for _ in range(100):
            await asyncio.sleep(0.01)
            if len(sink.got) >= n_before + 100:
                break
    finally:
        tx.close()
        await src.close()
    queued = sink.got[n_before : n_before + 100]
    assert len(queued) == 100
    # Stamped when captured, not when delivered: the first had waited about a second.
    assert queued[0][0] <= t_stall + 0.05 and t_resume - queued[0][0] >= 0.9
    steps = {round(b[0] - a[0], 6) for a, b in itertools.pairwise(queued)}
    assert steps == {0.01}


async def test_the_foreign_sender_table_is_bounded() -> None:
    src = ViconUdpSource(("0.0.0.0", 0), {"cav01": 1}, sources=["10.0.0.1"])
    await started(src)
    g = encode_vicon_blocks(5, cars(2)[1:], 256)[0]
    for i in range(1000):
        src.receive(g, (f"10.1.{i // 250}.{i % 250}", 51001), 1.0)
    assert len(src.foreign) == 65 and src.foreign["other"] == 1000 - 64
    assert src.stats()["foreign_datagrams"] == 1000


@given(
    n=st.integers(0, 40),
    block=st.sampled_from(BLOCK_SIZES),
    frame=st.integers(0, 2**32 - 1),
    xs=st.lists(st.floats(-1e6, 1e6), min_size=40, max_size=40),
)
def test_blocks_round_trip(n: int, block: int, frame: int, xs: list[float]) -> None:
    objs = [(f"o{i}", xs[i], -xs[i], 0.5, 0.0, 0.0, 0.001 * i) for i in range(n)]
    grams = encode_vicon_blocks(frame, objs, block)
    assert all(len(g) == block for g in grams)
    assert len(grams) == max(1, -(-n // objects_per_block(block)))
    got = [third_party_parse(g) for g in grams]
    assert {f for f, _ in got} == {frame}
    assert [(o[0], o[1], o[3]) for _, objs_ in got for o in objs_] == [
        (name, x, rz) for name, x, _y, _z, _rx, _ry, rz in objs
    ]


async def test_drain_reads_what_waits_without_the_event_loop() -> None:
    """A tick calls drain() right before it builds its packets: the frames already in the
    socket reach the sink then, in order, before the event loop has run at all."""
    base = consecutive_free_ports(2)
    src = ViconUdpSource(("127.0.0.1", base), {"cav01": 1, "cav02": 2}, ports=2)
    sink = Sink()
    await src.start(sink, time.monotonic)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert src.drain() == 0  # nothing waiting: returns at once
        for k in range(3):
            for i, g in enumerate(encode_vicon_per_port(200 + k, cars(3)[1:], 256)):
                tx.sendto(g, ("127.0.0.1", base + i))
        time.sleep(0.05)  # delivered to the sockets; the loop has not run since
        assert sink.got == []
        assert src.drain() == 6
        assert [g[1] for g in sink.got] == [1, 1, 1, 2, 2, 2]  # socket by socket, in order
        assert src.stats()["frames"] == 6 and src.stats()["frame_gaps"] == 0
        assert [g[2] for g in sink.got] == pytest.approx([1.001] * 3 + [1.002] * 3)  # m
        assert src.drain() == 0
        await asyncio.sleep(0.02)  # the loop's own reader finds nothing left to deliver
        assert len(sink.got) == 6
    finally:
        tx.close()
        await src.close()
    assert src.drain() == 0  # closed: nothing to read, no error
