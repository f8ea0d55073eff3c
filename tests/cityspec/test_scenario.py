"""Scenario loading: the small two-loop fixture, and one test per validation error."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from cityspec.errors import ConfigError
from cityspec.scenario import load_scenario, parse_scenario

DATA = Path(__file__).parent / "data" / "two_loops.yaml"


@pytest.fixture
def tree() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(DATA.read_text())
    return data


def error_of(data: Any, tmp_path: Path) -> str:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: "), msg  # every error names the file first
    return msg


def test_fixture_loads_with_units_and_zones() -> None:
    sc = load_scenario(DATA)
    assert sc.name == "two-loops" and sc.scale == 25
    assert set(sc.routes) == {"a", "b"}
    assert sc.routes["a"].length == pytest.approx(4.0 + math.pi)
    assert [z.id for z in sc.zones] == ["x1", "x2"]
    x1 = sc.zones[0]
    assert x1.signal is not None and x1.signal.green["b"] == ((10.0, 19.0),)
    assert x1.crossing("a") is not None and x1.crossing("a").control_length == 0.6  # type: ignore[union-attr]
    # The declared crossing really is where the two roads meet.
    ca, cb = (sc.routes[c.route].pose_at(c.s + c.length / 2) for c in x1.crossings)
    assert math.hypot(ca[0] - cb[0], ca[1] - cb[1]) < 1e-9
    tb = sc.testbed_limits()
    assert tb.v_z == pytest.approx(0.28) and tb.u_min == pytest.approx(-0.12)
    assert tb.gamma == pytest.approx(0.3) and tb.h == 1.0  # times stay the same
    assert sc.vehicle.min_radius == pytest.approx(0.11 / math.tan(math.radians(25)))
    assert [v.id for v in sc.vehicles] == [1, 2, 3] and sc.vehicle_by_id(3).ego
    assert [z.id for z, _ in sc.zones_on("a")] == ["x1", "x2"]


def test_unknown_key(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["vehicles"][0]["colour"] = "red"
    assert "vehicles[0]: unknown key 'colour'" in error_of(tree, tmp_path)


def test_unknown_top_level_key(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["weather"] = "rain"
    assert "(top level): unknown key 'weather'" in error_of(tree, tmp_path)


def test_missing_key(tree: dict[str, Any], tmp_path: Path) -> None:
    del tree["limits"]["h"]
    assert "limits: missing key 'h'" in error_of(tree, tmp_path)


def test_route_not_continuous(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["segments"][2]["start"] = [2.5, 1.05]  # a3 no longer meets the end of a2
    msg = error_of(tree, tmp_path)
    assert "routes[0] (a): segment a2 ends at (2.500, 1.000) but a3 starts at (2.500, 1.050)" in msg
    assert "not continuous" in msg


def test_route_with_a_kink(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["routes"][0]["segments"] = ["a1", "a3", "a5", "a7"]  # a square without its corners
    msg = error_of(tree, tmp_path)
    assert "routes[0] (a)" in msg and "a1 ends at" in msg


def test_route_not_tangent(tree: dict[str, Any], tmp_path: Path) -> None:
    # Same end point, but the arc turns the other way: heading jumps by 180°.
    tree["segments"][1] = {
        "id": "a2",
        "type": "arc",
        "center": [2.0, 1.0],
        "radius": 0.5,
        "start_deg": -90,
        "sweep_deg": -270,
    }
    assert "not tangent-continuous" in error_of(tree, tmp_path)


def test_control_zone_longer_than_the_road_before(tree: dict[str, Any], tmp_path: Path) -> None:
    # x2 starts ~1.5 m after x1 ends on route a: a 1.8 m control zone runs into x1.
    tree["conflict_zones"][1]["control_length"] = 1.8
    msg = error_of(tree, tmp_path)
    assert "conflict_zones[1] (x2).crossings[0]" in msg
    assert "control zone of 1.8 m is longer than the road before x2 on route a" in msg


def test_control_zone_longer_than_the_route(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["conflict_zones"] = tree["conflict_zones"][:1]
    tree["conflict_zones"][0]["control_length"] = 7.0
    assert "do not fit on route a" in error_of(tree, tmp_path)


def test_duplicate_vehicle_id(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["vehicles"][2]["id"] = 1
    assert "vehicles[2].id: duplicate vehicle id 1 (also vehicles[0])" in error_of(tree, tmp_path)


def test_vehicle_inside_another_standstill_gap(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["vehicles"][1]["s0"] = 0.2  # gamma/scale = 7.5 / 25 = 0.3 m
    msg = error_of(tree, tmp_path)
    assert "vehicles[1]: vehicle 2 starts 0.200 m from vehicle 1" in msg
    assert "standstill gap" in msg


def test_vehicle_on_unknown_route(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["vehicles"][0]["route"] = "z"
    assert "vehicles[0].route: unknown route 'z'" in error_of(tree, tmp_path)


def test_vehicle_beyond_route_end(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["vehicles"][0]["s0"] = 99.0
    assert "vehicles[0].s0: 99 is beyond the route length" in error_of(tree, tmp_path)


def test_arc_tighter_than_the_car_turns(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["vehicle"]["max_steer_deg"] = 10  # min radius 0.624 m > 0.5 m arcs
    assert "radius 0.5 m is tighter than the car can turn (0.624 m)" in error_of(tree, tmp_path)


def test_segment_off_the_floor(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["floor"] = [3.0, 4.0]
    assert "leaves the 3 m × 4 m floor" in error_of(tree, tmp_path)


def test_unknown_segment_in_route(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["routes"][1]["segments"][2] = "b9"
    assert "routes[1].segments[2]: unknown segment 'b9'" in error_of(tree, tmp_path)


def test_duplicate_segment_id(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["segments"][1]["id"] = "a1"
    assert "segments[1].id: duplicate segment id 'a1'" in error_of(tree, tmp_path)


def test_bad_segment_type(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["segments"][0]["type"] = "spline"
    assert "segments[0].type: expected 'line' or 'arc', got 'spline'" in error_of(tree, tmp_path)


def test_zone_type_and_crossings(tree: dict[str, Any], tmp_path: Path) -> None:
    bad = copy.deepcopy(tree)
    bad["conflict_zones"][0]["type"] = "bridge"
    assert "conflict_zones[0].type: expected one of intersection" in error_of(bad, tmp_path)
    bad = copy.deepcopy(tree)
    bad["conflict_zones"][0]["crossings"] = bad["conflict_zones"][0]["crossings"][:1]
    bad["conflict_zones"][0].pop("signal")
    assert "needs at least two routes" in error_of(bad, tmp_path)
    bad = copy.deepcopy(tree)
    bad["conflict_zones"][0]["crossings"][1]["route"] = "a"
    assert "route 'a' crosses zone x1 twice" in error_of(bad, tmp_path)


def test_overlapping_zones(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["conflict_zones"][1]["crossings"][0]["s"] = 2.3
    tree["conflict_zones"][1]["control_length"] = 0.1
    assert "zone x1 overlaps zone x2 on route a" in error_of(tree, tmp_path)


def test_signal_window_checked(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["conflict_zones"][0]["signal"]["green"]["b"] = [10, 25]
    msg = error_of(tree, tmp_path)
    assert "conflict_zones[0].signal.green.b: need start != end, both in [0, cycle_s (20)]" in msg


def test_green_window_may_wrap_but_never_overlap(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["conflict_zones"][0]["signal"]["green"]["a"] = [19.5, 9]  # through the cycle end
    path = tmp_path / "wrap.yaml"
    path.write_text(yaml.safe_dump(tree))
    x1 = load_scenario(path).zones[0]
    assert x1.signal is not None and x1.signal.green["a"] == ((19.5, 9.0),)
    tree["conflict_zones"][0]["signal"]["green"]["a"] = [18, 9]
    msg = error_of(tree, tmp_path)
    assert "conflict_zones[0].signal.green: routes a and b are both green from 18 to 19 s" in msg


def test_several_green_windows_per_route(tree: dict[str, Any], tmp_path: Path) -> None:
    sig = tree["conflict_zones"][0]["signal"]  # cycle 20 s; a [0, 9], b [10, 19]
    sig["green"] = {"a": [[0, 4], [10, 14]], "b": [[15, 19], [5, 9]]}
    path = tmp_path / "two.yaml"
    path.write_text(yaml.safe_dump(tree))
    x1 = load_scenario(path).zones[0]
    assert x1.signal is not None
    assert x1.signal.green == {"a": ((0.0, 4.0), (10.0, 14.0)), "b": ((5.0, 9.0), (15.0, 19.0))}
    # green at [start, end): checked through the cycle, at any time origin
    for t, a, b in ((0, True, False), (3.99, True, False), (4, False, False), (5, False, True),
                    (12, True, False), (14.5, False, False), (18, False, True), (40.5, True, False),
                    (-7.5, True, False)):  # fmt: skip
        assert (x1.signal.is_green("a", t), x1.signal.is_green("b", t)) == (a, b), t
    assert not x1.signal.is_green("c", 1.0)  # a route with no window is red
    sig["green"] = {"a": [[18, 2], [10, 14]], "b": [[3, 9]]}  # one window wraps
    path.write_text(yaml.safe_dump(tree))
    x1 = load_scenario(path).zones[0]
    assert x1.signal is not None and x1.signal.green["a"] == ((10.0, 14.0), (18.0, 2.0))
    assert [x1.signal.is_green("a", t) for t in (19.0, 1.0, 2.0, 11.0, 15.0)] == [
        True, True, False, True, False]  # fmt: skip


def test_green_windows_checked_per_window(tree: dict[str, Any], tmp_path: Path) -> None:
    green = tree["conflict_zones"][0]["signal"]["green"]
    green["a"] = [[0, 4], [6, 25]]
    msg = error_of(tree, tmp_path)
    assert "signal.green.a[1]: need start != end, both in [0, cycle_s (20)], got [6, 25]" in msg
    green["a"] = [[0, 4], [3, 6]]
    msg = error_of(tree, tmp_path)
    assert "signal.green.a: windows [0, 4] and [3, 6] overlap from 3 to 4 s" in msg
    green["a"] = [[19, 2], [1, 5]]  # the wrapping window overlaps the next one
    assert "windows [1, 5] and [19, 2] overlap from 1 to 2 s" in error_of(tree, tmp_path)
    green["a"] = [[0, 4], [11, 13]]  # b is green [10, 19]
    msg = error_of(tree, tmp_path)
    assert "conflict_zones[0].signal.green: routes a and b are both green from 11 to 13 s" in msg
    green["a"] = [[0, 4], 7]
    msg = error_of(tree, tmp_path)
    assert "signal.green.a[1]: expected [start_s, end_s] or a list of them, got 7" in msg


def test_priority_lists_every_route_once(tree: dict[str, Any], tmp_path: Path) -> None:
    path = tmp_path / "prio.yaml"
    tree["conflict_zones"][1]["priority"] = ["b", "a"]
    path.write_text(yaml.safe_dump(tree))
    sc = load_scenario(path)
    assert sc.zones[1].right_of_way() == ("b", "a")
    assert sc.zones[0].right_of_way() == ("a", "b")  # default: the order of crossings
    tree["conflict_zones"][1]["priority"] = ["b"]
    msg = error_of(tree, tmp_path)
    assert "conflict_zones[1].priority: list every route crossing x2 once" in msg


def test_zone_must_contain_the_crossing_point(tree: dict[str, Any], tmp_path: Path) -> None:
    # x1 begins 0.1 m before a crosses b; starting it 0.15 m later leaves the point outside
    tree["conflict_zones"][0]["crossings"][0]["s"] = 2.1853981633974483 + 0.15
    msg = error_of(tree, tmp_path)
    assert "conflict_zones[0] (x1).crossings[0].s: route a meets route b at s = 2.285" in msg
    assert "outside its zone [2.335, 2.535)" in msg


def test_merge_zone_needs_a_shared_road(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["conflict_zones"][0]["type"] = "merge"
    tree["conflict_zones"][0].pop("signal")
    msg = error_of(tree, tmp_path)
    assert "conflict_zones[0] (x1).crossings[0]: routes a and b only cross in the zone" in msg


def test_vehicle_may_not_start_inside_a_conflict_zone(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["vehicles"][1]["s0"] = 2.1853981633974483 + 0.25  # past x1's end, but not its tail
    msg = error_of(tree, tmp_path)
    assert "vehicles[1].s0: vehicle 2 starts inside conflict zone x1 (route a" in msg
    tree["vehicles"][1]["s0"] = 2.1853981633974483 - 0.1  # at rest, 0.1 m before x1
    msg = error_of(tree, tmp_path)
    assert "vehicles[1].s0: vehicle 2 starts at rest 0.100 m before conflict zone x1" in msg
    assert "needs 0.327 m to reach v_z at u_max" in msg


def test_limits_checked(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["limits"]["u_min"] = 1.0
    assert "limits: need u_min < 0 < u_max" in error_of(tree, tmp_path)
    tree["limits"]["u_min"] = -3.0
    tree["limits"]["v_z"] = 12.0
    assert "limits.v_z: must lie within [v_min, v_max]" in error_of(tree, tmp_path)


def test_type_errors_name_the_key(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["segments"][0]["start"] = [1.0, "north"]
    assert "segments[0].start[1]: expected a number, got 'north'" in error_of(tree, tmp_path)


def test_format_version(tree: dict[str, Any], tmp_path: Path) -> None:
    tree["format"] = 2
    assert "format: unsupported format 2" in error_of(tree, tmp_path)


def test_yaml_syntax_error_names_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("format: 1\nname: [unclosed\nscale: 25\n")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: line ")
    assert "invalid YAML" in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read scenario"):
        load_scenario(tmp_path / "nope.yaml")


def test_not_a_mapping() -> None:
    with pytest.raises(ConfigError, match=r"mem.yaml: \(top level\): expected a mapping, got list"):
        parse_scenario([1, 2], "mem.yaml")
