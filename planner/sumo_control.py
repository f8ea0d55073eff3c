"""Commands for the vehicles under their zones' profiles in SUMO: the profile tracked with a
position feedback, our own rear-end check in place of SUMO's while a vehicle is controlled, and
the entry gap enforced on the approach to a control zone."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cityspec.coordination.coordinator import InfoSet
from cityspec.coordination.optimal import Leader, ZonePlan
from cityspec.scenario import Scenario
from planner.network import Network
from planner.sumo_routes import Placement

if TYPE_CHECKING:
    from planner.sumo_sim import ZoneEvent

SPEED_MODE_OFF = 32  # all of SUMO's checks off (safe speed, accel bounds, right of way, red)
SPEED_MODE_DEFAULT = 31
SAFETY_MARGIN = 0.5  # m, tolerance before our rear-end check overrides a profile
POSITION_GAIN = 1.0  # 1/s, feedback of position error on top of the profile's speed
APPROACH_LENGTH = 30.0  # m before a control zone where the entry gap is enforced


class Controlled:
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


def lane_id(sc: Scenario, net: Network, zone: str, route: str) -> str:
    z = next(z for z in sc.zones if z.id == zone)
    c = z.crossing(route)
    assert c is not None
    r = net.routes[route]
    i, _ = r.locate(c.s * sc.scale - 1e-6)
    return r.edges[i]


def control(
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
            target = Controlled(ev, info, plan, lim.v_z)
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
        if lead and lead[0] and same_lane(res[lead[0]], place[int(lead[0])], road, ls):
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
        if not same_lane(res[lead[0]], place[int(lead[0])], road, ls):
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


def approach(ls, sc, events, ctl, travel, res, place, veh_len, capped) -> None:  # type: ignore[no-untyped-def]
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
    if not same_lane(res[lead[0]], place[int(lead[0])], road, ls):
        return None
    d0, v_l = lead[1] + veh_len, res[lead[0]][ls.VAR_SPEED]

    def pos(t: np.ndarray) -> np.ndarray:
        return d0 + v_l * np.asarray(t)

    pos.vehicle = int(lead[0])  # type: ignore[attr-defined]
    return pos


def same_lane(lead: dict, lead_place: Placement, road: str, ls) -> bool:  # type: ignore[no-untyped-def,type-arg]
    """The leader is on our edge, or just left it for the next one."""
    li = lead[ls.VAR_ROUTE_INDEX]
    if lead_place.edges[li] == road:
        return True
    return li > 0 and lead_place.edges[li - 1] == road
