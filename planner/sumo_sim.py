"""Run a scenario in SUMO through libsumo: baseline (Wiedemann everywhere, signal and yield
rules) or optimal (the coordinators' profiles inside control zones, Wiedemann outside).

In optimal mode a vehicle entering a control zone is admitted by that zone's coordinator; from
then on SUMO's own checks are off for it (speed mode 32) and it tracks its closed-form profile,
then crosses the conflict zone at v^z, then is handed back to Wiedemann (setSpeed −1, speed
mode 31). Our own rear-end check replaces SUMO's while it is controlled.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cityspec.coordination.coordinator import Coordinator, InfoSet, ZoneGeometry
from cityspec.coordination.optimal import Bounds
from cityspec.errors import UdsscError
from cityspec.scenario import Limits, Scenario
from planner.footprints import footprint_overlaps
from planner.network import Network, build_network
from planner.sumo_control import (
    SAFETY_MARGIN,
    Controlled,
    approach,
    control,
    lane_id,
    same_lane,
)
from planner.sumo_net import binary, build_sumo_network, edge_priorities
from planner.sumo_routes import Placement, placements, write_routes
from planner.yielding import GapKeeper, movers_from

TRACKING_ROOM = 2.0  # m added to a zone occupancy: the testbed cars' along-track error (8 cm)
PLAN_MARGIN = 0.8  # profiles use 80 % of the acceleration bounds: room for the tracking feedback
SPEED_MARGIN = 0.35  # m/s, and stay this far inside the speed bounds


def planning_bounds(lim: Limits) -> Bounds:
    """The bounds profiles are planned to: the scenario's, tightened by PLAN_MARGIN and
    SPEED_MARGIN so that tracking them in SUMO stays inside the real limits (which the
    violation check uses)."""
    return Bounds(
        lim.v_min + SPEED_MARGIN,
        lim.v_max - SPEED_MARGIN,
        PLAN_MARGIN * lim.u_min,
        PLAN_MARGIN * lim.u_max,
        lim.gamma + SAFETY_MARGIN,
        lim.h,
    )


@dataclass(frozen=True)
class ZoneEvent:
    """One pass of a vehicle through a control zone and conflict zone."""

    zone: str
    """Zone id."""
    lane: str
    """Approach lane key (the SUMO edge the control zone ends on)."""
    start: float
    """m, travel distance (from the start position) where the control zone begins."""
    control_length: float
    """m, L, full scale."""
    zone_length: float
    """m, S, full scale."""


@dataclass
class VehicleLog:
    """What happened to one vehicle (full scale)."""

    vehicle: int
    route: str
    ego: bool
    s0: float
    """m, start position (centre) on the route."""
    route_length: float
    """m, loop length."""
    v: list[float] = field(default_factory=list)
    """m/s per step."""
    travel: list[float] = field(default_factory=list)
    """m, distance travelled by the centre since the start, per step."""
    in_control: list[bool] = field(default_factory=list)
    """per step: inside a control zone (optimal mode) or a control-zone interval (baseline)."""
    activations: list[dict[str, object]] = field(default_factory=list)
    """constraint cases met: {'t', 'zone', 'case', 'violations'} and safety overrides."""


@dataclass
class SimResult:
    """One simulated run."""

    mode: str
    dt: float
    t: np.ndarray
    """s, step times (after each step)."""
    logs: dict[int, VehicleLog]
    info_sets: dict[str, list[InfoSet]]
    """zone id → the Y_i recorded by its coordinator (optimal mode)."""
    min_gap: float
    """m, smallest bumper-to-bumper gap to a leader on the same lane (SUMO's leader gap, not
    counting vehicles SUMO projects in from a merging approach)."""
    collisions: list[tuple[float, int, int]]
    """(t, id, id) at the onset of each overlap of two car footprints."""
    sumo_collisions: int
    """collisions SUMO itself reported."""


def zone_events(
    sc: Scenario, net: Network, place: Placement, horizon: float, margin: float = 0.0
) -> list[ZoneEvent]:
    """The control zones the vehicle meets within ``horizon`` m of travel, in order; the
    conflict zone is lengthened by ``margin`` (a car length) so the whole car has left it."""
    k = sc.scale
    r = net.routes[place.route]
    out = []
    for z, c in sc.zones_on(place.route):
        L, S = c.control_length * k, c.length * k + margin
        zs = c.s * k
        i, _ = r.locate(zs - 1e-6)
        lane = r.edges[i]
        first = (zs - L - place.s0) % r.length
        if first > r.length - L - c.length * k:  # starts in the control or conflict zone
            first -= r.length
        m = 0
        while first + m * r.length < horizon:
            out.append(ZoneEvent(z.id, lane, first + m * r.length, L, S))
            m += 1
    return sorted(out, key=lambda e: e.start)


def simulate(
    sc: Scenario,
    mode: str,
    duration: float = 160.0,
    seed: int = 0,
    step: float = 0.1,
    workdir: Path | None = None,
    keep_gaps: bool = True,
) -> SimResult:
    """Run the scenario; see the module docstring. ``keep_gaps=False`` turns off the baseline's
    footprint gap keeping (planner.yielding), leaving SUMO's point junctions alone."""
    if mode not in ("baseline", "optimal"):
        raise UdsscError(f"unknown mode {mode!r} (baseline or optimal)")
    if not 0 < step <= 0.1:
        raise UdsscError(f"step must be in (0, 0.1] s, got {step}")
    import libsumo

    net = build_network(sc)
    with tempfile.TemporaryDirectory(prefix="udssc-sumo-") as tmp:
        wd = workdir or Path(tmp)
        netfile = build_sumo_network(sc, net, mode, wd)
        places = placements(sc, net, duration)
        rou = wd / f"{mode}.rou.xml"
        write_routes(sc, places, rou)
        cmd = [
            str(binary("sumo")),
            "-n", str(netfile), "-r", str(rou),
            "--step-length", f"{step}",
            "--step-method.ballistic", "true",
            "--seed", str(seed),
            "--begin", "0",
            "--time-to-teleport", "-1",
            "--collision.action", "warn",
            "--no-step-log", "true",
            "--no-warnings", "true",
            "--duration-log.disable", "true",
            "--eager-insert", "true",
        ]  # fmt: skip
        if libsumo.isLoaded():
            libsumo.close()
        libsumo.start(cmd)
        try:
            return _run(libsumo, sc, net, places, mode, duration, seed, step, keep_gaps)
        finally:
            libsumo.close()


