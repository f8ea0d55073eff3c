"""The mainframe's sans-IO core: poses, status datagrams and commands in (each with ``now``, the
monotonic time in s), one TRAJECTORY datagram per CAV out on every ``tick``. No sockets, no clock.

The runner (mainframe.runner) calls ``tick(now, wall_us)`` on a 50 Hz grid of absolute deadlines
with ``now`` = the nominal deadline, so experiment times on the wire sit exactly on the grid; the
lock-step simulation calls it with its virtual clock.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cityspec import wire
from cityspec.profiles import SpeedProfile
from cityspec.track import Route
from cityspec.wire_auth import KeyRing
from cityspec.wire_info import decode_car_info, is_car_info
from cityspec.wire_session import Sessions
from mainframe.fleet import CavLink, FleetRow
from mainframe.lifecycle import COMMANDS, FleetState, next_state
from mainframe.packets import TrajectoryBatch
from mainframe.pose_guard import ALARMS, PoseChecks, PoseGuard
from mainframe.preflight import not_driving
from mainframe.profile_bank import HorizonSampler, ProfileBank
from mainframe.roadmap import RoadMap
from mainframe.speed_meter import SpeedMeter
from mainframe.supervisor import Supervisor, SupervisorRules


@dataclass(frozen=True)
class CavSpec:
    """One CAV the mainframe serves."""

    vehicle_id: int
    """id (1..65535), as in the scenario and the CAV's config"""
    route_id: str
    """route id in the scenario"""
    route: Route
    """the route geometry (start pose = route.pose_at(profile.s0))"""
    address: tuple[str, int] | None
    """(host, UDP port) the CAV listens on; None for a human-driven car (never sent a packet)"""
    profile: SpeedProfile
    """its speed profile, testbed scale, times from the experiment start"""
    key: bytes | None = None
    """HMAC key for this CAV's packets (both directions); None = unauthenticated (insecure)"""
    human: bool = False
    """driven by a person: tracked by motion capture and kept clear of, never commanded (its
    packet is built but must not be sent)"""


@dataclass(frozen=True)
class CoreSettings:
    """Timing and safety parameters of the core."""

    rate_hz: float = 50.0
    """Hz, trajectory packets per CAV per second (the runner's tick rate)"""
    horizon_s: float = 2.0
    """s, span of the horizon (the last sample is at t + horizon_s)"""
    sample_period_s: float = 0.05
    """s, horizon sample spacing"""
    pose_max_age_s: float = 0.1
    """s, a pose older than this goes out with POSE_VALID clear"""
    link_timeout_s: float = 0.5
    """s, a CAV without an accepted status for this long has its link 'down'"""
    pose_checks: PoseChecks | None = None
    """plausibility bounds every measured pose must meet (None: only values the wire carries)"""


@dataclass(frozen=True)
class CommandResult:
    """The answer to a lifecycle command."""

    ok: bool
    """True when the transition table allowed it"""
    state: str
    """fleet state after the command"""
    message: str
    """human-readable outcome"""


@dataclass
class TickOutput:
    """One tick's datagrams. ``packets[i]`` goes to ``addresses[i]``; the memoryviews are
    overwritten by the next tick (copy with bytes() to keep one)."""

    packets: list[memoryview]
    addresses: list[tuple[str, int] | None]
    """None for a human-driven car: its packet is built (one batch) but never sent"""
    vehicle_ids: list[int]
    t_us: int = 0
    """µs, the experiment time carried by this tick"""
    started: bool = False
    """True on the tick that set t = 0 of a new epoch"""


_STATUS_ONLY = (wire.MsgType.STATUS,)


