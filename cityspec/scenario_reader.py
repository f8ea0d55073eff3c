"""Reading a scenario's YAML tree: typed access that names the key path on every error, the
track segments, and the signals' green windows."""

from __future__ import annotations

import math
from typing import Any

from cityspec.errors import ConfigError
from cityspec.track import Arc, Line, Segment


class TreeReader:
    """Typed access to the YAML tree that reports the key path on every error."""

    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, where: str, message: str) -> ConfigError:
        return ConfigError(message, file=self.file, where=where)

    def mapping(
        self, node: Any, where: str, required: set[str], optional: set[str]
    ) -> dict[str, Any]:
        if not isinstance(node, dict):
            raise self.fail(where, f"expected a mapping, got {type(node).__name__}")
        unknown = sorted(str(k) for k in node if k not in required | optional)
        if unknown:
            allowed = ", ".join(sorted(required | optional))
            raise self.fail(where, f"unknown key {unknown[0]!r} (allowed: {allowed})")
        missing = sorted(required - set(node))
        if missing:
            raise self.fail(where, f"missing key {missing[0]!r}")
        return node

    def number(
        self, node: Any, where: str, *, positive: bool = False, nonneg: bool = False
    ) -> float:
        if isinstance(node, bool) or not isinstance(node, (int, float)):
            raise self.fail(where, f"expected a number, got {node!r}")
        val = float(node)
        if not math.isfinite(val):
            raise self.fail(where, f"{node!r} is not finite")
        if positive and not val > 0.0:
            raise self.fail(where, f"must be > 0, got {node!r}")
        if nonneg and val < 0.0:
            raise self.fail(where, f"must be >= 0, got {node!r}")
        return val

    def string(self, node: Any, where: str) -> str:
        if not isinstance(node, (str, int)) or isinstance(node, bool) or str(node) == "":
            raise self.fail(where, f"expected a name, got {node!r}")
        return str(node)

    def point(self, node: Any, where: str) -> tuple[float, float]:
        if not isinstance(node, list) or len(node) != 2:
            raise self.fail(where, f"expected [x, y], got {node!r}")
        return self.number(node[0], f"{where}[0]"), self.number(node[1], f"{where}[1]")

    def seq(self, node: Any, where: str) -> list[Any]:
        if not isinstance(node, list):
            raise self.fail(where, f"expected a list, got {type(node).__name__}")
        return node


def read_segment(r: TreeReader, node: Any, where: str) -> Segment:
    if not isinstance(node, dict) or node.get("type") not in ("line", "arc"):
        got = node.get("type") if isinstance(node, dict) else node
        raise r.fail(f"{where}.type", f"expected 'line' or 'arc', got {got!r}")
    if node["type"] == "line":
        m = r.mapping(node, where, {"id", "type", "start", "end"}, set())
        sid = r.string(m["id"], f"{where}.id")
        start, end = r.point(m["start"], f"{where}.start"), r.point(m["end"], f"{where}.end")
        if math.hypot(end[0] - start[0], end[1] - start[1]) <= 0.0:
            raise r.fail(where, f"line {sid} has zero length")
        return Line(sid, start, end)
    m = r.mapping(node, where, {"id", "type", "center", "radius", "start_deg", "sweep_deg"}, set())
    sid = r.string(m["id"], f"{where}.id")
    sweep = r.number(m["sweep_deg"], f"{where}.sweep_deg")
    if sweep == 0.0 or abs(sweep) > 360.0:
        raise r.fail(f"{where}.sweep_deg", f"must be non-zero and within ±360, got {sweep:g}")
    return Arc(
        sid,
        r.point(m["center"], f"{where}.center"),
        r.number(m["radius"], f"{where}.radius", positive=True),
        math.radians(r.number(m["start_deg"], f"{where}.start_deg")),
        math.radians(sweep),
    )


def read_green_windows(
    r: TreeReader, node: Any, where: str, cycle: float
) -> tuple[tuple[float, float], ...]:
    """One window ``[start, end]`` or a list of them; each in the cycle, start != end, and the
    windows of one route apart from each other (touching is allowed)."""
    many = isinstance(node, list) and any(isinstance(x, list) for x in node)
    items = [(x, f"{where}[{j}]") for j, x in enumerate(node)] if many else [(node, where)]
    out: list[tuple[float, float]] = []
    for window, ww in items:
        if not isinstance(window, list) or len(window) != 2:
            raise r.fail(ww, f"expected [start_s, end_s] or a list of them, got {window!r}")
        a, b = r.point(window, ww)
        if not (0.0 <= a <= cycle and 0.0 <= b <= cycle) or a == b:
            raise r.fail(
                ww,
                f"need start != end, both in [0, cycle_s ({cycle:g})], got [{a:g}, {b:g}] "
                "(start > end wraps through the cycle end)",
            )
        out.append((a, b))
    out.sort()
    for i, wa in enumerate(out):
        for wb in out[i + 1 :]:
            hit = _spans_meet(wa, wb, cycle)
            if hit is not None:
                raise r.fail(
                    where,
                    f"windows [{wa[0]:g}, {wa[1]:g}] and [{wb[0]:g}, {wb[1]:g}] overlap from "
                    f"{hit[0]:g} to {hit[1]:g} s",
                )
    return tuple(out)


def _green_spans(a: float, b: float, cycle: float) -> list[tuple[float, float]]:
    return [(a, b)] if a < b else [(a, cycle), (0.0, b)]


def _spans_meet(
    wa: tuple[float, float], wb: tuple[float, float], cycle: float
) -> tuple[float, float] | None:
    """(from, to) s where two windows are both green, or None."""
    for x0, x1 in _green_spans(*wa, cycle):
        for y0, y1 in _green_spans(*wb, cycle):
            if x0 < y1 and y0 < x1:
                return max(x0, y0), min(x1, y1)
    return None


def check_greens(
    r: TreeReader, where: str, green: dict[str, tuple[tuple[float, float], ...]], cycle: float
) -> None:
    """Two routes of one intersection may never be green at once."""
    items = list(green.items())
    for i, (ra, wins_a) in enumerate(items):
        for rb, wins_b in items[i + 1 :]:
            for wa in wins_a:
                for wb in wins_b:
                    hit = _spans_meet(wa, wb, cycle)
                    if hit is not None:
                        raise r.fail(
                            where,
                            f"routes {ra} and {rb} are both green from {hit[0]:g} to {hit[1]:g} s",
                        )
