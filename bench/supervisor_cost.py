"""Cost of the fleet supervisor per 50 Hz tick (CPU time), for bench_mainframe.py: N CAVs spread
evenly over the default city's four loops, cruising live (zones coordinated at run time), every
car's pose fed each tick where its command put it, statuses fresh. Part way through one car in
ten stops dead for 2 s (its pose frozen, its status FAULT), so the supervisor holds the cars
behind and re-plans the stopped ones from where they stand (closed-form profiles, and the cars
that depend on them); those ticks are reported apart, and the re-planning itself is timed per
re-plan event (one stopped car going again, with the cars re-planned after it)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from citysim.freeflow import spread_vehicles
from cityspec import wire
from cityspec.scenario import Scenario, load_scenario
from mainframe.core import CavSpec, CoreSettings, MainframeCore
from mainframe.live import cruise_profiles
from mainframe.supervisor import fleet_for

ROOT = Path(__file__).resolve().parents[1]


def fleet_scenario(n: int) -> Scenario:
    return spread_vehicles(load_scenario(ROOT / "scenarios" / "udssc.yaml"), n)


def supervisor_cost(n: int, ticks: int) -> dict[str, float]:
    """ms of CPU per tick spent in the supervisor: all ticks, and the ticks with re-plans."""
    sc = fleet_scenario(n)
    prof = cruise_profiles(sc)
    specs = [
        CavSpec(v.id, v.route, sc.routes[v.route], ("127.0.0.1", 9), prof[v.id])
        for v in sc.vehicles
    ]
    mf = MainframeCore(specs, CoreSettings(), fleet=fleet_for(sc, live=True))
    sup = mf.supervisor
    assert sup is not None
    routes = [sc.routes[v.route] for v in sc.vehicles]
    dt = 0.02
    mf.command(0.0, "arm")
    mf.command(0.0, "start")
    stopped = np.arange(0, n, 10)
    t_stop = ticks * dt / 3
    frozen: dict[int, tuple[float, float, float]] = {}
    costs, replan_costs = [], []
    events: list[tuple[float, int]] = []  # (CPU s, cars re-planned) per re-plan event
    inner = sup.replanner.replan

    def timed(view, starts, now_plan):  # type: ignore[no-untyped-def]
        c = time.process_time()
        got = inner(view, starts, now_plan)
        spent = time.process_time() - c
        events.extend([(spent / len(starts), len(got) // max(1, len(starts)))] * len(starts))
        return got

    sup.replanner.replan = timed  # type: ignore[method-assign]
    for k in range(ticks + 1):
        now = 1.0 + k * dt
        t = mf.experiment_time(now) or 0.0
        for i, (v, route) in enumerate(zip(sc.vehicles, routes, strict=True)):
            dead = i in stopped and t_stop <= t < t_stop + 2.0
            if dead:
                pose = frozen.setdefault(i, route.pose_at(route.wrap(float(sup.s_meas[i]))))
            else:
                frozen.pop(i, None)
                pose = route.pose_at(route.wrap(float(sup.s_ref[i])))
            mf.on_pose(now, v.id, *pose)
            mf._modes[i] = int(wire.Mode.FAULT if dead else wire.Mode.RUN)
            mf._status_at[i] = now
            mf._status_v[i] = 0.0 if dead else float(sup.v_ref[i])
        before = sum(sup.replans.values())
        c0 = time.process_time()
        mf.tick(now, round(now * 1e6))
        c1 = time.process_time()
        if k > 0:
            (replan_costs if sum(sup.replans.values()) > before else costs).append(c1 - c0)
    # The tick without the supervisor, same fleet, for the difference.
    bare = MainframeCore(specs, CoreSettings())
    bare.command(0.0, "arm")
    bare.command(0.0, "start")
    base = []
    for k in range(ticks + 1):
        now = 1.0 + k * dt
        c0 = time.process_time()
        bare.tick(now, round(now * 1e6))
        base.append(time.process_time() - c0)
    b = float(np.median(base[1:]))
    all_costs = np.array(costs + replan_costs)
    ev = np.array([e[0] for e in events]) * 1e3 if events else np.array([np.nan])
    return {
        "event_ms": float(np.median(ev)),
        "event_max_ms": float(np.max(ev)),
        "events": float(len(events)),
        "cars_per_event": float(np.mean([e[1] for e in events])) if events else float("nan"),
        "profiles": float(sup.replan_profiles),
        "kept": float(sup.replan_kept),
        "replan_max_ms": (float(np.max(replan_costs)) - b) * 1e3 if replan_costs else float("nan"),
        "median_ms": (float(np.median(all_costs)) - b) * 1e3,
        "p99_ms": (float(np.percentile(all_costs, 99)) - b) * 1e3,
        "replan_ms": (float(np.median(replan_costs)) - b) * 1e3 if replan_costs else float("nan"),
        "replan_ticks": float(len(replan_costs)),
        "replans": float(sum(sup.replans.values())),
    }
