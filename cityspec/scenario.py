"""Scenario files (docs/scenario.md): the map, routes, conflict and control zones, vehicles and
limits. ``load_scenario`` validates everything and raises ConfigError naming the file, the key
path and the problem."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from cityspec.errors import ConfigError
from cityspec.scenario_checks import (
    check_routes,
    check_vehicle_starts,
    check_vehicles,
    check_zone_geometry,
    check_zones,
)
from cityspec.scenario_reader import TreeReader, check_greens, read_green_windows, read_segment
from cityspec.track import Arc, Route, Segment

ZONE_TYPES = ("intersection", "roundabout", "merge")


@dataclass(frozen=True)
class VehicleGeometry:
    """The testbed car."""

    wheelbase: float = 0.11
    """m, axle to axle"""
    max_steer: float = math.radians(25.0)
    """rad, steering limit either way"""
    length: float = 0.20
    """m, bumper to bumper"""
    width: float = 0.10
    """m, side to side"""

    @property
    def min_radius(self) -> float:
        """m, tightest turning radius: wheelbase / tan(max_steer)"""
        return self.wheelbase / math.tan(self.max_steer)


@dataclass(frozen=True)
class Limits:
    """Planner limits; full scale in a scenario, see Scenario.testbed_limits()."""

    v_min: float
    """m/s, lowest speed inside control zones"""
    v_max: float
    """m/s, highest speed"""
    u_min: float
    """m/s², strongest braking (< 0)"""
    u_max: float
    """m/s², strongest acceleration (> 0)"""
    gamma: float
    """m, standstill gap between car centres"""
    h: float
    """s, time gap: rear-end safety distance is gamma + h·v"""
    v_z: float
    """m/s, speed inside conflict zones and at control-zone exits"""
    v_urban: float
    """m/s, cruising speed outside control zones"""


@dataclass(frozen=True)
class Crossing:
    """Where a route passes through a conflict zone."""

    route: str
    """route id"""
    s: float
    """m, route position where the zone begins"""
    length: float
    """m, the zone's length along this route (S)"""
    control_length: float
    """m, the control zone upstream of ``s`` on this route (L)"""


@dataclass(frozen=True)
class Signal:
    """Fixed-time signal of the baseline scenario."""

    cycle_s: float
    """s, cycle length"""
    green: dict[str, tuple[tuple[float, float], ...]]
    """route id → its green windows, (start, end) s within the cycle in order of start; start >
    end wraps through the cycle end. A route with no window is red."""

    def is_green(self, route: str, t: float) -> bool:
        """True while ``route`` has green at time ``t`` (s, any origin: taken modulo the cycle)."""
        x = t % self.cycle_s
        return any(a <= x < b if a < b else (x >= a or x < b) for a, b in self.green.get(route, ()))


@dataclass(frozen=True)
class ConflictZone:
    """A conflict zone with its control zones."""

    id: str
    """zone name"""
    type: str
    """intersection, roundabout or merge"""
    length: float
    """m, S: the zone's default length along each crossing route"""
    control_length: float
    """m, L: default control-zone length upstream on every approach"""
    crossings: tuple[Crossing, ...]
    """the routes through the zone"""
    signal: Signal | None = None
    """baseline signal, or None"""
    priority: tuple[str, ...] = ()
    """route ids in order of right of way (baseline, unsignalized): the first is the main
    road; empty means the order of ``crossings``"""

    def crossing(self, route: str) -> Crossing | None:
        return next((c for c in self.crossings if c.route == route), None)

    def right_of_way(self) -> tuple[str, ...]:
        """route ids, main road first"""
        return self.priority or tuple(c.route for c in self.crossings)


DRIVERS = ("cav", "human")
"""who may drive a vehicle of a scenario"""


@dataclass(frozen=True)
class VehicleSpec:
    """A vehicle of the scenario."""

    id: int
    """vehicle id"""
    route: str
    """route id"""
    s0: float
    """m, start position on the route"""
    ego: bool
    """one of the measured ego vehicles"""
    driver: str = "cav"
    """who drives it: ``cav`` (commanded by the mainframe) or ``human`` (tracked, not commanded)"""

    @property
    def human(self) -> bool:
        """driven by a person or its own controller: tracked, never sent a trajectory"""
        return self.driver == "human"


