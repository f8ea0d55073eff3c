"""The human-driven cars of a real-time demo's world: the same driver model as ``udssc sim``
(citysim.human: the IDM with seeded variation between drivers, red signals, gap acceptance),
the same drivers for a seed, reacting at 50 Hz of world time to every car on the floor.

Sans-IO: the world hands in its time, the experiment time and the CAVs' true poses and speeds,
and reads the human cars' poses back for its motion capture and its truth.csv.
"""

from __future__ import annotations

import random
from collections.abc import Mapping

import numpy as np

from citysim.human import DriverModel, HumanCar, Traffic, draw_driver
from cityspec.scenario import Scenario

REACT_S = 0.02
"""s (world time), how often the drivers look and react (as in the lock step: 50 Hz)"""


class HumanDrivers:
    """Every human-driven car of a scenario, moved by its driver."""

    def __init__(
        self,
        scenario: Scenario,
        s0: Mapping[int, float],
        seed: int,
        duration: float,
        model: DriverModel | None = None,
    ) -> None:
        """``s0``: vehicle id → start position on its route (m); ``duration``: s of experiment
        time the drivers drive for (then they brake to a stop, as the CAVs do)."""
        self.model = model or DriverModel()
        self.duration = duration
        vehicles = scenario.vehicles
        self.ids = [v.id for v in vehicles]
        self.rows = [i for i, v in enumerate(vehicles) if v.human]
        """indices (scenario order) of the human-driven cars"""
        self.cav_rows = np.array([i for i, v in enumerate(vehicles) if not v.human], dtype=np.intp)
        drivers = {
            i: draw_driver(self.model, scenario, random.Random(f"driver:{seed}:{vehicles[i].id}"))
            for i in self.rows
        }
        self.traffic = Traffic(scenario, [v.route for v in vehicles], drivers, self.model)
        # The marker sits at mid-wheelbase, the body centre (as on the demo's CAVs).
        self.cars = {
            vehicles[i].id: HumanCar(scenario.routes[vehicles[i].route], s0[vehicles[i].id], 0.0)
            for i in self.rows
        }
        self.s = np.array([s0[v] for v in self.ids], dtype=float)
        self.v = np.zeros(len(self.ids))
        self._accel: dict[int, float] = {}
        self._next = 0.0

    def __bool__(self) -> bool:
        return bool(self.rows)

    def advance(
        self,
        now: float,
        dt: float,
        t_exp: float | None,
        cavs: Mapping[int, tuple[float, float, float]],
        removed: set[int],
    ) -> None:
        """Move every human car by ``dt`` (s) to world time ``now``. ``cavs``: vehicle id → (x m,
        y m, v m/s) of the CAVs on the floor; ``removed``: ids lifted off the floor."""
        if now >= self._next:
            self._next = now + REACT_S
            self._react(t_exp, cavs, removed)
        for i in self.rows:
            vid = self.ids[i]
            if vid not in removed:
                self.cars[vid].step(dt, self._accel.get(i, 0.0))

    def _react(
        self,
        t_exp: float | None,
        cavs: Mapping[int, tuple[float, float, float]],
        removed: set[int],
    ) -> None:
        tr = self.traffic
        for i in self.rows:
            car = self.cars[self.ids[i]]
            self.s[i], self.v[i] = car.s, car.v
        rows = self.cav_rows
        if rows.size:
            pts = [cavs.get(self.ids[i], (np.nan, np.nan, 0.0)) for i in rows.tolist()]
            xs = np.array([p[0] for p in pts])
            ys = np.array([p[1] for p in pts])
            hint = np.where(np.isfinite(self.s[rows]), self.s[rows], 0.0)
            self.s[rows] = np.where(
                np.isfinite(xs), tr.map.project(tr.route[rows], hint, np.nan_to_num(xs),
                                                np.nan_to_num(ys)), np.nan,
            )  # fmt: skip
            self.v[rows] = [p[2] for p in pts]
        s = self.s.copy()
        gone = [i for i, vid in enumerate(self.ids) if vid in removed]
        if gone:  # off the floor: nobody yields to it or follows it
            s[gone] = np.nan
        running = t_exp is not None and t_exp <= self.duration
        self._accel = tr.accelerations(
            s, self.v, t_exp if running else None, [i for i in self.rows if i not in gone]
        )

    def poses(self) -> dict[int, tuple[float, float, float]]:
        """vehicle id → (x m, y m, θ rad) of each human car's marker."""
        return {vid: car.pose() for vid, car in self.cars.items()}

    def speeds(self) -> dict[int, float]:
        """vehicle id → m/s."""
        return {vid: car.v for vid, car in self.cars.items()}