def _run(ls, sc, net, places, mode, duration, seed, step, keep_gaps) -> SimResult:  # type: ignore[no-untyped-def]
    k, lim = sc.scale, sc.limits
    veh_len = sc.vehicle.length * k
    bounds = planning_bounds(lim)
    coords = {
        z.id: Coordinator(
            ZoneGeometry(
                z.id,
                max(c.control_length for c in z.crossings) * k,
                {lane_id(sc, net, z.id, c.route): c.length * k for c in z.crossings},
                z.type,
                veh_len + TRACKING_ROOM,  # occupancy: a car length plus tracking room
            ),
            bounds,
            lim.v_z,
            seed,
        )
        for z in sc.zones
    }
    horizon = duration * lim.v_max * 1.2 + 100.0
    events = {p.vehicle: zone_events(sc, net, p, horizon, veh_len) for p in places}
    place = {p.vehicle: p for p in places}
    ego = {v.id: v.ego for v in sc.vehicles}
    logs = {
        p.vehicle: VehicleLog(p.vehicle, p.route, ego[p.vehicle], p.s0, net.routes[p.route].length)
        for p in places
    }
    ids = [str(p.vehicle) for p in places]
    n_steps = round(duration / step)
    ts = np.empty(n_steps)
    ctl: dict[int, Controlled] = {}
    nxt: dict[int, Controlled] = {}  # already queued at the next zone, still crossing one
    min_gap = float("inf")
    sumo_coll = 0
    overlaps: set[tuple[int, int]] = set()
    collisions: list[tuple[float, int, int]] = []
    prio = edge_priorities(sc, net)
    keeper = GapKeeper(sc) if mode == "baseline" and keep_gaps else None
    capped: dict[int, float] = {}
    vars_ = [ls.VAR_SPEED, ls.VAR_ROUTE_INDEX, ls.VAR_LANEPOSITION, ls.VAR_ROAD_ID]
    subscribed = False
    for n in range(n_steps):
        ls.simulationStep()
        t = ls.simulation.getTime()
        ts[n] = t
        if not subscribed:
            missing = [i for i in ids if i not in set(ls.vehicle.getIDList())]
            if missing:
                raise UdsscError(
                    f"SUMO could not insert vehicles {', '.join(missing)} at their start "
                    "positions (too close to another vehicle?)",
                    file=sc.path,
                )
            for i in ids:
                ls.vehicle.subscribe(i, vars_)
                ls.vehicle.subscribeLeader(i, 60.0)
            subscribed = True
            res = {i: ls.vehicle.getSubscriptionResults(i) for i in ids}
        else:
            res = ls.vehicle.getAllSubscriptionResults()
        sumo_coll += ls.simulation.getCollidingVehiclesNumber()
        travel: dict[int, float] = {}
        speed: dict[int, float] = {}
        roads: dict[int, str] = {}
        for i in ids:
            vid = int(i)
            r = res[i]
            p = place[vid]
            front = p.edge_starts[r[ls.VAR_ROUTE_INDEX]] + r[ls.VAR_LANEPOSITION]
            travel[vid] = front - p.depart_pos
            speed[vid] = r[ls.VAR_SPEED]
            lead = r.get(ls.VAR_LEADER)
            road = roads[vid] = p.edges[r[ls.VAR_ROUTE_INDEX]]
            if lead and lead[0] and same_lane(res[lead[0]], place[int(lead[0])], road, ls):
                min_gap = min(min_gap, lead[1])
        if mode == "optimal":
            approach(ls, sc, events, ctl, travel, res, place, veh_len, capped)
            control(
                ls, t, step, sc, coords, events, ctl, nxt, travel, speed, res, logs, veh_len, place
            )
        elif keeper is not None:
            _keep_gaps(ls, sc, keeper, step, logs, travel, speed, roads, prio, capped)
        for vid, lg in logs.items():
            lg.v.append(speed[vid])
            lg.travel.append(travel[vid])
            evs = events[vid]
            lg.in_control.append(
                any(e.start <= travel[vid] < e.start + e.control_length for e in evs[:3])
            )
        footprint_overlaps(sc, logs, travel, t, overlaps, collisions)
    infos = {zid: list(c.history) for zid, c in coords.items()} if mode == "optimal" else {}
    if min_gap == float("inf"):
        min_gap = float("nan")
    return SimResult(mode, step, ts, logs, infos, min_gap, collisions, sumo_coll)


def _keep_gaps(ls, sc, keeper, dt, logs, travel, speed, roads, prio, capped) -> None:  # type: ignore[no-untyped-def]
    """Baseline: cap the max speed of cars whose footprint would run into another's (the
    workaround of SUMO's point junctions, planner.yielding); Wiedemann drives under the cap."""
    caps = keeper.caps(movers_from(logs, travel, speed, roads, prio), dt)
    for vid in [v for v in capped if v not in caps]:
        ls.vehicle.setMaxSpeed(str(vid), sc.limits.v_max)
        del capped[vid]
    for vid, cap in caps.items():
        if capped.get(vid) != cap:
            ls.vehicle.setMaxSpeed(str(vid), min(cap, sc.limits.v_max))
            capped[vid] = cap
