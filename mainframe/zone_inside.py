"""The zone rule for cars already in a conflict zone together: the order in which they go on.

Two cars on conflicting roads are in one zone at once only when one of them came in without
being let in: it could not stop before the line when the zone was taken (it braked as hard as it
may and stopped partly in the zone), or it came in while out of sight (it was seen late, its
pose stale). The zone then counts as occupied by both, and:

- the car that came in later waits where it stands (inside but held) while the earlier one is
  in the zone;
- the earlier car goes on, unless its way out runs into the later car's body (judged with the
  zone footprints, mainframe.zone_footprint): it then stops short of it, and the later car goes
  first if its own way on is clear of the earlier car's body;
- when neither way is clear both stand, and a person must move one of them (the event log
  says which car waits for which).

A car's body counts wherever it may be over its horizon: from where it was measured to where its
horizon ends (a held car: where it stops), or as far as it may have rolled when out of sight.
Per tick only the few pairs of cars in a zone together with one not let in are looked at."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from mainframe.roadmap import RoadMap
from mainframe.zone_footprint import TouchSpans

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

LATE, AFTER, BODY = 1, 2, 3
"""why a car is held for a zone other than at its line: a rival took the zone when it was too
close to stop (mainframe.zone_slots); it came in after a car that is still in; the later car's
body is in its way"""


class ZoneInside:
    """Entry order and body checks of the cars in each zone; one column per car."""

    def __init__(self, roadmap: RoadMap, spans: TouchSpans, lo: FloatArray, n: int) -> None:
        """``lo``: m, per entry, where its widened stretch begins relative to its ``s``."""
        self.map = roadmap
        self.spans = spans
        self.lo = lo
        self.n = n
        self.reset()

    def reset(self) -> None:
        """Forget who came in when: a new experiment."""
        n_e = len(self.map.entries)
        self.entered = np.full((n_e, self.n), np.nan)
        """s, when each car came into each zone (its widened stretch; nan: not in it)"""
        self.unlet = np.zeros((n_e, self.n), dtype=bool)
        """each car in each zone that came in without being let in"""

    @property
    def was_in(self) -> BoolArray:
        """(entries, cars): each car in each zone at the last step"""
        return ~np.isnan(self.entered)

    def step(
        self, t: float, inside: BoolArray, granted: BoolArray, rel: FloatArray, adv: FloatArray
    ) -> tuple[FloatArray, IntArray, IntArray] | None:
        """Per (entry, car): the stop line (m, relative to the car's position; inf: none), the
        row of the car it waits for (−1: none) and why (AFTER, BODY; 0: not held); None
        when no car is held. ``inside`` and ``granted`` (entries, cars) as the zone rule has
        them before this tick's grants, ``rel`` (m) each car's position minus each widened zone
        start, ``adv`` (m, cars) how far each car's body may get over its horizon."""
        came = inside & np.isnan(self.entered)
        self.entered = np.where(inside, np.where(came, t, self.entered), np.nan)
        self.unlet = inside & (self.unlet | (came & ~granted))
        if not self.unlet.any():
            return None
        conflict = self.map.conflict
        lines = np.full(inside.shape, math.inf)
        rivals = np.full(inside.shape, -1)
        kinds = np.zeros(inside.shape, dtype=np.int64)
        cars_in = list(zip(*np.nonzero(inside), strict=True))
        pairs = []
        for q, c in zip(*np.nonzero(self.unlet), strict=True):
            for p, d in cars_in:
                if not conflict[q, p] or d == c:
                    continue
                # Who came in first: the earlier entry, then one let in before one not, then
                # the one farther in (each pair of unlet cars is counted from one side only).
                ec, ed = self.entered[q, c], self.entered[p, d]
                d_unlet = bool(self.unlet[p, d])
                deeper = (rel[p, d], -d) > (rel[q, c], -c)
                if ed < ec or (ed == ec and (not d_unlet or deeper)):
                    pairs.append((int(p), int(d), int(q), int(c)))
                elif ec < ed and not d_unlet:
                    pairs.append((int(q), int(c), int(p), int(d)))
        for p, f, q, s in pairs:
            # f came in first, s after it. Where f's body meets s's, s anywhere it may get to.
            u_f = float(rel[p, f] + self.lo[p])
            u_s = float(rel[q, s] + self.lo[q])
            f_span = self.spans.span(q, p, u_s, u_s + float(adv[s]))
            f_blocked = f_span is not None and _in_the_way(u_f, f_span)
            # Held short of s's body, f gets no farther than that.
            f_reach = float(adv[f])
            if f_span is not None and f_blocked:
                f_reach = min(f_reach, max(f_span[0] - u_f, 0.0))
            s_span = self.spans.span(p, q, u_f, u_f + f_reach)
            s_blocked = s_span is not None and _in_the_way(u_s, s_span)
            if f_span is not None and f_blocked:
                _hold(lines, rivals, kinds, p, f, f_span[0] - u_f, s, BODY)
            if not f_blocked or s_blocked:
                # s stands where it is: its line is the zone's start, behind it.
                _hold(lines, rivals, kinds, q, s, -float(rel[q, s]), f, AFTER)
        return lines, rivals, kinds


def _in_the_way(u: float, span: tuple[float, float]) -> bool:
    """A car at offset ``u`` would run into a body that touches its road over ``span``: it has
    not yet got half way through it (beyond that, going on takes it away from the body)."""
    return u < 0.5 * (span[0] + span[1])


def _hold(
    lines: FloatArray,
    rivals: IntArray,
    kinds: IntArray,
    e: int,
    c: int,
    line: float,
    rival: int,
    kind: int,
) -> None:
    """Hold car ``c`` in entry ``e`` at ``line`` (m from where it is) for ``rival``; the
    nearest line is kept."""
    if line < lines[e, c]:
        lines[e, c], rivals[e, c], kinds[e, c] = line, rival, kind