class MainframeCore:
    def __init__(
        self,
        cavs: Sequence[CavSpec],
        settings: CoreSettings | None = None,
        seq0: int = 0,
        fleet: tuple[RoadMap, SupervisorRules] | None = None,
        session: int | None = None,
    ) -> None:
        """``fleet``: the map and rules of the fleet supervisor (None: every car is sent its
        plan unchanged, as for a single car on a private track)."""
        self.settings = cfg = settings or CoreSettings()
        ids = [c.vehicle_id for c in cavs]
        if len(set(ids)) != len(ids):
            raise ValueError("duplicate vehicle ids")
        self.cavs = list(cavs)
        self.n = len(cavs)
        self._index = {vid: i for i, vid in enumerate(ids)}
        self.keys = KeyRing(None, {c.vehicle_id: c.key for c in cavs if c.key is not None})
        # A human-driven car sends nothing: a status claiming its id is refused as unknown.
        self._senders = frozenset(c.vehicle_id for c in cavs if not c.human)
        # Sessions only for keyed CAVs (without a key nothing can be protected), and only
        # for configured ids: an unknown id is refused before any state is kept for it.
        self.sessions = Sessions(session, learn=False)
        # CAR_INFO is a seq stream of its own: its own windows, the same mainframe session.
        self.info_sessions = Sessions(self.sessions.own, learn=False)
        self.n_samples = round(cfg.horizon_s / cfg.sample_period_s) + 1
        self.period_us = round(cfg.sample_period_s * 1e6)
        self._max_age_us = round(cfg.pose_max_age_s * 1e6)
        self.bank = ProfileBank([c.profile for c in cavs])
        self._t_rest_us = np.rint(self.bank.t_rest * 1e6)  # inf stays inf: never at rest
        self._t_last_us = np.rint(self.bank.t_last * 1e6)
        self._horizon_us = (self.n_samples - 1) * self.period_us
        self.sampler = HorizonSampler(
            self.bank, self.n_samples, self.period_us, round(1e6 / cfg.rate_hz)
        )
        self.batch = TrajectoryBatch(
            ids,
            [c.route_id for c in cavs],
            [self.keys.signer(v) for v in ids],
            self.n_samples,
            self.period_us,
            self.sessions.own,
        )
        rec = self.batch.rec
        starts = [c.route.pose_at(c.route.wrap(c.profile.s0)) for c in cavs]
        rec["start_x"] = [p[0] for p in starts]
        rec["start_y"] = [p[1] for p in starts]
        rec["start_theta"] = [p[2] for p in starts]
        rec["seq"] = seq0 & wire.U32
        self._seq = np.full(self.n, seq0 & wire.U32, dtype=np.uint32)
        self.px = np.zeros(self.n)
        self.py = np.zeros(self.n)
        self.pth = np.zeros(self.n)
        self.pstamp = np.full(self.n, -np.inf)
        self.state = FleetState.IDLE
        self.epoch = 0
        self.t_start: float | None = None
        self._start_pending = False
        self._frozen_s = self.bank.s0.copy()
        self._last_s = self.bank.s0.copy()
        self._last_t_us = 0
        self.links = [CavLink(c.vehicle_id, c.route_id, c.human) for c in cavs]
        self.speeds = SpeedMeter(self.n)
        """every car's speed as motion capture measures it (ctl status, the desk)"""
        self.status_rejected: Counter[str] = Counter()
        self.status_accepted = 0
        self.poses_unknown = 0
        self.poses_rejected = 0
        checks = cfg.pose_checks
        self._guards = None if checks is None else [PoseGuard(checks) for _ in cavs]
        self.pose_rejects: list[Counter[str]] = [Counter() for _ in cavs]
        """per CAV, rejected poses by reason (mainframe.pose_guard, 'value', 'stale')"""
        self.last_pose_reject: tuple[int, str, int] | None = None
        """(vehicle id, reason, count of that reason) of the latest rejection that is an alarm"""
        self.ticks = 0
        self.packets_built = 0
        self._out = TickOutput(self.batch.packets, [c.address for c in cavs], ids)
        self.supervisor: Supervisor | None = None
        if fleet is not None:
            self.supervisor = Supervisor(
                fleet[0],
                [c.route_id for c in cavs],
                self.bank.s0,
                fleet[1],
                self.bank.eval_rows,
                float(np.max(self.bank.t_last, initial=0.0)),
                self.n_samples,
                cfg.sample_period_s,
                1.0 / cfg.rate_hz,
                ids,
                human=[c.human for c in cavs],
            )
        self._modes = np.full(self.n, -1, dtype=np.int64)
        self._status_at = np.full(self.n, -np.inf)
        self._status_v = np.zeros(self.n)

    # -- inputs -------------------------------------------------------------------------------

    def command(self, now: float, name: str) -> CommandResult:
        """Apply a lifecycle command ('arm' | 'start' | 'stop' | 'idle')."""
        if name not in COMMANDS:
            return CommandResult(False, self.state.value, f"unknown command {name!r}")
        new = next_state(self.state, name)
        if new is None:
            why = f"'{name}' is not allowed in state {self.state.value}"
            return CommandResult(False, self.state.value, why)
        old, self.state = self.state, new
        if name == "arm":
            self.t_start, self._start_pending = None, False
            self._last_s = self.bank.s0.copy()
            if self.supervisor is not None:
                self.supervisor.reset()
        elif name == "start":
            self._start_pending = True  # t = 0 is the next tick, so it lands on the grid
        elif name == "stop":
            self._start_pending = False
            if old == FleetState.RUN:
                self._frozen_s = self._last_s.copy()
            elif old != FleetState.STOP:
                self._frozen_s = self.bank.s0.copy()
        elif name == "idle":
            self.t_start = None
        return CommandResult(True, new.value, f"{old.value} -> {new.value}")

    def on_pose(self, now: float, vehicle_id: int, x: float, y: float, theta: float) -> bool:
        """A measured pose (m, m, rad) of ``vehicle_id`` taken at ``now``; False if unknown."""
        i = self._index.get(vehicle_id)
        if i is None:
            self.poses_unknown += 1
            return False
        # A value the wire cannot carry (beyond its ±1e6 field range, e.g. 1e39 m that would
        # pack as inf in f32) would make every packet of this CAV invalid: refused here, before
        # packing. NaN fails the comparisons too.
        lim = wire.MAX_ABS
        if not (abs(x) <= lim and abs(y) <= lim and abs(theta) <= lim):
            return self._reject_pose(i, "value")
        if now <= self.pstamp[i]:
            if now == self.pstamp[i] and abs(x - self.px[i]) + abs(y - self.py[i]) > 1e-3:
                return self._reject_pose(i, "conflict")  # two poses for one frame: a spoof
            return self._reject_pose(i, "stale")  # reordered or replayed: not news
        if self._guards is not None:
            link = self.links[i]
            wheel = None
            if link.last is not None and link.last_at is not None:
                wheel = (link.last.v, now - link.last_at)
            why = self._guards[i].check(now, x, y, theta, wheel)
            if why is not None:
                return self._reject_pose(i, why)
        self.px[i], self.py[i], self.pth[i], self.pstamp[i] = x, y, theta, now
        return True

    def _reject_pose(self, i: int, reason: str) -> bool:
        self.poses_rejected += 1
        self.pose_rejects[i][reason] += 1
        if reason in ALARMS or reason == "value":
            self.last_pose_reject = (self.cavs[i].vehicle_id, reason, self.pose_rejects[i][reason])
        return False

    def on_status(self, now: float, data: bytes | bytearray | memoryview) -> wire.Status | None:
        """A datagram from the status port: the accepted Status, or None (counted by reason).
        A CAR_INFO (1 Hz) is kept on its CAV's link and also returns None."""
        if is_car_info(data):
            self._on_info(now, data)
            return None
        try:
            msg = wire.decode(data, self.keys, accept=_STATUS_ONLY, vehicles=self._senders)
            assert isinstance(msg, wire.Status)  # decode took status only
            i = self._index[msg.vehicle_id]
            if self.keys.signer(msg.vehicle_id) is not None:
                why = self.sessions.check(msg, now)
                if why is not None:
                    raise wire.WireError(why)
                self.batch.rec["peer_session"][i] = msg.session
        except wire.WireError as err:
            self._reject(data, err.reason)
            return None
        except Exception:  # a codec bug costs one packet, never the daemon
            self._reject(data, "field")
            return None
        self.status_accepted += 1
        self.links[i].on_status(now, msg)
        self._modes[i], self._status_at[i], self._status_v[i] = int(msg.mode), now, msg.v
        return msg

    def _on_info(self, now: float, data: bytes | bytearray | memoryview) -> None:
        try:
            info = decode_car_info(data, self.keys, vehicles=self._senders)
            if self.keys.signer(info.vehicle_id) is not None:
                why = self.info_sessions.check(info, now)
                if why is not None:
                    raise wire.WireError(why)
        except wire.WireError as err:
            self._reject(data, err.reason)
            return
        except Exception:  # a codec bug costs one packet, never the daemon
            self._reject(data, "field")
            return
        self.links[self._index[info.vehicle_id]].on_info(now, info)

    def _reject(self, data: bytes | bytearray | memoryview, reason: str) -> None:
        self.status_rejected[reason] += 1
        if 8 <= len(data) <= wire.MAX_PACKET and bytes(data[:2]) == wire.MAGIC:
            i = self._index.get(int.from_bytes(bytes(data[6:8]), "little"))
            if i is not None:
                self.links[i].on_reject(reason)

    # -- output -------------------------------------------------------------------------------

    def experiment_time(self, now: float) -> float | None:
        """s since the experiment start, or None before it."""
        return None if self.t_start is None else now - self.t_start

    def tick(self, now: float, wall_us: int) -> TickOutput:
        """Build every CAV's TRAJECTORY datagram for time ``now``; ``wall_us`` = tx_us stamp."""
        out = self._out
        out.started = False
        if self._start_pending:
            self._start_pending = False
            self.t_start = now
            self.epoch = (self.epoch + 1) & 0xFFFF
            out.started = True
        t_us = 0 if self.t_start is None else round((now - self.t_start) * 1e6)
        t_us = min(t_us, wire.MAX_T_US)  # the wire's range (about 50 days of one run)
        out.t_us = t_us
        rec = self.batch.rec
        self._seq += np.uint32(1)
        rec["seq"] = self._seq
        rec["tx_us"] = wall_us
        rec["t_us"] = t_us
        rec["epoch"] = self.epoch
        # Ages in whole µs, so "exactly max age" is not lost to float rounding.
        age_us = np.clip(np.rint((now - self.pstamp) * 1e6), 0.0, float(wire.U32))
        valid = age_us <= self._max_age_us
        rec["x"], rec["y"], rec["theta"] = self.px, self.py, self.pth
        self.speeds.update(self.px, self.py, self.pstamp)
        rec["pose_age_us"] = age_us
        samples = rec["samples"]
        tflags = valid.astype(np.uint8)
        if self.state == FleetState.RUN and self.t_start is not None:
            sup = self.supervisor
            if sup is None:
                s, v = self.sampler.at(t_us)
                t_row: int | np.ndarray = t_us
            else:
                s, v = sup.step(
                    now,
                    t_us * 1e-6,
                    self.px,
                    self.py,
                    self.pstamp,
                    self._modes,
                    self._status_at,
                    self._status_v,
                )
                t_row = t_us - np.rint(sup.delay * 1e6)  # each car's own plan time
            # Compared in whole µs, like every time on the wire.
            rec["mode"] = np.where(t_row >= self._t_rest_us, wire.Mode.HOLD, wire.Mode.RUN)
            end = self._t_last_us <= t_row + self._horizon_us
            tflags |= np.where(end, wire.TFLAG_PROFILE_END, 0).astype(np.uint8)
            s_now = s[:, 0]
            rec["s"], rec["v"] = s_now, v[:, 0]
            samples[:, :, 0] = s - s_now[:, None]
            samples[:, :, 1] = v
            self._last_s = s_now
        else:
            held = self._frozen_s if self.state == FleetState.STOP else self.bank.s0
            rec["mode"] = (
                wire.Mode.STOP
                if self.state == FleetState.STOP
                else wire.Mode.ARMED
                if self.state in (FleetState.ARMED, FleetState.RUN)
                else wire.Mode.IDLE
            )
            rec["s"], rec["v"] = held, 0.0
            samples[...] = 0.0
        rec["tflags"] = tflags
        self.batch.sign()
        self.ticks += 1
        self.packets_built += self.n
        self._last_t_us = t_us
        return out

    # -- status -------------------------------------------------------------------------------

    def fleet_rows(self, now: float) -> list[FleetRow]:
        timeout, max_age = self.settings.link_timeout_s, self.settings.pose_max_age_s
        age = now - self.pstamp
        return [
            link.row(now, timeout, self.speeds.speed(i, now, max_age), bool(age[i] <= max_age))
            for i, link in enumerate(self.links)
        ]

    def summary(self, now: float) -> dict[str, object]:
        """State and counters for ``ctl status`` and the logs (JSON-serialisable)."""
        t = self.experiment_time(now)
        return {
            "state": self.state.value,
            "session": f"{self.sessions.own:08x}",
            "epoch": self.epoch,
            "t_s": None if t is None else round(t, 3),
            "cavs": self.n,
            "ticks": self.ticks,
            "packets_built": self.packets_built,
            "status_accepted": self.status_accepted,
            "status_rejected": dict(self.status_rejected),
            "poses_unknown": self.poses_unknown,
            "poses_rejected": self.poses_rejected,
            "pose_rejects": {
                str(c.vehicle_id): dict(r)
                for c, r in zip(self.cavs, self.pose_rejects, strict=True)
                if r
            },
            "fleet": self.fleet_table(now),
            **({"supervisor": self.supervision(20)} if self.supervisor is not None else {}),
        }

    def fleet_table(
        self, now: float, rows: list[FleetRow] | None = None
    ) -> list[dict[str, object]]:
        """The rows of ``ctl status`` (and of the control desk's table), JSON-serialisable;
        ``rows``: ``fleet_rows(now)`` when the caller has them already."""
        return [  # rows are flat: their __dict__ is asdict() at a tenth of the cost
            {**r.__dict__, "why": not_driving(self, i, now)}
            for i, r in enumerate(self.fleet_rows(now) if rows is None else rows)
        ]

    def supervision(self, last_events: int | None = None) -> dict[str, object]:
        """The supervisor's interventions and re-plans per vehicle and its latest events."""
        if self.supervisor is None:
            return {}
        rep = self.supervisor.report()
        if last_events is not None:
            events = rep["events"]
            assert isinstance(events, list)
            rep["events"] = events[-last_events:]
        return rep
