"""The demo world's human drivers (sans-IO): they stand before the start, follow the car ahead
on their lane (a CAV too, measured by its true pose) down to the IDM's jam gap, drive on when
that car is lifted off the floor, and are the lock step's seeded drivers."""

from __future__ import annotations

import random
from dataclasses import replace
from pathlib import Path

import pytest

from citysim.human import DriverModel, draw_driver
from citysim.world_humans import REACT_S, HumanDrivers
from cityspec.scenario import load_scenario

FIXTURE = Path(__file__).parents[1] / "cityspec" / "data" / "two_loops.yaml"


def _drivers() -> tuple[HumanDrivers, tuple[float, float, float]]:
    sc = load_scenario(FIXTURE)
    vehicles = tuple(replace(v, driver="human" if v.id == 1 else "cav") for v in sc.vehicles)
    sc = replace(sc, vehicles=vehicles)
    h = HumanDrivers(sc, {v.id: v.s0 for v in sc.vehicles}, seed=7, duration=60.0)
    x, y, _ = sc.routes["a"].pose_at(1.0)  # CAV 2 stands at s = 1.0 on the same lane
    return h, (x, y, 0.0)


def _drive(h: HumanDrivers, cav2: tuple[float, float, float], t0: float, t1: float,
           removed: set[int], start: float | None = 0.0) -> None:  # fmt: skip
    n = round((t1 - t0) / 0.01)
    for k in range(1, n + 1):
        now = t0 + 0.01 * k
        t_exp = None if start is None else now - start
        h.advance(now, 0.01, t_exp, {2: cav2, 3: (3.0, 1.5, 0.0)}, removed)


def test_a_human_driver_follows_a_standing_cav_then_drives_on_when_it_is_gone() -> None:
    h, cav2 = _drivers()
    car = h.cars[1]
    _drive(h, cav2, 0.0, 5.0, set(), start=None)  # before the start: it stands
    assert (car.s, car.v) == (0.0, 0.0)
    _drive(h, cav2, 5.0, 45.0, set(), start=5.0)
    d = h.traffic.drivers[0]
    gap = 1.0 - car.s - 0.2  # bumper to bumper (cars 0.2 m long)
    assert car.v < 1e-3 and d.jam_gap * 0.9 < gap < d.jam_gap + 0.02
    _drive(h, cav2, 45.0, 65.0, {2}, start=5.0)  # CAV 2 lifted off the floor
    assert car.s > 1.2
    x, y, _ = h.poses()[1]
    assert (x, y) == pytest.approx(h.cars[1].pose()[:2]) and h.speeds()[1] == car.v


def test_the_same_seeded_drivers_as_the_lock_step() -> None:
    h, _ = _drivers()
    sc = h.traffic.sc
    assert h.traffic.drivers[0] == draw_driver(DriverModel(), sc, random.Random("driver:7:1"))
    assert h.rows == [0] and REACT_S == 0.02
