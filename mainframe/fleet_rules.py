"""The fleet supervisor's safety parameters (testbed scale) and how they follow from a
scenario."""

from __future__ import annotations

from dataclasses import dataclass

from cityspec.scenario import Scenario
from mainframe.roadmap import RoadMap


@dataclass(frozen=True)
class SupervisorRules:
    """Safety parameters, testbed scale."""

    gamma: float
    """m, standstill distance between two cars' route positions (car length + gap)"""
    h: float
    """s, time gap"""
    brake: float
    """m/s², braking a held car plans with (|u_min|)"""
    emergency_brake: float
    """m/s², hardest braking a horizon may ask"""
    accel: float
    """m/s², acceleration when catching up with the plan (u_max)"""
    car_length: float
    """m, bumper to bumper"""
    car_width: float = 0.10
    """m, side to side"""
    live: bool = False
    """True: no precomputed plan; zone slots go first come, first served"""
    lag_reset_m: float = 0.05
    """m, a car this far from its command is re-planned from its measured state"""
    pose_stale_s: float = 0.1
    """s, a pose older than this is stale"""
    status_timeout_s: float = 0.5
    """s, a car without a status for this long is not trusted to follow its horizon"""
    release_s: float = 10.0
    """s without pose and status after which a car counts as taken off the floor"""
    lookahead_m: float = 2.5
    """m, how far ahead a car ahead is looked for"""
    stop_margin_s: float = 0.35
    """s, how long a car whose pose went stale may still have driven before stopping"""
    v_max: float = 0.3332
    """m/s, the fastest a re-planned profile may ask (the scenario's v_max)"""
    v_min: float = 0.08
    """m/s, the control zones' speed floor (a re-plan from a standstill starts below it)"""
    slot_margin_s: float = 0.03
    """s, a car enters a zone no sooner than this after a rival is predicted to leave it (the
    cars' tracking errors: 0.03 s is 8 mm at 0.28 m/s)"""


def fleet_for(scenario: Scenario, live: bool = False) -> tuple[RoadMap, SupervisorRules]:
    """The supervisor's map and rules for ``scenario`` (testbed scale)."""
    lim = scenario.testbed_limits()
    rules = SupervisorRules(
        gamma=lim.gamma,
        h=lim.h,
        brake=abs(lim.u_min),
        emergency_brake=2.0 * abs(lim.u_min),
        accel=lim.u_max,
        car_length=scenario.vehicle.length,
        car_width=scenario.vehicle.width,
        live=live,
        v_max=lim.v_max,
        v_min=lim.v_min,
    )
    return RoadMap(scenario.routes, scenario.zones), rules
