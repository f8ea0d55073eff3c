"""The supervisor's own horizons (mainframe.horizons.integrate) against a straightforward
reference: every row stepped on Python floats, one bound after another; and the re-planned
profiles laid over the plan (mainframe.replan.Overrides.lay_over) against one profile at a time.
The busy cases are the live city of 100 cars where one car in ten stops dead for 2 s (the
supervisor benchmark's fleet), and lock-step runs with faults; every call the supervisor makes
there is recorded and replayed."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mainframe.supervisor as supervisor_mod
from citysim.faults import parse_fault
from citysim.freeflow import spread_vehicles
from citysim.overlaps import fault_run
from cityspec import wire
from cityspec.scenario import Scenario, load_scenario
from mainframe.core import CavSpec, CoreSettings, MainframeCore
from mainframe.fleet_rules import SupervisorRules
from mainframe.horizons import integrate
from mainframe.live import cruise_profiles
from mainframe.replan import Overrides
from mainframe.supervisor import fleet_for

ROOT = Path(__file__).parents[2]
FloatArray = npt.NDArray[np.float64]
Call = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
Recorded = list[tuple[Call, SupervisorRules, float]]
TOL = 1e-9  # m and m/s
DT = 0.05
RULES = SupervisorRules(gamma=0.3, h=0.5, brake=0.5, emergency_brake=1.0, accel=0.5, car_length=0.2)


def reference(
    s0: FloatArray,
    v0: FloatArray,
    target: FloatArray,
    lead: FloatArray,
    v_lead: FloatArray,
    stop: FloatArray,
    r: SupervisorRules,
    dt: float,
) -> tuple[FloatArray, FloatArray]:
    """Each row on its own, step by step: the new speed is the least of the speed it can still
    stop from before the car ahead's own stop or the stop line, the time gap's speed, the
    target and one step of acceleration, and no less than one step of hard braking."""
    m, k_n = target.shape
    s_out, v_out = np.empty((m, k_n)), np.empty((m, k_n))
    for i in range(m):
        s, v = float(s0[i]), max(float(v0[i]), 0.0)
        s_out[i, 0], v_out[i, 0] = s, v
        for k in range(1, k_n):
            lead_g = float(lead[i, k]) - r.gamma
            room = min(lead_g + float(v_lead[i, k]) ** 2 / (2 * r.brake), float(stop[i, k]))
            s_pred = s + v * dt
            vn = min(
                math.sqrt(max(room - s_pred, 0.0) * (2 * r.brake)),
                max(lead_g - s_pred, 0.0) * (1.0 / r.h),
                max(float(target[i, k]), 0.0),
                v + r.accel * dt,
            )
            vn = max(vn, v - r.emergency_brake * dt)
            s = s + (v + vn) * (0.5 * dt)
            v = vn
            s_out[i, k], v_out[i, k] = s, v
    return s_out, v_out


def reference_lay_over(
    ov: Overrides,
    rows: npt.NDArray[np.int64] | None,
    t_us: npt.NDArray[np.int64],
    s: FloatArray,
    v: FloatArray,
) -> None:
    """Each active profile on its own, sampled where it has not ended."""
    for i, rp in ov.active.items():
        if rows is None:
            k = i
        else:
            hit = np.flatnonzero(rows == i)
            if hit.size == 0:
                continue
            k = int(hit[0])
        tau = t_us[k] * 1e-6 - rp.t0
        on = tau < rp.profile.T
        if np.any(on):
            p_on, v_on = rp.sample(np.maximum(tau[on], 0.0))
            s[k, on] = rp.s0 + p_on
            v[k, on] = np.maximum(v_on, 0.0)


def _assert_same(call: Call, r: SupervisorRules, dt: float) -> tuple[FloatArray, FloatArray]:
    """The reference's s and v, once they are checked equal to integrate's."""
    got_s, got_v = integrate(*call, r, dt)
    want_s, want_v = reference(*call, r, dt)
    assert got_s.shape == want_s.shape
    np.testing.assert_allclose(got_s, want_s, rtol=0.0, atol=TOL)
    np.testing.assert_allclose(got_v, want_v, rtol=0.0, atol=TOL)
    return want_s, want_v


@pytest.fixture
def recorded(monkeypatch: pytest.MonkeyPatch) -> Iterator[Recorded]:
    """Every integrate call the supervisor makes, its arguments copied."""
    calls: Recorded = []
    inner = supervisor_mod.integrate

    def spy(*args):  # type: ignore[no-untyped-def]
        *arrays, r, dt = args
        calls.append((tuple(np.array(a, copy=True) for a in arrays), r, dt))  # type: ignore[arg-type]
        return inner(*args)

    monkeypatch.setattr(supervisor_mod, "integrate", spy)
    yield calls


def _fleet(n: int) -> Scenario:
    """n cars spread evenly over the default city's loops (the supervisor benchmark's fleet)."""
    return spread_vehicles(load_scenario(ROOT / "scenarios" / "udssc.yaml"), n)


def _live_city(n: int, ticks: int, t_stop: float) -> None:
    """The live city, every pose where its command put it; one car in ten stops dead (pose
    frozen, status FAULT) for 2 s from ``t_stop``."""
    sc = _fleet(n)
    prof = cruise_profiles(sc)
    specs = [
        CavSpec(v.id, v.route, sc.routes[v.route], ("127.0.0.1", 9), prof[v.id])
        for v in sc.vehicles
    ]
    mf = MainframeCore(specs, CoreSettings(), fleet=fleet_for(sc, live=True))
    sup = mf.supervisor
    assert sup is not None
    routes = [sc.routes[v.route] for v in sc.vehicles]
    mf.command(0.0, "arm")
    mf.command(0.0, "start")
    frozen: dict[int, tuple[float, float, float]] = {}
    for k in range(ticks + 1):
        now = 1.0 + k * 0.02
        t = mf.experiment_time(now) or 0.0
        for i, (v, route) in enumerate(zip(sc.vehicles, routes, strict=True)):
            dead = i % 10 == 0 and t_stop <= t < t_stop + 2.0
            if dead:
                pose = frozen.setdefault(i, route.pose_at(route.wrap(float(sup.s_meas[i]))))
            else:
                frozen.pop(i, None)
                pose = route.pose_at(route.wrap(float(sup.s_ref[i])))
            mf.on_pose(now, v.id, *pose)
            mf._modes[i] = int(wire.Mode.FAULT if dead else wire.Mode.RUN)
            mf._status_at[i] = now
            mf._status_v[i] = 0.0 if dead else float(sup.v_ref[i])
        mf.tick(now, round(now * 1e6))
    assert sum(sup.replans.values()) > 0  # the stopped cars went again, re-planned


def _check_all(calls: Recorded) -> dict[str, int]:
    """Check every recorded call against the reference; how many rows were held still,
    followed the car ahead at the time gap all along, or had another bound (a stop, the target,
    acceleration) bind."""
    out = {"standing": 0, "gap": 0, "other": 0}
    for call, r, dt in calls:
        s, v = _assert_same(call, r, dt)
        sp = s[:, :-1] + v[:, :-1] * dt
        gap = (call[3][:, 1:] - r.gamma - sp) / r.h
        on_gap = np.all(np.abs(v[:, 1:] - gap) < 1e-12, axis=1)
        still = np.all(v == 0.0, axis=1)
        out["standing"] += int(np.sum(still))
        out["gap"] += int(np.sum(on_gap & ~still))
        out["other"] += int(np.sum(~on_gap & ~still))
    return out


def test_busy_live_city_matches_the_reference(
    recorded: Recorded, monkeypatch: pytest.MonkeyPatch
) -> None:
    laid = {"all rows": 0, "some rows": 0}
    inner = Overrides.lay_over

    def spy(ov, rows, t_us, s, v):  # type: ignore[no-untyped-def]
        want_s, want_v = s.copy(), v.copy()
        reference_lay_over(ov, rows, t_us, want_s, want_v)
        inner(ov, rows, t_us, s, v)
        np.testing.assert_array_equal(s, want_s)
        np.testing.assert_array_equal(v, want_v)
        laid["all rows" if rows is None else "some rows"] += bool(np.any(want_s != s) or ov.active)

    monkeypatch.setattr(Overrides, "lay_over", spy)
    _live_city(100, 200, 0.4)
    assert laid["all rows"] > 30 and laid["some rows"] > 0  # profiles laid over, both ways
    assert len(recorded) == 201  # every tick from the start
    kinds = _check_all(recorded)
    # The case is busy: rows of every kind, in the same calls.
    assert kinds["standing"] > 50 and kinds["gap"] > 2000 and kinds["other"] > 500


@pytest.mark.parametrize("spec", ["occlude:8@3+3", "stall:12@3+2"])
def test_faulted_lockstep_runs_match_the_reference(recorded: Recorded, spec: str) -> None:
    sc = load_scenario(ROOT / "scenarios" / "udssc.yaml")
    got = fault_run(sc, cruise_profiles(sc), (parse_fault(spec),), 8.0, live=True)
    assert got.collisions == 0
    assert recorded
    assert sum(c[0][0].size for c in recorded) > 200  # rows the supervisor wrote
    _check_all(recorded)


def test_a_single_row_and_no_row() -> None:
    k = 40
    one = (
        np.array([1.0]),
        np.array([0.2]),
        np.full((1, k), 0.3),
        np.full((1, k), 1.5),
        np.full((1, k), 0.1),
        np.full((1, k), math.inf),
    )
    _assert_same(one, RULES, DT)
    none = tuple(np.empty((0, *a.shape[1:])) for a in one)
    s, v = integrate(*none, RULES, DT)  # type: ignore[arg-type]
    assert s.shape == (0, k) and v.shape == (0, k)


def test_a_car_standing_behind_a_standing_car_stays_put() -> None:
    k = 40
    s0 = np.array([2.0, 5.0, 7.25])
    lead = np.full((3, k), math.inf)
    lead[:2] = np.array([2.3, 5.1])[:, None]  # γ behind it, and closer than γ
    stop = np.full((3, k), math.inf)
    stop[2] = 7.25  # on its stop line
    call = (s0, np.zeros(3), np.full((3, k), 0.3), lead, np.zeros((3, k)), stop)
    s, v = integrate(*call, RULES, DT)
    assert np.all(s == s0[:, None]) and np.all(v == 0.0)
    _assert_same(call, RULES, DT)


@st.composite
def _cases(draw: st.DrawFn) -> tuple[Call, float]:
    m = draw(st.integers(1, 24))
    k = draw(st.sampled_from([2, 5, 40]))
    seed = draw(st.integers(0, 2**32 - 1))
    base = draw(st.sampled_from([0.0, 37.5, 4000.0]))  # m, unwrapped positions grow
    rng = np.random.default_rng(seed)
    s0 = base + rng.uniform(0.0, 2.0, m)
    v0 = rng.choice([0.0, -0.01, 0.1, 0.28, 0.33], m)
    target = np.repeat(rng.choice([0.0, 0.15, 0.28, 0.3332, -0.1], m)[:, None], k, axis=1)
    ramp = rng.random(m) < 0.3
    target[ramp] *= np.linspace(0.0, 1.0, k)[None, :]
    # The car ahead: none, standing, or moving on at a speed; from within γ to beyond reach.
    gap0 = rng.uniform(0.1, 2.0, m)
    v_l = rng.choice([0.0, 0.1, 0.28], m)
    brake_at = rng.integers(0, k, m)
    t = np.arange(k) * 0.05
    v_lead = np.where(np.arange(k)[None, :] < brake_at[:, None], v_l[:, None], 0.0)
    lead = (s0 + gap0)[:, None] + np.cumsum(v_lead, axis=1) * 0.05 - v_lead[:, :1] * 0.05
    none = rng.random(m) < 0.2
    lead[none], v_lead[none] = math.inf, 0.0
    stop = np.full((m, k), math.inf)
    lined = rng.random(m) < 0.4
    line = s0 + rng.uniform(-0.05, 1.0, m)
    release = rng.uniform(0.0, 3.0, m)
    stop[lined] = np.where(t[None, :] < release[lined, None], line[lined, None], math.inf)
    at_line = rng.random(m) < 0.15  # standing exactly on its own line
    s0[at_line & lined] = line[at_line & lined]
    v0[at_line & lined] = 0.0
    return (s0, v0, target, lead, v_lead, stop), draw(st.sampled_from([0.05, 0.02]))


@settings(max_examples=300, deadline=None)
@given(_cases())
def test_random_rows_match_the_reference(case: tuple[Call, float]) -> None:
    call, dt = case
    _assert_same(call, RULES, dt)