@dataclass(frozen=True)
class Scenario:
    """A loaded, validated scenario. Map quantities are testbed metres; limits are full scale."""

    name: str
    """scenario name"""
    scale: float
    """full-scale length / testbed length"""
    floor: tuple[float, float]
    """m, (width, height) of the floor"""
    vehicle: VehicleGeometry
    """the testbed car"""
    limits: Limits
    """full scale"""
    segments: dict[str, Segment]
    """segment id → segment"""
    routes: dict[str, Route]
    """route id → route (closed loop)"""
    zones: tuple[ConflictZone, ...]
    """conflict zones"""
    vehicles: tuple[VehicleSpec, ...]
    """vehicles, in file order"""
    path: str = "<memory>"
    """file it was loaded from"""

    def testbed_limits(self) -> Limits:
        """Limits at testbed scale: lengths, speeds and accelerations divided by ``scale``."""
        k = self.scale
        lim = self.limits
        return replace(
            lim,
            v_min=lim.v_min / k,
            v_max=lim.v_max / k,
            u_min=lim.u_min / k,
            u_max=lim.u_max / k,
            gamma=lim.gamma / k,
            v_z=lim.v_z / k,
            v_urban=lim.v_urban / k,
        )

    def vehicle_by_id(self, vid: int) -> VehicleSpec:
        for v in self.vehicles:
            if v.id == vid:
                return v
        raise KeyError(vid)

    def zones_on(self, route: str) -> list[tuple[ConflictZone, Crossing]]:
        """The zones a route crosses, in order of s."""
        out = [(z, c) for z in self.zones for c in z.crossings if c.route == route]
        return sorted(out, key=lambda zc: zc[1].s)


# -- parsing -------------------------------------------------------------------------------------


