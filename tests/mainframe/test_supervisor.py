"""The fleet supervisor, sans-IO, on the two-loop map: poses and statuses in, horizons out.

Cars 1 and 2 cruise one behind the other on loop a; car 3 crosses loop a on loop b."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cityspec import wire
from cityspec.coordination.optimal import Bounds, minimum_time
from cityspec.profiles import constant_profile
from cityspec.scenario import Scenario, load_scenario
from mainframe.core import CavSpec, CoreSettings, MainframeCore
from mainframe.replan import PLAN_SHARE
from mainframe.rescheduler import SLOT_SLACK_S
from mainframe.roadmap import RoadMap
from mainframe.supervisor import fleet_for

TWO_LOOPS = Path(__file__).parents[1] / "cityspec" / "data" / "two_loops.yaml"
V = 0.28


@pytest.fixture
def scenario() -> Scenario:
    return load_scenario(TWO_LOOPS)


def make_core(
    sc: Scenario, s0: dict[int, float] | None = None, speeds: dict[int, float] | None = None
) -> MainframeCore:
    s0 = s0 or {v.id: v.s0 for v in sc.vehicles}
    speeds = speeds or {}
    specs = [
        CavSpec(
            v.id,
            v.route,
            sc.routes[v.route],
            ("127.0.0.1", 9),
            constant_profile(v.id, speeds.get(v.id, V), 120.0, s0=s0[v.id], ramp=2.0),
        )
        for v in sc.vehicles
    ]
    mf = MainframeCore(specs, CoreSettings(), fleet=fleet_for(sc))
    mf.command(0.0, "arm")
    mf.command(0.0, "start")
    return mf


def status(vid: int, seq: int, mode: wire.Mode, v: float) -> bytes:
    return wire.encode_status(
        wire.Status(
            vid, seq, 0, 0, 0, mode, wire.ErrorCode.NONE, 90, 0.0, v, 0.0, 0.0, 0.0, 7800, 0, 0
        )
    )


def horizons(mf: MainframeCore) -> tuple[np.ndarray, np.ndarray]:
    rec = mf.batch.rec
    return rec["s"][:, None] + rec["samples"][:, :, 0], rec["samples"][:, :, 1].astype(float)


def drive(
    mf: MainframeCore,
    sc: Scenario,
    t0: float,
    t1: float,
    *,
    frozen: frozenset[int] = frozenset(),
    faulted: frozenset[int] = frozenset(),
    last: dict[int, float] | None = None,
) -> None:
    """Ticks from t0 to t1 (s); each car's pose is where its last command put it (cars in
    ``frozen`` send no pose, those in ``faulted`` stand still and report FAULT)."""
    last = last if last is not None else {}
    for k in range(round((t1 - t0) / 0.02)):
        now = t0 + k * 0.02
        for i, v in enumerate(sc.vehicles):
            route = sc.routes[v.route]
            if v.id not in last:
                last[v.id] = float(mf.bank.s0[i])
            if v.id in frozen:
                continue
            mf.on_pose(now, v.id, *route.pose_at(route.wrap(last[v.id])))
            bad = v.id in faulted
            mode = wire.Mode.FAULT if bad else wire.Mode.RUN
            mf.on_status(now, status(v.id, round(now * 50), mode, 0.0 if bad else V))
        mf.tick(now, round(now * 1e6))
        s, _ = horizons(mf)
        for i, v in enumerate(sc.vehicles):
            if v.id not in faulted:
                last[v.id] = float(s[i, 0])


def test_a_car_whose_pose_goes_stale_is_kept_clear_where_last_seen(scenario: Scenario) -> None:
    mf = make_core(scenario)
    last: dict[int, float] = {}
    drive(mf, scenario, 1.0, 6.0, last=last)
    seen = last[2]
    drive(mf, scenario, 6.0, 16.0, frozen=frozenset({2}), last=last)
    s, v = horizons(mf)
    lim = scenario.testbed_limits()
    # Car 1 is sent a horizon that ends at rest no closer than γ to where car 2 was last seen.
    assert v[0, -1] == pytest.approx(0.0, abs=1e-4)  # float32 on the wire
    assert s[0, -1] <= seen - lim.gamma + 1e-6
    assert s[0, -1] > seen - lim.gamma - 0.05  # and it comes up to that point
    # Within its braking limits, every horizon sample of the way.
    decel = -np.diff(v[0]) / 0.05
    assert decel.max() <= 2 * abs(lim.u_min) + 1e-9
    rep = mf.supervision()
    events = rep["events"]
    assert isinstance(events, list)
    assert {
        "t": events[0]["t"],
        "vehicle_id": 2,
        "kind": "hold",
        "what": "stop: pose stale",
    } in events
    assert any(e["vehicle_id"] == 1 and e["what"] == "gap to 2" for e in events)
    assert rep["vehicles"]["1"]["interventions"] >= 1  # type: ignore[index]


def test_a_halted_car_resumes_from_where_it_stands(scenario: Scenario) -> None:
    mf = make_core(scenario)
    last: dict[int, float] = {}
    drive(mf, scenario, 1.0, 5.0, last=last)
    stood = last[1]
    drive(mf, scenario, 5.0, 9.0, faulted=frozenset({1}), last=last)  # stopped dead for 4 s
    drive(mf, scenario, 9.0, 9.02, last=last)
    s, v = horizons(mf)
    # Its new command starts where it stands (not 4 s of plan ahead) and accelerates gently.
    assert s[0, 0] == pytest.approx(stood, abs=0.01)
    assert v[0, 0] < 0.01 and np.all(np.diff(v[0]) <= scenario.testbed_limits().u_max * 0.05 + 1e-6)
    rep = mf.supervision()
    assert rep["vehicles"]["1"]["replans"] == 1  # type: ignore[index]
    assert rep["vehicles"]["1"]["delay_s"] > 3.5  # type: ignore[index]


def test_no_car_is_sent_into_an_occupied_zone(scenario: Scenario) -> None:
    m = RoadMap(scenario.routes, scenario.zones)
    x1_b = next(e for e in m.entries if e.zone_id == "x1" and m.route_ids[e.route] == "b")
    x1_a = next(e for e in m.entries if e.zone_id == "x1" and m.route_ids[e.route] == "a")
    # Car 3 stands stopped inside x1 (FAULT); car 1 comes up to x1 on loop a, 1 m before it.
    mf = make_core(scenario, {1: x1_a.s - 1.0, 2: x1_a.s - 2.5, 3: x1_b.s + 0.1})
    last: dict[int, float] = {}
    drive(mf, scenario, 1.0, 12.0, faulted=frozenset({3}), last=last)
    s, v = horizons(mf)
    assert np.all(s[0] < x1_a.s)  # never into the zone
    assert v[0, -1] == pytest.approx(0.0, abs=1e-4)  # float32 on the wire
    assert any("zone x1: 3 first" in str(e["what"]) for e in mf.supervision()["events"])  # type: ignore[union-attr]


def test_the_mainframe_does_not_import_sumo() -> None:
    code = (
        "import sys, mainframe.core, mainframe.runner, mainframe.supervisor, mainframe.live, "
        "mainframe.config, mainframe.cli, mainframe.replan, mainframe.rescheduler, "
        "cityspec.coordination.optimal, cityspec.coordination.coordinator\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('traci', 'libsumo', 'sumolib', 'sumo', 'planner'))\n"
        "print(bad)\n"
        "sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stdout + out.stderr


def _replans(mf: MainframeCore) -> list[dict[str, object]]:
    return [e for e in mf.supervision()["events"] if e["kind"] == "replan"]  # type: ignore[union-attr]


def _within_limits(sc: Scenario, s: np.ndarray, v: np.ndarray) -> None:
    lim = sc.testbed_limits()
    assert np.all(np.diff(s) >= -1e-6)  # never backwards
    assert v.min() >= -1e-6 and v.max() <= lim.v_max + 1e-4  # float32 on the wire
    acc = np.diff(v) / 0.05
    assert acc.max() <= lim.u_max + 1e-3 and acc.min() >= lim.u_min - 1e-3


def test_a_stopped_car_resumes_with_a_closed_form_profile(scenario: Scenario) -> None:
    mf = make_core(scenario)
    sup = mf.supervisor
    assert sup is not None
    last: dict[int, float] = {}
    drive(mf, scenario, 1.0, 5.0, last=last)
    stood = last[1]
    drive(mf, scenario, 5.0, 11.0, faulted=frozenset({1}), last=last)  # 6 s at a standstill
    assert not _replans(mf)  # held, not re-planned, while it reports FAULT
    drive(mf, scenario, 11.0, 11.02, last=last)
    s, v = horizons(mf)
    got = sup.overrides.active[0]
    # From where it stands, at rest, no jump back; within the scenario's limits.
    assert got.s0 == pytest.approx(stood, abs=1e-3) and s[0, 0] == pytest.approx(stood, abs=1e-3)
    assert v[0, 0] < 0.01
    _within_limits(scenario, s[0], v[0])
    # The profile meets the plan at its target at the plan's speed, and runs behind it by the
    # delay it has taken: the plan's time at the target plus that delay is the profile's end.
    p_end, v_end = got.profile.state(got.profile.T)
    assert v_end == pytest.approx(V, abs=1e-6)
    t_plan = float(sup.plan_time(np.array([0]), np.array([got.s0 + p_end]))[0])
    assert t_plan + got.delay == pytest.approx(got.t_end, abs=1e-6)
    assert sup.report()["vehicles"]["1"]["delay_s"] == pytest.approx(got.delay, abs=1e-3)  # type: ignore[index]
    # Nothing holds it (the car ahead is 1 m on): the earliest arrival there is the fastest
    # one from a standstill within the planned bounds, to the re-plan's resolution.
    lim = scenario.testbed_limits()
    b = Bounds(0.0, lim.v_max, PLAN_SHARE * lim.u_min, PLAN_SHARE * lim.u_max)
    t_min = minimum_time(0.0, got.profile.distance, V, b)
    assert t_min <= got.profile.T <= t_min + 0.25
    assert [e["vehicle_id"] for e in _replans(mf)] == [1]
    # It follows the profile: the next ticks' commands lie on it.
    drive(mf, scenario, 11.02, 12.0, last=last)
    s, _ = horizons(mf)
    assert s[0, 0] == pytest.approx(got.s0 + got.profile.p(12.0 - 1.0 - 0.02 - got.t0)[0], abs=2e-3)


def test_the_cars_behind_are_re_planned_after_it(scenario: Scenario) -> None:
    # Car 1 runs 0.45 m behind car 2 (the time gap holds it back); car 2 stops for 4 s.
    mf = make_core(scenario, {1: 0.55, 2: 1.0, 3: 3.0})
    sup = mf.supervisor
    assert sup is not None
    last: dict[int, float] = {}
    drive(mf, scenario, 1.0, 4.0, last=last)
    drive(mf, scenario, 4.0, 8.0, faulted=frozenset({2}), last=last)
    drive(mf, scenario, 8.0, 8.02, last=last)
    ev = _replans(mf)
    assert [e["vehicle_id"] for e in ev] == [2, 1]  # it first, then the car behind it
    assert str(ev[1]["what"]).startswith("behind 2")
    s, v = horizons(mf)
    lim = scenario.testbed_limits()
    assert set(sup.overrides.active) == {0, 1}
    for row in (0, 1):
        _within_limits(scenario, s[row], v[row])
    # Car 1's new horizon keeps the gap to car 2's new one.
    assert np.all(s[0] <= s[1] - lim.gamma - lim.h * v[0] + 1e-3)


def test_a_re_planned_car_enters_a_zone_at_the_earliest_free_slot(scenario: Scenario) -> None:
    m = RoadMap(scenario.routes, scenario.zones)
    e_a = next(k for k, e in enumerate(m.entries) if e.zone_id == "x1" and e.route == 0)
    e_b = next(k for k, e in enumerate(m.entries) if e.zone_id == "x1" and e.route == 1)
    x1_a, x1_b = m.entries[e_a], m.entries[e_b]
    # Car 1 stands 0.6 m before x1 on loop a (FAULT; from rest it needs about 0.36 m to reach
    # the zone speed before x1's widened stretch) while car 3 crawls into x1 on loop b at
    # 0.05 m/s; car 1 may go again once car 3 is in the zone, 4 s before car 3 is out.
    mf = make_core(
        scenario,
        {1: x1_a.s - 0.6, 2: x1_a.s + 1.5, 3: x1_b.s - 0.25},
        speeds={3: 0.05},
    )
    sup = mf.supervisor
    assert sup is not None
    last: dict[int, float] = {}
    drive(mf, scenario, 1.0, 8.0, faulted=frozenset({1}), last=last)
    assert sup.zones.holders[e_b, 2]  # car 3 is in x1
    t_out = float(sup.zones.t_out[e_b, 2])
    drive(mf, scenario, 8.0, 8.02, last=last)
    got = sup.overrides.active[0]
    assert got.entry == e_a
    # Not before car 3 is predicted out, and no later than the re-plan's resolution after.
    slot = t_out + sup.rules.slot_margin_s + SLOT_SLACK_S
    assert slot - 1e-6 <= got.t_end <= slot + 0.03
    lim = scenario.testbed_limits()
    b = Bounds(0.0, lim.v_max, PLAN_SHARE * lim.u_min, PLAN_SHARE * lim.u_max)
    t_replan = float(_replans(mf)[0]["t"])  # type: ignore[arg-type]
    assert got.t0 >= t_replan  # it may wait where it stands first
    # The queue binds: from a standstill it could have been there sooner.
    assert slot > t_replan + minimum_time(0.0, got.profile.distance, V, b) + 0.5
    s, v = horizons(mf)
    _within_limits(scenario, s[0], v[0])
    assert "zone x1 at t = " in str(_replans(mf)[0]["what"])
