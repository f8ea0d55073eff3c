"""The fleet supervisor's log of why it holds each car: an intervention counted when a car starts
being held, an event for each change of reason, and the report of it all. Reasons are kept as
codes (kind and two numbers), so a tick where nothing changed costs no string."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from cityspec import wire
from mainframe.zone_inside import AFTER, BODY, LATE

if TYPE_CHECKING:
    from mainframe.supervisor import Supervisor

IntArray = npt.NDArray[np.int64]

_FAULT, _STOP = int(wire.Mode.FAULT), int(wire.Mode.STOP)
_NONE, _HOLD, _ZONE, _GAP, _CATCH_UP = range(5)
_ZONE_OTHER = 4  # + mainframe.zone_inside's code: a zone hold other than a wait at the line
_STALE, _NO_STATUS, _REPORTS, _HELD = range(4)


def log_reasons(
    sup: Supervisor,
    t: float,
    plan_ok: npt.NDArray[np.bool_],
    hold: npt.NDArray[np.bool_],
    changed: npt.NDArray[np.bool_],
    fresh: npt.NDArray[np.bool_],
    status_ok: npt.NDArray[np.bool_],
    modes: IntArray,
    zone_why: tuple[IntArray, IntArray],
    leader: IntArray,
    gap_first: npt.NDArray[np.bool_],
) -> None:
    """Count an intervention when a car starts being held, and log each change of reason."""
    zp, zc = zone_why
    work = ~plan_ok
    bad = (modes == _FAULT) | (modes == _STOP)
    cause = np.where(~fresh, _STALE, np.where(~status_ok, _NO_STATUS, _HELD))
    cause[fresh & status_ok & bad] = _REPORTS
    moved = work & ~hold & changed
    gap = moved & (leader >= 0) & ((zp < 0) | gap_first)
    zone = moved & ~gap & (zp >= 0)
    # hold implies work: a held car is never on its plan.
    late = sup.zones.late
    zone_kind = np.where(late > 0, late + _ZONE_OTHER, _ZONE)
    kind = np.where(hold, _HOLD, np.where(gap, _GAP, np.where(zone, zone_kind, moved * _CATCH_UP)))
    a = np.where(hold, cause, np.where(gap, leader, np.where(zone, zp, 0)))
    b = np.where(hold & (cause == _REPORTS), modes, np.where(zone, zc, 0))
    old = sup._code
    diff = ((kind != old[0]) | (a != old[1]) | (b != old[2])).nonzero()[0]
    if diff.size == 0:
        return
    code = np.stack([kind, a, b])
    sup._code[:, diff] = code[:, diff]
    for i in diff.tolist():
        kind_i, a_i, b_i = (int(x) for x in code[:, i])
        why = ""
        if kind_i == _HOLD:
            why = "stop: " + _cause_text(a_i, b_i)
        elif kind_i == _ZONE:
            why = f"zone {sup.map.entries[a_i].zone_id}: {sup.ids[b_i]} first"
        elif kind_i in _ZONE_TEXT:
            zone_id = sup.map.entries[a_i].zone_id
            why = _ZONE_TEXT[kind_i].format(zone=zone_id, other=sup.ids[b_i])
        elif kind_i == _GAP:
            why = f"gap to {sup.ids[a_i]}"
        elif kind_i == _CATCH_UP:
            why = "catching up with its plan"
        if why != sup.reason[i]:
            if why and not sup.reason[i]:
                sup.interventions[sup.ids[i]] += 1
            if why:
                sup._event(t, i, "hold", why)
            sup.reason[i] = why


_ZONE_TEXT = {
    _ZONE_OTHER + LATE: "zone {zone}: {other} first, too close to stop: braking hard",
    _ZONE_OTHER + AFTER: "zone {zone}: in it after {other}, waits until {other} is out",
    _ZONE_OTHER + BODY: "zone {zone}: {other} stands in its way",
}


def _cause_text(cause: int, mode: int) -> str:
    if cause == _STALE:
        return "pose stale"
    if cause == _NO_STATUS:
        return "no status"
    return f"car reports {wire.Mode(mode).name}" if cause == _REPORTS else "held"


def report(sup: Supervisor) -> dict[str, object]:
    """Interventions and re-plans per vehicle, re-planned profiles, and the latest events."""
    return {
        "vehicles": {
            str(v): {
                "interventions": sup.interventions[v],
                "replans": sup.replans[v],
                "delay_s": round(float(sup.delay[i]), 3),
                "holding": sup.reason[i],
            }
            for i, v in enumerate(sup.ids)
        },
        "released": sorted(sup.released),
        "profiles": {
            "replans_with_profile": sup.replan_profiles,
            "followed_to_end": sup.replan_kept,
        },
        "events_total": sup.events_total,
        "events": list(sup.events),
    }
