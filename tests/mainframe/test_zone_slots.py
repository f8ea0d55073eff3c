"""The zone rule through the mainframe core, the fleet coordinated live (no plan): a car held
for a zone waits clear of every place the rival's body passes, and keeps its place in the queue
however near its line it creeps."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from citysim.metrics import rectangles_overlap  # the sim's collision test, not the supervisor's
from cityspec import wire
from cityspec.profiles import constant_profile
from cityspec.scenario import Scenario, load_scenario
from mainframe.core import CavSpec, CoreSettings, MainframeCore
from mainframe.fleet_rules import fleet_for
from mainframe.roadmap import RoadMap, ZoneEntry

ROOT = Path(__file__).parents[2]
CORRIDOR = ROOT / "scenarios" / "corridor.yaml"
TWO_LOOPS = ROOT / "tests" / "cityspec" / "data" / "two_loops.yaml"


def corners(x: float, y: float, th: float) -> np.ndarray:
    """A 0.2 × 0.1 m body's corners (4, 2), centred on its motion-capture point."""
    c, s = math.cos(th), math.sin(th)
    box = ((0.1, 0.05), (-0.1, 0.05), (-0.1, -0.05), (0.1, -0.05))
    return np.array([(x + u * c - v * s, y + u * s + v * c) for u, v in box])


def entry(m: RoadMap, zone: str, route: str) -> ZoneEntry:
    return next(e for e in m.entries if e.zone_id == zone and m.route_ids[e.route] == route)


def status(vid: int, seq: int) -> bytes:
    return wire.encode_status(
        wire.Status(
            vid,
            seq,
            0,
            0,
            0,
            wire.Mode.RUN,
            wire.ErrorCode.NONE,
            90,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            7800,
            0,
            0,
        )
    )


def run_live(
    sc: Scenario, cars: dict[int, tuple[str, float, float]], seconds: float
) -> tuple[dict[int, list[float]], list[dict[str, object]]]:
    """Cars (id: route, s0 m, cruise speed m/s; 0: it stands) coordinated live, each driving
    exactly its command; every car's route position per tick, and the supervisor's events."""
    roadmap, rules = fleet_for(sc, live=True)
    specs = [
        CavSpec(
            vid,
            route,
            sc.routes[route],
            ("127.0.0.1", 9),
            constant_profile(vid, v, 120.0, s0=s0, ramp=1.0),
        )
        for vid, (route, s0, v) in cars.items()
    ]
    mf = MainframeCore(specs, CoreSettings(), fleet=(roadmap, rules))
    mf.command(0.0, "arm")
    mf.command(0.0, "start")
    last = {vid: s0 for vid, (_, s0, _) in cars.items()}
    track: dict[int, list[float]] = {vid: [] for vid in cars}
    for k in range(round(seconds / 0.02)):
        now = 0.5 + k * 0.02
        for vid, (route, _, _) in cars.items():
            r = sc.routes[route]
            mf.on_pose(now, vid, *r.pose_at(r.wrap(last[vid])))
            mf.on_status(now, status(vid, k))
        mf.tick(now, round(now * 1e6))
        rec = mf.batch.rec
        s = rec["s"][:, None] + rec["samples"][:, :, 0]
        for i, vid in enumerate(cars):
            last[vid] = float(s[i, 0])
            track[vid].append(last[vid])
    events = mf.supervision()["events"]
    assert isinstance(events, list)
    return track, events


def test_a_car_held_before_a_merge_stands_clear_of_the_ramp_car_s_way_in() -> None:
    # The corridor: car 6 on the ramp stands 0.12 m before M1's stretch (its plan stopped
    # there) and holds the first slot; car 2 comes up the main road. Car 2 used to stop 2 cm
    # before M1's route-position stretch, where car 6's body passes when it goes on.
    sc = load_scenario(CORRIDOR)
    m, _ = fleet_for(sc)
    m1_a, m1_b = entry(m, "M1", "a"), entry(m, "M1", "b")
    track, events = run_live(sc, {2: ("a", m1_a.s - 1.2, 0.28), 6: ("b", m1_b.s - 0.116, 0.0)}, 8.0)
    held_at = track[2][-1]
    assert held_at < m1_a.s - 0.2 and max(track[2]) == held_at  # it waits, short of M1
    assert track[2][-1] - track[2][-25] < 1e-3  # at rest
    route_a, route_b = sc.routes["a"], sc.routes["b"]
    held = corners(*route_a.pose_at(route_a.wrap(held_at)))
    merge_b = float(route_b.offsets[[g.id for g in route_b.segments].index("a_b")])
    for sb in np.arange(m1_b.s - 0.116, merge_b, 0.005):
        assert not rectangles_overlap(held, corners(*route_b.pose_at(sb)))
    assert any(e["vehicle_id"] == 2 and e["what"] == "zone M1: 6 first" for e in events)


def test_a_held_car_keeps_its_place_in_the_queue_as_it_creeps_up() -> None:
    # Two loops, live: both cars are near x1 at the first tick (one arrival time). Car 3 on b
    # is nearer (0.3 m) and stands; car 1 on a, 0.5 m off, comes up to its line. The tie was
    # broken by the distance each tick, so car 1 took the slot once it was nearer than car 3.
    sc = load_scenario(TWO_LOOPS)
    m, _ = fleet_for(sc)
    x1_a, x1_b = entry(m, "x1", "a"), entry(m, "x1", "b")
    track, events = run_live(sc, {1: ("a", x1_a.s - 0.5, 0.28), 3: ("b", x1_b.s - 0.3, 0.0)}, 8.0)
    assert max(track[1]) < x1_a.s - 0.1  # never into x1 while car 3 holds the earlier slot
    assert track[1][-1] > x1_a.s - 0.2  # but up to its line
    holds = [e["what"] for e in events if e["vehicle_id"] == 1]
    assert holds and all(w == "zone x1: 3 first" for w in holds)
