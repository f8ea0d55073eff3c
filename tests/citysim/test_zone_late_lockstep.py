"""Lock step on the two-loop map: car 2 is lost by the motion capture just as car 3, on the
crossing loop, is too close to x2 to stop before it. Out of sight, car 2 is taken to occupy x2 as
far as it could have rolled, so car 3 brakes as hard as it may, stops partly in x2, waits there
until car 2 is seen out of it, and then goes on; car 2 waits for car 3. Nothing touches and both
complete their loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from citysim.faults import parse_fault
from citysim.freeflow import free_flow_profiles
from citysim.lockstep import SimOptions, run_lockstep
from citysim.overlaps import STEP, route_positions, zone_overlaps
from citysim.summary import build_summary
from cityspec.scenario import load_scenario
from mainframe.fleet_rules import fleet_for
from mainframe.zone_slots import ZoneSlots

TWO_LOOPS = Path(__file__).parents[1] / "cityspec" / "data" / "two_loops.yaml"


def test_a_car_too_close_to_stop_for_a_zone_taken_out_of_sight_waits_in_it_and_both_finish() -> (
    None
):
    sc = load_scenario(TWO_LOOPS)
    run_s = 40.0
    res = run_lockstep(
        sc,
        free_flow_profiles(sc, run_s + 5.0),
        SimOptions(duration=run_s, faults=(parse_fault("occlude:2@10.15+3"),)),
    )
    summ = build_summary(res)
    assert summ["collisions"] == []
    assert zone_overlaps(sc, res.traces, run_s) == []
    loops = {v["id"]: v["loop_time_s"] for v in summ["vehicles"]}
    assert loops[2] is not None and loops[3] is not None  # no deadlock: both went round
    events = res.supervision["events"]
    assert isinstance(events, list)
    holds = [(e["t"], e["what"]) for e in events if e["vehicle_id"] == 3 and e["kind"] == "hold"]
    late = [t for t, what in holds if what == "zone x2: 2 first, too close to stop: braking hard"]
    assert late and 10.15 <= late[0] <= 10.4
    assert any(what == "zone x2: in it after 2, waits until 2 is out" for _, what in holds)
    # Car 3 stopped partly in x2's stretch, no farther than braking at 2·|u_min| takes it from
    # where it was when held; it stood there until car 2 was seen again (13.15 s), then went.
    m, rules = fleet_for(sc)
    e = next(
        k for k, e in enumerate(m.entries) if e.zone_id == "x2" and m.route_ids[e.route] == "b"
    )
    start = float(ZoneSlots(m, np.array([0, 0, 1]), rules).start[e])
    tr = next(tr for tr in res.traces if tr.vehicle_id == 3)
    t = np.asarray(tr.t[::STEP])
    s = route_positions(sc, tr)
    at = int(np.searchsorted(t, late[0]))
    v_at = (s[at] - s[at - 2]) / (t[at] - t[at - 2])
    stood = (t > 11.5) & (t < 13.0)
    assert np.ptp(s[stood]) < 0.005  # at rest
    stop = float(s[stood].mean())
    assert start < stop < s[at] + v_at**2 / (2 * rules.emergency_brake) + 0.03
    assert s[t > 16.0][0] > start + 0.5  # on through x2 once car 2 was seen out of it