def parse_scenario(data: Any, file: str = "<memory>") -> Scenario:
    """Build and validate a Scenario from a parsed YAML tree."""
    r = TreeReader(file)
    top = r.mapping(
        data,
        "(top level)",
        {
            "format",
            "name",
            "scale",
            "floor",
            "limits",
            "segments",
            "routes",
            "conflict_zones",
            "vehicles",
        },
        {"vehicle"},
    )
    if top["format"] != 1:
        raise r.fail("format", f"unsupported format {top['format']!r} (this version reads 1)")
    name = r.string(top["name"], "name")
    scale = r.number(top["scale"], "scale", positive=True)
    floor = r.point(top["floor"], "floor")
    if not (floor[0] > 0 and floor[1] > 0):
        raise r.fail("floor", "width and height must be > 0")

    vnode = r.mapping(
        top.get("vehicle", {}), "vehicle", set(), {"wheelbase", "max_steer_deg", "length", "width"}
    )
    dflt = VehicleGeometry()
    steer = vnode.get("max_steer_deg", math.degrees(dflt.max_steer))
    steer_deg = r.number(steer, "vehicle.max_steer_deg", positive=True)
    if steer_deg >= 90.0:
        raise r.fail("vehicle.max_steer_deg", "must be < 90")
    vehicle = VehicleGeometry(
        wheelbase=r.number(
            vnode.get("wheelbase", dflt.wheelbase), "vehicle.wheelbase", positive=True
        ),
        max_steer=math.radians(steer_deg),
        length=r.number(vnode.get("length", dflt.length), "vehicle.length", positive=True),
        width=r.number(vnode.get("width", dflt.width), "vehicle.width", positive=True),
    )

    lkeys = {"v_min", "v_max", "u_min", "u_max", "gamma", "h", "v_z", "v_urban"}
    lnode = r.mapping(top["limits"], "limits", lkeys, set())
    lim = {k: r.number(lnode[k], f"limits.{k}") for k in sorted(lkeys)}
    limits = Limits(**lim)
    if not 0.0 < limits.v_min < limits.v_max:
        raise r.fail("limits", f"need 0 < v_min < v_max, got {limits.v_min:g}, {limits.v_max:g}")
    if not limits.u_min < 0.0 < limits.u_max:
        raise r.fail("limits", f"need u_min < 0 < u_max, got {limits.u_min:g}, {limits.u_max:g}")
    for k in ("v_z", "v_urban"):
        if not limits.v_min <= getattr(limits, k) <= limits.v_max:
            raise r.fail(
                f"limits.{k}", f"must lie within [v_min, v_max], got {getattr(limits, k):g}"
            )
    if limits.gamma <= 0.0 or limits.h < 0.0:
        raise r.fail("limits", "need gamma > 0 and h >= 0")

    segments: dict[str, Segment] = {}
    for i, node in enumerate(r.seq(top["segments"], "segments")):
        seg = read_segment(r, node, f"segments[{i}]")
        if seg.id in segments:
            raise r.fail(f"segments[{i}].id", f"duplicate segment id {seg.id!r}")
        if isinstance(seg, Arc) and seg.radius < vehicle.min_radius:
            raise r.fail(
                f"segments[{i}] ({seg.id})",
                f"radius {seg.radius:g} m is tighter than the car can turn "
                f"({vehicle.min_radius:.3f} m)",
            )
        segments[seg.id] = seg

    routes: dict[str, Route] = {}
    for i, node in enumerate(r.seq(top["routes"], "routes")):
        where = f"routes[{i}]"
        m = r.mapping(node, where, {"id", "segments"}, set())
        rid = r.string(m["id"], f"{where}.id")
        if rid in routes:
            raise r.fail(f"{where}.id", f"duplicate route id {rid!r}")
        segs = []
        for j, sid in enumerate(r.seq(m["segments"], f"{where}.segments")):
            if str(sid) not in segments:
                raise r.fail(f"{where}.segments[{j}]", f"unknown segment {sid!r}")
            segs.append(segments[str(sid)])
        if not segs:
            raise r.fail(f"{where}.segments", "a route needs at least one segment")
        routes[rid] = Route(rid, segs, closed=True)
    if not routes:
        raise r.fail("routes", "no routes")
    check_routes(r.fail, routes, floor)

    zones: list[ConflictZone] = []
    for i, node in enumerate(r.seq(top["conflict_zones"], "conflict_zones")):
        zones.append(_zone(r, node, f"conflict_zones[{i}]", routes, zones))
    check_zones(r.fail, zones, routes)
    check_zone_geometry(r.fail, zones, routes)

    vehicles: list[VehicleSpec] = []
    for i, node in enumerate(r.seq(top["vehicles"], "vehicles")):
        where = f"vehicles[{i}]"
        m = r.mapping(node, where, {"id", "route", "s0"}, {"ego", "driver"})
        vid = m["id"]
        if isinstance(vid, bool) or not isinstance(vid, int) or vid < 0 or vid > 65535:
            raise r.fail(f"{where}.id", f"expected an integer 0..65535, got {vid!r}")
        rid = r.string(m["route"], f"{where}.route")
        if rid not in routes:
            raise r.fail(f"{where}.route", f"unknown route {rid!r}")
        s0 = r.number(m["s0"], f"{where}.s0", nonneg=True)
        if s0 >= routes[rid].length:
            raise r.fail(
                f"{where}.s0", f"{s0:g} is beyond the route length {routes[rid].length:.3f}"
            )
        ego = m.get("ego", False)
        if not isinstance(ego, bool):
            raise r.fail(f"{where}.ego", f"expected true or false, got {ego!r}")
        driver = m.get("driver", "cav")
        if driver not in DRIVERS:
            raise r.fail(f"{where}.driver", f"expected one of {', '.join(DRIVERS)}, got {driver!r}")
        vehicles.append(VehicleSpec(vid, rid, s0, ego, driver))
    check_vehicles(r.fail, vehicles, routes, limits.gamma / scale)
    run_up = limits.v_z**2 / (2 * limits.u_max) / scale
    check_vehicle_starts(r.fail, vehicles, zones, routes, run_up, vehicle.length)

    return Scenario(
        name, scale, floor, vehicle, limits, segments, routes, tuple(zones), tuple(vehicles), file
    )


