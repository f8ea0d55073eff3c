"""One coordinator per conflict zone (paper §3.2): a FIFO queue, L_i / C_i, the earliest
feasible t^m.

The coordinator decides nothing: it numbers vehicles as they enter the control zone, relays
the previous vehicle's information set, and each vehicle computes its own t^m and profile
(cityspec.coordination.optimal). Pure Python, no simulator, no clock: callers pass ``t`` in.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from cityspec.coordination.optimal import (
    Bounds,
    Leader,
    ZonePlan,
    earliest_plan,
    minimum_time,
    no_plan_reason,
    solve,
)
from cityspec.errors import UdsscError


@dataclass(frozen=True)
class InfoSet:
    """Y_i, recorded once at entry: what vehicle i shares with the next in the queue."""

    vehicle: int
    """Vehicle id."""
    index: int
    """Unique identity i (1-based position in the FIFO queue at entry, never reused)."""
    lane: str
    """Approach (road and lane) the vehicle enters on."""
    t0: float
    """s, time of entry into the control zone (t_i^0)."""
    p0: float
    """m, position inside the control zone at t_i^0 (0 at its start)."""
    v0: float
    """m/s, speed at t_i^0."""
    same_lane: tuple[int, ...]
    """L_i: vehicle ids in the queue on the same lane (rear-end risk)."""
    conflicting: tuple[int, ...]
    """C_i: vehicle ids in the queue on a different road (lateral risk)."""
    t_m: float
    """s, time the vehicle enters the conflict zone (t_i^m), after any move for feasibility."""
    t_m_recursion: float
    """s, the lower bound on t_i^m: the later of the queue spacing behind i−1 and the
    time-optimal (bang-bang) arrival; t_m is the earliest feasible time at or after it."""
    case: str
    """Solver case (cityspec.coordination.optimal.ZonePlan.case)."""
    violations: tuple[str, ...]
    """Constraints the plan still violates (empty when feasible)."""
    t_admit: float | None = None
    """s, the step it entered the control zone and was queued; t0 is later when it was still
    crossing the previous zone at v^z then (back-to-back zones)."""


@dataclass(frozen=True)
class ZoneGeometry:
    """A conflict zone as the coordinator sees it (full scale)."""

    zone_id: str
    """Zone name."""
    control_length: float
    """m, L: control-zone length on every approach."""
    lengths: dict[str, float]
    """m, S per approach lane (a roundabout's portion differs by route)."""
    kind: str = "merge"
    """'intersection' (roads part after the zone), 'merge' or 'roundabout' (they share it)."""
    car_length: float = 0.0
    """m, ℓ: a car occupies the zone from its nose entering to its tail leaving, S + ℓ."""


class InfeasiblePlan(UdsscError):
    """No profile within the limits exists for a vehicle entering a control zone."""

    def __init__(self, vehicle: int, zone: str, t: float, reason: str) -> None:
        self.vehicle, self.zone, self.t, self.reason = vehicle, zone, t, reason
        super().__init__(
            f"no feasible plan for vehicle {vehicle} in the control zone of {zone} "
            f"(entered at t = {t:.2f} s): {reason}"
        )


def spacing(
    geom: ZoneGeometry, prev_lane: str, lane: str, gamma: float, h: float, v_z: float
) -> float:
    """m, the gap g in t_i^m ≥ t_{i−1}^m + g/v^z (both cross at v^z).

    Same lane: the rear-end distance δ = γ + h·v^z. Another lane: the leader's whole
    occupancy S_{i−1} + ℓ (its nose at the zone start until its tail has left it), so the
    follower's nose enters as the leader's tail leaves; at a merge or roundabout, where the
    two then share the road, at least δ as well.
    """
    delta = gamma + h * v_z
    if prev_lane == lane:
        return delta
    occ = geom.lengths.get(prev_lane, max(geom.lengths.values())) + geom.car_length
    return occ if geom.kind == "intersection" else max(occ, delta)


@dataclass
class _Member:
    info: InfoSet
    plan: ZonePlan


@dataclass
class Coordinator:
    """The FIFO queue of one conflict zone and the information sets it relays."""

    zone: ZoneGeometry
    bounds: Bounds
    v_z: float
    seed: int = 0
    queue: list[_Member] = field(default_factory=list)
    history: list[InfoSet] = field(default_factory=list)
    _next_index: int = 1

    def __post_init__(self) -> None:
        self._rng = random.Random(f"{self.seed}:{self.zone.zone_id}")

    def admit(
        self,
        t: float,
        entries: Sequence[tuple[int, str, float, float]],
        leaders: dict[int, Leader] | None = None,
        holds: dict[int, tuple[float, float]] | None = None,
        followers: dict[int, Leader] | None = None,
    ) -> list[tuple[InfoSet, ZonePlan]]:
        """Vehicles entering the control zone at time t: (id, lane, p0, v0) each.

        Simultaneous entries are ordered at random (seeded). ``leaders`` maps a vehicle id to
        a Leader function (position in that vehicle's coordinates: 0 where it is at t, time
        since t) for the rear-end check against a vehicle ahead that is outside this queue;
        vehicles ahead in the queue on the same lane are checked automatically. ``holds``
        maps a vehicle still crossing the previous zone at v0 to (s, m) it keeps doing so:
        it is queued now, and its plan starts from where that ends (InfoSet.t0, p0).
        ``followers`` maps a vehicle to the car behind it on its lane that is committed to
        its own plan (same coordinates as ``leaders``, NaN once it may replan): the plan keeps
        that car's rear-end gap too when it can (case ``+follower_unprotected`` when not).
        Returns (Y_i, plan) per admitted vehicle, in queue order.
        """
        order = list(entries)
        if len(order) > 1:
            self._rng.shuffle(order)
        out = []
        for vid, lane, p0, v0 in order:
            lead = (leaders or {}).get(vid)
            behind = (followers or {}).get(vid)
            dt, dp = (holds or {}).get(vid, (0.0, 0.0))
            if dt > 0:
                lead = None if lead is None else _shifted(lead, dt, dp)
                behind = None if behind is None else _shifted(behind, dt, dp)
            out.append(self._admit_one(t + dt, vid, lane, p0 + dp, v0, lead, t, behind))
        return out

    def _admit_one(
        self,
        t: float,
        vid: int,
        lane: str,
        p0: float,
        v0: float,
        ext_leader: Leader | None,
        t_admit: float,
        follower: Leader | None = None,
    ) -> tuple[InfoSet, ZonePlan]:
        L = self.zone.control_length
        D = L - p0
        same = tuple(m.info.vehicle for m in self.queue if m.info.lane == lane)
        other = tuple(m.info.vehicle for m in self.queue if m.info.lane != lane)
        prev = self.queue[-1] if self.queue else None
        b = self.bounds
        not_before = 0.0
        ahead = [m for m in self.queue if m.info.lane == lane]
        for m in (prev, ahead[-1] if ahead else None):  # i−1, and the last of L_i
            if m is not None:
                g = spacing(self.zone, m.info.lane, lane, b.gamma, b.h, self.v_z)
                not_before = max(not_before, m.info.t_m + g / self.v_z - t)
        leader = ext_leader
        if ahead:
            leader = _queue_leader(ahead[-1], t, p0)
        bounds = b
        if v0 < b.v_min:  # entered slower than v_min: held to at least its entry speed
            bounds = replace(b, v_min=0.999 * v0)
        plan = None
        if follower is not None:
            try:
                plan = self._plan(t, vid, v0, D, bounds, leader, not_before, follower)
            except InfeasiblePlan:
                held = self._hold_for(follower, t, vid, v0, D, bounds, leader, not_before)
                if held is not None:
                    plan, hold = held
                    t, p0, D = t + hold, p0 + v0 * hold, D - v0 * hold
                    not_before -= hold
        if plan is None:
            plan = self._plan(t, vid, v0, D, bounds, leader, not_before)
            if follower is not None:
                plan = replace(plan, case=plan.case + "+follower_unprotected")
        if bounds is not b:
            plan = replace(plan, case=plan.case + "+entry_below_v_min")
        t_lower = t + max(not_before, minimum_time(v0, D, self.v_z, bounds))
        info = InfoSet(
            vid,
            self._next_index,
            lane,
            t,
            p0,
            v0,
            same,
            other,
            t + plan.T,
            t_lower,
            plan.case,
            plan.violations,
            t_admit,
        )
        self._next_index += 1
        member = _Member(info, plan)
        self.queue.append(member)
        self.history.append(info)
        return info, plan

    def _hold_for(
        self,
        follower: Leader,
        t: float,
        vid: int,
        v0: float,
        D: float,
        bounds: Bounds,
        leader: Leader | None,
        not_before: float,
    ) -> tuple[ZonePlan, float] | None:
        """Keep v0 until the committed car behind is free to replan (a cruise arc where its
        rear-end constraint is active), then the earliest feasible plan: (plan, hold s)."""
        grid = np.arange(0.0, 30.0, 0.05)
        free = np.nonzero(~np.isfinite(follower(grid)))[0]
        if free.size == 0:
            return None
        hold = float(grid[free[0]])
        if hold <= 0 or v0 * hold >= D:
            return None
        if leader is not None:
            tt = grid[: free[0] + 1]
            if np.any(leader(tt) - v0 * tt < bounds.gamma + bounds.h * v0 - 1e-6):
                return None
        try:
            lead = None if leader is None else _shifted(leader, hold, v0 * hold)
            plan = self._plan(t + hold, vid, v0, D - v0 * hold, bounds, lead, not_before - hold)
        except InfeasiblePlan:
            return None
        return replace(plan, case=plan.case + "+held_for_follower"), hold

    def _plan(
        self,
        t: float,
        vid: int,
        v0: float,
        D: float,
        bounds: Bounds,
        leader: Leader | None,
        not_before: float,
        follower: Leader | None = None,
    ) -> ZonePlan:
        """The earliest feasible energy-optimal plan; the proven-feasible trapezoid when no
        optimal piecing exists; InfeasiblePlan when neither does."""
        zid = self.zone.zone_id
        why = no_plan_reason(v0, D, self.v_z, bounds)
        if why is not None:
            raise InfeasiblePlan(vid, zid, t, why)
        lane_s = max(self.zone.lengths.values()) + self.zone.car_length
        after = lane_s / self.v_z  # crossing the zone at v^z: the gap must hold there too
        plan = earliest_plan(
            v0, D, self.v_z, bounds, leader, max(not_before, 0.0), after=after, follower=follower
        )
        if plan is not None:
            if not_before > 0 and not_before + 0.01 < plan.T:
                plan = replace(plan, case=plan.case + "+t_m_moved", T_requested=not_before)
            return plan
        T0 = max(not_before, minimum_time(v0, D, self.v_z, bounds) * 1.001)
        plan = solve(v0, D, T0, self.v_z, bounds, leader)
        if plan.feasible and plan.case.startswith("trapezoid") and follower is None:
            return plan
        if not_before > 0:
            slow = earliest_plan(v0, D, self.v_z, bounds, leader, after=after)
            if slow is not None:
                raise InfeasiblePlan(
                    vid,
                    zid,
                    t,
                    f"the queue needs arrival {not_before:.2f} s after entry, but within "
                    f"v_min {bounds.v_min:.2f} m/s and the rear-end gap no plan is that slow",
                )
        reason = "the rear-end gap to the car ahead cannot be kept within the bounds"
        raise InfeasiblePlan(vid, zid, t, reason)

    def leave(self, vid: int) -> None:
        """Vehicle vid left the conflict zone: drop it from the queue."""
        self.queue = [m for m in self.queue if m.info.vehicle != vid]


def _shifted(lead: Leader, dt: float, dp: float) -> Leader:
    """A leader seen from a plan that starts dt s and dp m later."""

    def pos(t):  # type: ignore[no-untyped-def]
        return lead(np.asarray(t) + dt) - dp

    return pos


def _queue_leader(m: _Member, t_follower_entry: float, p0_follower: float) -> Leader:
    """The queued leader's position in the follower's plan coordinates (0 where the follower
    entered, t since the follower's entry)."""
    shift = t_follower_entry - m.info.t0
    p_off = m.info.p0 - p0_follower

    def pos(t: np.ndarray) -> np.ndarray:
        return m.plan.p(t + shift) + p_off

    return pos
