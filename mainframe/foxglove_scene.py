"""The recording's Foxglove scene: the map, the cars and their frames as Foxglove messages
(foxglove-sdk, imported only when a recording is made)."""

from __future__ import annotations

import functools
import math
from typing import Any

from mainframe.core import CavSpec
from mainframe.observe import CarView

_STATE_RGB = {  # mode/link → colour of a car on the map and in Foxglove
    "run": (0.15, 0.65, 0.25),
    "armed": (0.95, 0.65, 0.1),
    "hold": (0.3, 0.5, 0.9),
    "idle": (0.55, 0.55, 0.55),
    "stop": (0.85, 0.2, 0.2),
    "fault": (0.85, 0.2, 0.2),
    "never": (0.3, 0.3, 0.3),
    "tracked": (0.6, 0.3, 0.8),  # a human-driven car (link "none"): seen by motion capture
    "untracked": (0.3, 0.3, 0.3),
}


@functools.lru_cache(maxsize=64)
def _rgba(name: str, a: float = 1.0) -> Any:
    from foxglove.messages import Color

    r, g, b = _STATE_RGB.get(name, (0.5, 0.5, 0.5))
    return Color(r=r, g=g, b=b, a=a)


def _quat(theta: float) -> Any:
    from foxglove.messages import Quaternion

    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def map_scene(cavs: list[CavSpec]) -> Any:
    from foxglove.messages import (
        Color,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        SceneEntity,
        SceneUpdate,
    )

    lines = []
    seen: set[str] = set()
    for cav in cavs:
        if cav.route_id in seen:
            continue
        seen.add(cav.route_id)
        n = max(int(cav.route.length / 0.02), 8)
        pts = [cav.route.pose_at(cav.route.length * k / n)[:2] for k in range(n + 1)]
        lines.append(
            LinePrimitive(
                type=LinePrimitiveLineType.LineStrip,
                thickness=0.01,
                points=[Point3(x=x, y=y, z=0.0) for x, y in pts],
                color=Color(r=0.6, g=0.6, b=0.65, a=1.0),
            )
        )
    return SceneUpdate(entities=[SceneEntity(frame_id="map", id="routes", lines=lines)])


def cars_scene(views: list[CarView], geom: tuple[float, float]) -> Any:
    from foxglove.messages import (
        CubePrimitive,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        Pose,
        SceneEntity,
        SceneUpdate,
        SpherePrimitive,
        TextPrimitive,
        Vector3,
    )

    length, width = geom
    ents = []
    for v in views:
        if v.x is None or v.y is None or v.theta is None:
            continue
        state = v.mode if v.link in ("up", "none") else v.link
        pose = Pose(position=Vector3(x=v.x, y=v.y, z=0.02), orientation=_quat(v.theta))
        cubes = [CubePrimitive(pose=pose, size=Vector3(x=length, y=width, z=0.04),
                               color=_rgba(state, 0.9))]  # fmt: skip
        spheres, lines = [], []
        if v.desired is not None:
            spheres.append(
                SpherePrimitive(
                    pose=Pose(position=Vector3(x=v.desired[0], y=v.desired[1], z=0.03)),
                    size=Vector3(x=0.03, y=0.03, z=0.03),
                    color=_rgba("hold"),
                )
            )
            lines.append(
                LinePrimitive(
                    type=LinePrimitiveLineType.LineStrip,
                    thickness=0.006,
                    points=[Point3(x=a, y=b, z=0.01) for a, b in v.horizon[::4]],
                    color=_rgba("hold", 0.8),
                )
            )
        texts = [TextPrimitive(pose=Pose(position=Vector3(x=v.x, y=v.y, z=0.1)), billboard=True,
                               font_size=14.0, scale_invariant=True, text=str(v.id),
                               color=_rgba("never"))]  # fmt: skip
        ents.append(SceneEntity(frame_id="map", id=f"car_{v.id}", cubes=cubes, spheres=spheres,
                                lines=lines, texts=texts))  # fmt: skip
    return SceneUpdate(entities=ents)


def transforms(views: list[CarView]) -> Any:
    from foxglove.messages import FrameTransform, FrameTransforms, Vector3

    tfs = [
        FrameTransform(parent_frame_id="map", child_frame_id=f"car_{v.id}",
                       translation=Vector3(x=v.x, y=v.y, z=0.0), rotation=_quat(v.theta))
        for v in views
        if v.x is not None and v.y is not None and v.theta is not None
    ]  # fmt: skip
    return FrameTransforms(transforms=tfs)