def _zone(
    r: TreeReader, node: Any, where: str, routes: dict[str, Route], done: list[ConflictZone]
) -> ConflictZone:
    m = r.mapping(
        node, where, {"id", "type", "length", "control_length", "crossings"}, {"signal", "priority"}
    )
    zid = r.string(m["id"], f"{where}.id")
    if any(z.id == zid for z in done):
        raise r.fail(f"{where}.id", f"duplicate conflict zone id {zid!r}")
    ztype = m["type"]
    if ztype not in ZONE_TYPES:
        raise r.fail(f"{where}.type", f"expected one of {', '.join(ZONE_TYPES)}, got {ztype!r}")
    length = r.number(m["length"], f"{where}.length", positive=True)
    control = r.number(m["control_length"], f"{where}.control_length", positive=True)
    crossings: list[Crossing] = []
    for j, c in enumerate(r.seq(m["crossings"], f"{where}.crossings")):
        cw = f"{where}.crossings[{j}]"
        cm = r.mapping(c, cw, {"route", "s"}, {"length", "control_length"})
        rid = r.string(cm["route"], f"{cw}.route")
        if rid not in routes:
            raise r.fail(f"{cw}.route", f"unknown route {rid!r}")
        if any(x.route == rid for x in crossings):
            raise r.fail(f"{cw}.route", f"route {rid!r} crosses zone {zid} twice")
        s = r.number(cm["s"], f"{cw}.s", nonneg=True)
        if s >= routes[rid].length:
            raise r.fail(f"{cw}.s", f"{s:g} is beyond the route length {routes[rid].length:.3f}")
        clen = r.number(cm.get("length", length), f"{cw}.length", positive=True)
        cctl = r.number(cm.get("control_length", control), f"{cw}.control_length", positive=True)
        crossings.append(Crossing(rid, s, clen, cctl))
    if len(crossings) < 2:
        raise r.fail(
            f"{where}.crossings", f"a conflict zone needs at least two routes, got {len(crossings)}"
        )
    signal = None
    if "signal" in m:
        sm = r.mapping(m["signal"], f"{where}.signal", {"cycle_s", "green"}, set())
        cycle = r.number(sm["cycle_s"], f"{where}.signal.cycle_s", positive=True)
        gm = sm["green"]
        if not isinstance(gm, dict) or not gm:
            raise r.fail(f"{where}.signal.green", "expected a mapping route → [start_s, end_s]")
        green: dict[str, tuple[tuple[float, float], ...]] = {}
        for rid, node in gm.items():
            gw = f"{where}.signal.green.{rid}"
            if str(rid) not in {c.route for c in crossings}:
                raise r.fail(gw, f"route {rid!r} does not cross zone {zid}")
            green[str(rid)] = read_green_windows(r, node, gw, cycle)
        check_greens(r, f"{where}.signal.green", green, cycle)
        signal = Signal(cycle, green)
    priority: tuple[str, ...] = ()
    if "priority" in m:
        pw = f"{where}.priority"
        if ztype == "roundabout":
            raise r.fail(pw, "a roundabout's ring always has the right of way: no priority")
        names = [r.string(x, f"{pw}[{j}]") for j, x in enumerate(r.seq(m["priority"], pw))]
        routes_here = sorted(c.route for c in crossings)
        if sorted(names) != routes_here:
            raise r.fail(
                pw, f"list every route crossing {zid} once, main road first: {routes_here}"
            )
        priority = tuple(names)
    return ConflictZone(zid, ztype, length, control, tuple(crossings), signal, priority)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises ConfigError naming the file and key path."""
    name = str(path)
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise ConfigError(f"cannot read scenario: {err.strerror}", file=name) from None
    except UnicodeDecodeError:
        raise ConfigError("cannot read scenario: not UTF-8 text", file=name) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else None
        problem = getattr(err, "problem", None) or "invalid YAML"
        raise ConfigError(f"invalid YAML: {problem}", file=name, where=where) from None
    except RecursionError:
        raise ConfigError("invalid YAML: nested too deeply", file=name) from None
    return parse_scenario(data, name)
