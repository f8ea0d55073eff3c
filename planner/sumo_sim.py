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
from cityspec.coordination.optimal import Bounds, Leader, ZonePlan
from cityspec.errors import UdsscError
from cityspec.scenario import Limits, Scenario
from planner.footprints import footprint_overlaps
from planner.network import Network, build_network
from planner.sumo_net import binary, build_sumo_network, edge_priorities
from planner.sumo_routes import Placement, placements, write_routes
from planner.yielding import GapKeeper, movers_from

SPEED_MODE_OFF = 32  # all of SUMO's checks off (safe speed, accel bounds, right of way, red)
SPEED_MODE_DEFAULT = 31
POSITION_GAIN = 1.0  # 1/s, feedback of position error on top of the profile's speed
SAFETY_MARGIN = 0.5  # m, tolerance before our rear-end check overrides a profile
TRACKING_ROOM = 2.0  # m added to a zone occupancy: the testbed cars' along-track error (8 cm)
APPROACH_LENGTH = 30.0  # m before a control zone where the entry gap is enforced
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


class _Controlled:
    """A vehicle under its zone's profile, then crossing at v^z."""

    def __init__(self, ev: ZoneEvent, info: InfoSet, plan: ZonePlan, v_z: float) -> None:
        self.ev, self.info, self.plan, self.v_z = ev, info, plan, v_z

    def target(self, t: float) -> tuple[float, float]:
        """(zone position m, speed m/s) wanted at time t."""
        tau = t - self.info.t0
        if tau < 0:  # still crossing the previous zone, or held for a committed follower
            return self.info.p0 + self.info.v0 * tau, self.info.v0
        if tau <= self.plan.T:
            p, v = self.plan.state(tau)
            return self.info.p0 + p, v
        p_m = self.info.p0 + self.plan.distance
        return p_m + self.v_z * (tau - self.plan.T), self.v_z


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
                {_lane(sc, net, z.id, c.route): c.length * k for c in z.crossings},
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
    ctl: dict[int, _Controlled] = {}
    nxt: dict[int, _Controlled] = {}  # already queued at the next zone, still crossing one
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
            if lead and lead[0] and _same_lane(res[lead[0]], place[int(lead[0])], road, ls):
                min_gap = min(min_gap, lead[1])
        if mode == "optimal":
            _approach(ls, sc, events, ctl, travel, res, place, veh_len, capped)
            _control(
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


def _lane(sc: Scenario, net: Network, zone: str, route: str) -> str:
    z = next(z for z in sc.zones if z.id == zone)
    c = z.crossing(route)
    assert c is not None
    r = net.routes[route]
    i, _ = r.locate(c.s * sc.scale - 1e-6)
    return r.edges[i]


def _control(
    ls, t, dt, sc, coords, events, ctl, nxt, travel, speed, res, logs, veh_len, place
) -> None:  # type: ignore[no-untyped-def]
    lim = sc.limits
    entering: dict[str, list[tuple[int, str, float, float]]] = {}
    leaders: dict[int, Leader] = {}  # the car ahead on our lane, outside the queue
    holds: dict[int, tuple[float, float]] = {}
    crossing: set[int] = set()  # held because still crossing their previous zone
    for vid, evs in events.items():
        if vid in ctl:
            c = ctl[vid]
            zpos = travel[vid] - c.ev.start
            if zpos >= c.ev.control_length + c.ev.zone_length:  # left the conflict zone
                coords[c.ev.zone].leave(vid)
                del ctl[vid]
                evs.pop(0)
                if vid in nxt:  # already queued at the next zone: its plan takes over
                    ctl[vid] = nxt.pop(vid)
                    continue
                ls.vehicle.setSpeed(str(vid), -1.0)
                ls.vehicle.setSpeedMode(str(vid), SPEED_MODE_DEFAULT)
            else:
                # back-to-back zones: queued at the next one the step its centre enters that
                # control zone, planned from where it has left this one (at v^z until then)
                if vid not in nxt and len(evs) > 1 and travel[vid] >= evs[1].start:
                    ev = evs[1]
                    dp = max(c.ev.start + c.ev.control_length + c.ev.zone_length - travel[vid], 0)
                    holds[vid] = (dp / lim.v_z, dp)
                    crossing.add(vid)
                    entry = (vid, ev.lane, travel[vid] - ev.start, lim.v_z)
                    entering.setdefault(ev.zone, []).append(entry)
                    ahead = _lane_leader(ls, res, place, vid, veh_len)
                    if ahead is not None:
                        leaders[vid] = _planned(ahead, t, ctl, nxt)
                continue
        while evs and travel[vid] >= evs[0].start + evs[0].control_length:
            # started inside the conflict zone: it crosses uncoordinated, and says so
            logs[vid].activations.append(
                {"t": round(t, 3), "zone": evs.pop(0).zone, "case": "uncoordinated_pass",
                 "violations": ["started_in_conflict_zone"]}
            )  # fmt: skip
        if evs and travel[vid] >= evs[0].start:
            ev = evs[0]
            p0 = travel[vid] - ev.start
            entering.setdefault(ev.zone, []).append((vid, ev.lane, p0, speed[vid]))
            ahead = _lane_leader(ls, res, place, vid, veh_len)
            if ahead is not None:
                leaders[vid] = _planned(ahead, t, ctl, nxt)
    wanted = {e[0] for ents in entering.values() for e in ents}
    behind = _committed_behind(ls, t, ctl, travel, res, place, veh_len, wanted)
    for zid, ents in entering.items():
        queued = {m.info.vehicle for m in coords[zid].queue}
        ext = {v: f for v, f in leaders.items() if getattr(f, "vehicle", None) not in queued}
        for info, plan in coords[zid].admit(t, ents, ext, holds, behind):
            held = info.vehicle in crossing
            ev = events[info.vehicle][1 if held else 0]
            target = _Controlled(ev, info, plan, lim.v_z)
            if held:
                nxt[info.vehicle] = target
            else:
                ctl[info.vehicle] = target
                ls.vehicle.setSpeedMode(str(info.vehicle), SPEED_MODE_OFF)
            if plan.case != "unconstrained" or plan.violations:
                logs[info.vehicle].activations.append(
                    {"t": round(t, 3), "zone": zid, "case": plan.case,
                     "violations": list(plan.violations)}
                )  # fmt: skip
    for vid, c in ctl.items():
        _p_want, v_want = c.target(t + dt)
        p_now_want, _ = c.target(t)
        zpos = travel[vid] - c.ev.start
        cmd = v_want + POSITION_GAIN * (p_now_want - zpos)
        # the position feedback may not ask for more than the acceleration bounds
        v_now = speed[vid]
        cmd = max(0.0, v_now + lim.u_min * dt, min(cmd, v_now + lim.u_max * dt))
        mine = res[str(vid)]
        lead = mine.get(ls.VAR_LEADER)
        ri = mine[ls.VAR_ROUTE_INDEX]
        road = place[vid].edges[ri]
        # SUMO also reports vehicles that came in from a merging approach as leaders; those
        # are the coordinator's business (lateral), not a rear-end risk on our lane
        if lead and lead[0] and _same_lane(res[lead[0]], place[int(lead[0])], road, ls):
            centre_gap = lead[1] + veh_len
            v_safe = max(0.0, (centre_gap - lim.gamma) / lim.h) if lim.h > 0 else cmd
            if centre_gap < lim.gamma + lim.h * cmd - SAFETY_MARGIN and v_safe < cmd:
                logs[vid].activations.append(
                    {"t": round(t, 3), "zone": c.ev.zone, "case": "safety_override",
                     "violations": ["rear_end"]}
                )  # fmt: skip
                cmd = max(v_safe, speed[vid] + lim.u_min * dt * 3)
        ls.vehicle.setSpeed(str(vid), cmd)


def _committed_behind(ls, t, ctl, travel, res, place, veh_len, wanted) -> dict[int, Leader]:  # type: ignore[no-untyped-def]
    """leader id (of those in ``wanted``) → the path of its same-lane follower while that one is
    committed to its plan and its v^z crossing (in the leader's coordinates; NaN once it has
    left its zone)."""
    out: dict[int, Leader] = {}
    if not wanted:
        return out
    for f, c in ctl.items():
        lead = res[str(f)].get(ls.VAR_LEADER)
        if not (lead and lead[0]) or int(lead[0]) not in wanted or int(lead[0]) in out:
            continue
        road = place[f].edges[res[str(f)][ls.VAR_ROUTE_INDEX]]
        if not _same_lane(res[lead[0]], place[int(lead[0])], road, ls):
            continue
        gap = lead[1] + veh_len
        end = c.ev.start + c.ev.control_length + c.ev.zone_length - travel[f]
        grid = np.arange(0.0, 30.0, 0.05)
        here = c.target(t)[0]
        path = np.array([c.target(t + g)[0] - here for g in grid])
        path[path > end] = np.nan
        path = path - gap

        def pos(tau: np.ndarray, grid: np.ndarray = grid, path: np.ndarray = path) -> np.ndarray:
            tau = np.asarray(tau, dtype=float)
            out_ = np.interp(tau, grid, path)
            return np.where(tau > grid[-1], np.nan, out_)

        out[int(lead[0])] = pos
    return out


def _planned(ahead: Leader, t: float, ctl, nxt) -> Leader:  # type: ignore[no-untyped-def]
    """The car ahead as it will drive: its zone plan (and its next one, if already queued)
    when it is coordinated, else its current speed held."""
    lid = getattr(ahead, "vehicle", None)
    c = ctl.get(lid)
    if c is None:
        return ahead
    n = nxt.get(lid)
    grid = np.arange(0.0, 60.0, 0.05)
    path = np.array([c.target(t + g)[0] for g in grid])
    if n is not None:
        ts = n.info.t0 - t
        later = grid > ts
        base = c.target(n.info.t0)[0] - n.target(n.info.t0)[0]
        path[later] = [base + n.target(t + g)[0] for g in grid[later]]
    path = path - path[0] + float(ahead(np.zeros(1))[0])

    def pos(tau: np.ndarray) -> np.ndarray:
        tau = np.asarray(tau, dtype=float)
        far = tau > grid[-1]
        out = np.interp(tau, grid, path)
        return np.where(far, path[-1] + (tau - grid[-1]) * (path[-1] - path[-2]) / 0.05, out)

    pos.vehicle = lid  # type: ignore[attr-defined]
    return pos


def _approach(ls, sc, events, ctl, travel, res, place, veh_len, capped) -> None:  # type: ignore[no-untyped-def]
    """Feasibility enforcement before a control zone: over the APPROACH_LENGTH m before it, a
    car's max speed is capped so it can enter with the rear-end gap γ + h·v to the car ahead
    on its lane (Wiedemann alone follows closer). Lifted at entry."""
    lim = sc.limits
    for vid, evs in events.items():
        key = str(vid)
        if vid in ctl or not evs:
            if capped.pop(vid, None) is not None:
                ls.vehicle.setMaxSpeed(key, lim.v_max)
            continue
        d = evs[0].start - travel[vid]
        lead = _lane_leader(ls, res, place, vid, veh_len) if 0 < d <= APPROACH_LENGTH else None
        if lead is None or lim.h <= 0:
            if capped.pop(vid, None) is not None:
                ls.vehicle.setMaxSpeed(key, lim.v_max)
            continue
        gap = float(lead(np.zeros(1))[0])
        cap = max((gap - lim.gamma - 2 * SAFETY_MARGIN) / lim.h, lim.v_min)
        if cap < lim.v_max:
            if capped.get(vid) != cap:
                ls.vehicle.setMaxSpeed(key, cap)
                capped[vid] = cap
        elif capped.pop(vid, None) is not None:
            ls.vehicle.setMaxSpeed(key, lim.v_max)


def _lane_leader(ls, res, place, vid, veh_len) -> Leader | None:  # type: ignore[no-untyped-def]
    """The vehicle ahead on our lane, as a Leader at its current speed (plan coordinates:
    centre distance from our entry point), or None."""
    mine = res[str(vid)]
    lead = mine.get(ls.VAR_LEADER)
    if not (lead and lead[0]):
        return None
    road = place[vid].edges[mine[ls.VAR_ROUTE_INDEX]]
    if not _same_lane(res[lead[0]], place[int(lead[0])], road, ls):
        return None
    d0, v_l = lead[1] + veh_len, res[lead[0]][ls.VAR_SPEED]

    def pos(t: np.ndarray) -> np.ndarray:
        return d0 + v_l * np.asarray(t)

    pos.vehicle = int(lead[0])  # type: ignore[attr-defined]
    return pos


def _same_lane(lead: dict, lead_place: Placement, road: str, ls) -> bool:  # type: ignore[no-untyped-def,type-arg]
    """The leader is on our edge, or just left it for the next one."""
    li = lead[ls.VAR_ROUTE_INDEX]
    if lead_place.edges[li] == road:
        return True
    return li > 0 and lead_place.edges[li - 1] == road
