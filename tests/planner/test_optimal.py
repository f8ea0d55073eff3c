"""Closed-form energy-optimal profiles: hand-derived values, constrained cases, properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cityspec.coordination.optimal import Bounds, solve, unconstrained_coefficients

PAPER = Bounds(v_min=2.0, v_max=8.33, u_min=-3.0, u_max=3.0, gamma=6.0, h=0.5)


def test_coefficients_hand_derived() -> None:
    # v0=5, vm=7, D=45, T=7: a = 72/49 - 540/343 = -36/343, b = 270/49 - 34/7 = 32/49
    a, b = unconstrained_coefficients(5.0, 7.0, 45.0, 7.0)
    assert a == pytest.approx(-36 / 343, abs=1e-12)
    assert b == pytest.approx(32 / 49, abs=1e-12)


def test_cruise_is_zero_control() -> None:
    plan = solve(7.0, 45.0, 45.0 / 7.0, 7.0, PAPER)
    assert plan.case == "unconstrained"
    assert plan.energy() == pytest.approx(0.0, abs=1e-18)
    assert plan.v(np.linspace(0, plan.T, 11)) == pytest.approx(np.full(11, 7.0))


def test_energy_closed_form() -> None:
    # E = ½∫(a t + b)² = ½(a²T³/3 + a b T² + b² T)
    a, b = unconstrained_coefficients(5.0, 7.0, 45.0, 7.0)
    plan = solve(5.0, 45.0, 7.0, 7.0, PAPER)
    expected = 0.5 * (a * a * 7**3 / 3 + a * b * 7**2 + b * b * 7)
    assert plan.energy() == pytest.approx(expected, rel=1e-12)


def test_v_max_arc_hand_derived() -> None:
    # v0 = vm = 7, D = 45, T = 5.6: unconstrained peak > 8.33. Symmetric speed arc:
    # d = 1.33, K = 3(8.33*5.6 - 45) = 4.944, c = K / (2 d^1.5), t1 = t3 = c sqrt(d).
    plan = solve(7.0, 45.0, 5.6, 7.0, PAPER)
    assert plan.case == "v_max_arc"
    d = 8.33 - 7.0
    c = 3 * (8.33 * 5.6 - 45.0) / (2 * d**1.5)
    t1 = c * math.sqrt(d)
    kinds = [p.kind for p in plan.pieces]
    assert kinds == ["unconstrained", "v_max", "unconstrained"]
    assert plan.pieces[0].duration == pytest.approx(t1, rel=1e-12)
    assert plan.pieces[1].duration == pytest.approx(5.6 - 2 * t1, rel=1e-12)
    assert float(plan.v(5.6)[0]) == pytest.approx(7.0, abs=1e-9)
    assert float(plan.p(5.6)[0]) == pytest.approx(45.0, abs=1e-9)
    assert plan.v(np.linspace(0, 5.6, 500)).max() <= 8.33 + 1e-9


def test_v_min_arc() -> None:
    plan = solve(7.0, 45.0, 13.0, 7.0, PAPER)  # unconstrained dips to 1.69 m/s
    assert plan.case == "v_min_arc"
    assert plan.feasible
    assert plan.v(np.linspace(0, 13, 2000)).min() >= 2.0 - 1e-9
    assert float(plan.p(13.0)[0]) == pytest.approx(45.0, abs=1e-9)


def test_u_max_arc_then_unconstrained() -> None:
    # slow entry, early arrival: the unconstrained start would need more than 3 m/s²
    tight = Bounds(v_min=0.5, v_max=20.0, u_min=-3.0, u_max=3.0)
    _a, b = unconstrained_coefficients(2.0, 7.0, 45.0, 6.0)
    assert b > 3.0
    plan = solve(2.0, 45.0, 6.0, 7.0, tight)
    assert plan.case == "u_max_arc"
    assert [p.kind for p in plan.pieces] == ["u_max", "unconstrained"]
    second = plan.pieces[1]
    assert second.u0 == pytest.approx(3.0, abs=1e-6)  # u continuous at the junction
    assert float(plan.p(6.0)[0]) == pytest.approx(45.0, abs=1e-9)
    assert float(plan.v(6.0)[0]) == pytest.approx(7.0, abs=1e-9)
    assert plan.u(np.linspace(0, 6, 600)).max() <= 3.0 + 1e-6


def test_u_min_arc_at_the_end() -> None:
    tight = Bounds(v_min=0.5, v_max=20.0, u_min=-3.0, u_max=3.0)
    a, b = unconstrained_coefficients(7.0, 2.0, 45.0, 6.0)
    assert a * 6.0 + b < -3.0
    plan = solve(7.0, 45.0, 6.0, 2.0, tight)
    assert plan.case == "u_min_arc"
    assert [p.kind for p in plan.pieces] == ["unconstrained", "u_min"]
    assert float(plan.p(6.0)[0]) == pytest.approx(45.0, abs=1e-9)
    assert float(plan.v(6.0)[0]) == pytest.approx(2.0, abs=1e-9)
    assert plan.u(np.linspace(0, 6, 600)).min() >= -3.0 - 1e-6


def test_t_m_moved_when_too_early() -> None:
    # T below D/v_max can never be met: the arrival moves to the nearest feasible later time
    plan = solve(7.0, 45.0, 45.0 / 8.33 - 0.3, 7.0, PAPER)
    assert plan.case.endswith("+t_m_moved")
    assert plan.T_requested < plan.T
    assert plan.feasible


def test_infeasible_is_reported() -> None:
    plan = solve(7.0, 45.0, 45.0 / 2.0 + 10.0, 7.0, PAPER, max_shift=1.0)
    assert plan.case == "infeasible"
    assert "v_min" in plan.violations
    assert not plan.feasible


def test_rear_end_constraint_moves_arrival() -> None:
    # leader 15 m ahead creeping at 3 m/s: the follower must arrive much later than cruising
    def leader(t: np.ndarray) -> np.ndarray:
        return 15.0 + 3.0 * np.asarray(t)

    plan = solve(7.0, 45.0, 45.0 / 7.0, 7.0, PAPER, leader=leader, max_shift=20.0)
    t = np.linspace(0, plan.T, 400)
    assert plan.case.endswith("+t_m_moved")
    assert np.all(leader(t) - plan.p(t) >= PAPER.gamma + PAPER.h * plan.v(t) - 1e-6)


def _integrate(u: np.ndarray, t: np.ndarray, v0: float) -> tuple[float, float]:
    v = v0 + np.concatenate([[0.0], np.cumsum((u[1:] + u[:-1]) / 2 * np.diff(t))])
    p = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(t))])
    return float(p[-1]), float(v[-1])


@settings(max_examples=60, deadline=None)
@given(
    v0=st.floats(3.0, 8.0),
    vm=st.floats(3.0, 8.0),
    D=st.floats(20.0, 60.0),
    stretch=st.floats(0.9, 1.4),
    eps=st.floats(-0.5, 0.5).filter(lambda e: abs(e) > 1e-3),
)
def test_boundary_conditions_and_minimal_energy(
    v0: float, vm: float, D: float, stretch: float, eps: float
) -> None:
    T = stretch * 2 * D / (v0 + vm)
    loose = Bounds(v_min=0.1, v_max=50.0, u_min=-50.0, u_max=50.0)
    plan = solve(v0, D, T, vm, loose)
    assert plan.case == "unconstrained"
    assert abs(float(plan.p(T)[0]) - D) < 1e-9 * max(1.0, D)
    assert abs(float(plan.v(T)[0]) - vm) < 1e-9 * max(1.0, vm)
    # perturb with the Legendre polynomials P2, P3 on [0, T]: orthogonal to 1 and t, so the
    # boundary conditions still hold; the energy must grow
    t = np.linspace(0, T, 20001)
    x = 2 * t / T - 1
    phi = eps * ((3 * x * x - 1) / 2 + (5 * x**3 - 3 * x) / 2)
    u = plan.u(t)
    pert = u + phi
    p_end, v_end = _integrate(pert, t, v0)
    assert p_end == pytest.approx(D, abs=1e-5)
    assert v_end == pytest.approx(vm, abs=1e-5)
    e0 = 0.5 * np.trapezoid(u * u, t)
    e1 = 0.5 * np.trapezoid(pert * pert, t)
    assert e0 == pytest.approx(plan.energy(), rel=1e-6, abs=1e-9)
    assert e1 > e0


@settings(max_examples=60, deadline=None)
@given(v0=st.floats(2.5, 8.3), D=st.floats(30.0, 60.0), T=st.floats(3.0, 30.0))
def test_never_silent(v0: float, D: float, T: float) -> None:
    plan = solve(v0, D, T, 7.0, PAPER, max_shift=5.0)
    t = np.linspace(0, plan.T, 1500)
    if plan.feasible:
        assert plan.v(t).max() <= PAPER.v_max + 1e-6
        assert plan.v(t).min() >= PAPER.v_min - 1e-6
        assert plan.u(t).max() <= PAPER.u_max + 1e-6
        assert plan.u(t).min() >= PAPER.u_min - 1e-6
        assert abs(float(plan.p(plan.T)[0]) - D) < 1e-6
        assert abs(float(plan.v(plan.T)[0]) - 7.0) < 1e-6
    else:
        assert plan.case == "infeasible" and plan.violations


@settings(max_examples=30, deadline=None)
@given(v0=st.floats(2.5, 8.3), D=st.floats(30.0, 60.0), T=st.floats(4.0, 20.0))
def test_scalar_state_matches_vectorized(v0: float, D: float, T: float) -> None:
    plan = solve(v0, D, T, 7.0, PAPER, max_shift=5.0)
    for t in np.linspace(0, plan.T + 2.0, 23):
        p, v = plan.state(float(t))
        assert p == pytest.approx(float(plan.p(t)[0]), abs=1e-9)
        assert v == pytest.approx(float(plan.v(t)[0]), abs=1e-9)
