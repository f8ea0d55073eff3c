"""udssc scenario check FILE (validate and summarize) and udssc map FILE -o map.png|svg|pdf
(draw the city). The map needs matplotlib (the ``plot`` extra), imported only when drawing."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cityspec.errors import UdsscError
from cityspec.scenario import Scenario, load_scenario

# Route colours, assigned in sorted route order: dark and unlike the red and amber zone marks.
PALETTE = ("#0072B2", "#7B3294", "#009E73", "#8C510A", "#000000", "#56B4E9", "#1B7837")
ZONE_COLOUR = "#d62728"
CONTROL_COLOUR = "#ffbf00"
ARROW_EVERY_M = 1.0  # m of route between direction arrows
DRAW_STEP_M = 0.01  # m, sampling step for drawing curves
MAP_FORMATS = ("png", "svg", "pdf")  # by the output file's extension


def add_parser(subparsers: Any) -> None:
    sc = subparsers.add_parser("scenario", help="scenario files: validate and summarize")
    sc_sub = sc.add_subparsers(dest="scenario_command", metavar="ACTION", required=True)
    chk = sc_sub.add_parser("check", help="validate FILE and print its routes, zones, vehicles")
    chk.add_argument("file", metavar="FILE", help="scenario YAML (docs/scenario.md)")
    chk.set_defaults(func=run_check)

    mp = subparsers.add_parser(
        "map", help="draw a scenario's map to a PNG, SVG or PDF file (needs udssc[plot])"
    )
    mp.add_argument("file", metavar="FILE", help="scenario YAML (docs/scenario.md)")
    mp.add_argument(
        "-o",
        "--output",
        default="map.png",
        help="file to write; its extension picks the format: .png, .svg or .pdf (map.png)",
    )
    mp.add_argument("--dpi", type=int, default=150, help="PNG resolution (default: 150)")
    mp.set_defaults(func=run_map)


# -- check ---------------------------------------------------------------------------------------


def table(headers: Sequence[str], rows: Sequence[Sequence[object]], indent: str = "  ") -> str:
    """Aligned text table: numbers right-aligned, text left-aligned."""
    cells = [[str(h) for h in headers]] + [[_cell(v) for v in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    numeric = [
        all(isinstance(row[i], (int, float)) and not isinstance(row[i], bool) for row in rows)
        for i in range(len(headers))
    ]
    out = []
    for r in cells:
        parts = [
            c.rjust(w) if num else c.ljust(w) for c, w, num in zip(r, widths, numeric, strict=True)
        ]
        out.append(indent + "  ".join(parts).rstrip())
    return "\n".join(out)


def _cell(v: object) -> str:
    if isinstance(v, bool):
        return "yes" if v else ""
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def summary(sc: Scenario) -> str:
    lim = sc.limits
    tb = sc.testbed_limits()
    head = (
        f"scenario {sc.name} ({sc.path}): valid\n"
        f"  scale 1:{sc.scale:g}, floor {sc.floor[0]:g} m x {sc.floor[1]:g} m, "
        f"{len(sc.routes)} routes, {len(sc.zones)} conflict zones, {len(sc.vehicles)} vehicles "
        f"({sum(v.ego for v in sc.vehicles)} ego)\n"
        f"  limits (full scale): v {lim.v_min:g}..{lim.v_max:g} m/s, u {lim.u_min:g}..{lim.u_max:g}"
        f" m/s², gamma {lim.gamma:g} m, h {lim.h:g} s, v_z {lim.v_z:g} m/s, "
        f"v_urban {lim.v_urban:g} m/s\n"
        f"  at 1:{sc.scale:g}: v_z {tb.v_z:.3f} m/s, gamma {tb.gamma:.3f} m, "
        f"u_max {tb.u_max:.3f} m/s²"
    )
    route_rows = []
    for rid in sorted(sc.routes):
        r = sc.routes[rid]
        zones = ", ".join(z.id for z, _ in sc.zones_on(rid)) or "-"
        n = sum(v.route == rid for v in sc.vehicles)
        route_rows.append([rid, r.length, len(r.segments), n, zones])
    zone_rows = []
    for z in sc.zones:
        cross = ", ".join(
            f"{c.route} s={c.s:.3f}" + (f" S={c.length:.2f}" if c.length != z.length else "")
            for c in z.crossings
        )
        sig = "-"
        if z.signal:
            windows = ", ".join(
                f"{r} {a:g}-{b:g}" for r, ws in z.signal.green.items() for a, b in ws
            )
            sig = f"{z.signal.cycle_s:g} s: {windows}"
        zone_rows.append([z.id, z.type, z.length, z.control_length, sig, cross])
    veh_rows = [
        [v.id, v.route, v.s0, v.ego, v.driver] for v in sorted(sc.vehicles, key=lambda v: v.id)
    ]
    return "\n\n".join(
        [
            head,
            "routes\n"
            + table(["id", "length (m)", "segments", "vehicles", "zones in order"], route_rows),
            "conflict zones\n"
            + table(
                [
                    "id",
                    "type",
                    "S (m)",
                    "L (m)",
                    "signal (green s)",
                    "crossings (zone begins at s m)",
                ],
                zone_rows,
            ),
            "vehicles\n" + table(["id", "route", "s0 (m)", "ego", "driver"], veh_rows),
        ]
    )


def run_check(args: argparse.Namespace) -> int:
    print(summary(load_scenario(args.file)))
    return 0


# -- map -----------------------------------------------------------------------------------------


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise UdsscError(
            "drawing the map needs matplotlib, which is not installed: pip install 'udssc[plot]'"
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def run_map(args: argparse.Namespace) -> int:
    out = Path(args.output)
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in MAP_FORMATS:
        raise UdsscError(
            f"cannot tell the format from the extension {out.suffix or '(none)'!r}; "
            "name the file .png, .svg or .pdf",
            file=str(out),
        )
    if args.dpi < 10:
        raise UdsscError(f"must be at least 10, got {args.dpi}", where="--dpi")
    sc = load_scenario(args.file)
    if not out.parent.is_dir():
        raise UdsscError(
            f"cannot write the map: directory {out.parent} does not exist", file=str(out)
        )
    plt = _pyplot()
    fig = draw(sc, plt)
    try:
        fig.savefig(out, dpi=args.dpi, format=fmt)
    except OSError as err:
        raise UdsscError(f"cannot write the map: {err.strerror}", file=str(out)) from None
    finally:
        plt.close(fig)
    print(
        f"wrote {out} ({len(sc.routes)} routes, {len(sc.zones)} zones, {len(sc.vehicles)} vehicles)"
    )
    return 0


def _span(route: Any, s0: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    s = np.linspace(s0, s0 + length, max(2, int(length / DRAW_STEP_M) + 1))
    return route.position(s)


def _clear_spot(
    obstacles: np.ndarray, x: float, y: float, w: float, h: float
) -> tuple[float, float]:
    """A label position 0.5-0.7 m from (x, y), inside the floor, as far from roads and cars as
    can be."""
    best, best_d = (x, y + 0.5), -1.0
    for radius in (0.5, 0.7):
        for k in range(16):
            a = k * math.pi / 8
            px, py = x + radius * math.cos(a), y + radius * math.sin(a)
            if not (0.5 < px < w - 0.5 and 0.2 < py < h - 0.2):
                continue
            d = float(np.min(np.hypot(obstacles[:, 0] - px, obstacles[:, 1] - py)))
            if d > best_d + 0.02:  # prefer the nearer radius unless the far one is clearly better
                best, best_d = (px, py), d
    return best


def draw(sc: Scenario, plt: Any) -> Any:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Polygon, Rectangle

    w, h = sc.floor
    fig, ax = plt.subplots(figsize=(10.5, 9.0))
    ax.set_aspect("equal")
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, ls="--", lw=1.0, ec="#777777"))
    colours = {rid: PALETTE[i % len(PALETTE)] for i, rid in enumerate(sorted(sc.routes))}
    users: dict[str, list[str]] = {}
    for rid in sorted(sc.routes):
        for seg in sc.routes[rid].segments:
            users.setdefault(seg.id, []).append(rid)

    # Road surface: every segment, as wide as a lane (0.14 m drawn at this scale).
    for seg in sc.segments.values():
        u = np.linspace(0.0, seg.length, max(2, int(seg.length / DRAW_STEP_M) + 1))
        x, y, _ = seg.poses(u)
        ax.plot(x, y, color="#d9d9d9", lw=11, solid_capstyle="butt", zorder=1)
    road_xy = np.concatenate([np.column_stack(_span(r, 0.0, r.length)) for r in sc.routes.values()])
    # Control zones (lighter) and conflict zones (strong) as spans along each approach.
    for z in sc.zones:
        for c in z.crossings:
            r = sc.routes[c.route]
            ax.plot(
                *_span(r, c.s - c.control_length, c.control_length),
                color=CONTROL_COLOUR,
                lw=11,
                alpha=0.45,
                solid_capstyle="butt",
                zorder=2,
            )
    for z in sc.zones:
        pts = []
        for c in z.crossings:
            x, y = _span(sc.routes[c.route], c.s, c.length)
            ax.plot(x, y, color=ZONE_COLOUR, lw=15, alpha=0.7, solid_capstyle="butt", zorder=3)
            pts.append((x.mean(), y.mean()))
        cx, cy = np.mean(pts, axis=0)
        ax.annotate(
            z.id + (f"\n(signal, {z.signal.cycle_s:g} s cycle)" if z.signal else ""),
            (cx, cy),
            xytext=_clear_spot(road_xy, cx, cy, w, h),
            ha="center",
            va="center",
            fontsize=9,
            color=ZONE_COLOUR,
            weight="bold",
            zorder=9,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85},
            arrowprops={"arrowstyle": "-", "color": ZONE_COLOUR, "lw": 0.8},
        )
    # Route centre lines on a white casing (readable over the zone marks); on a shared segment
    # the routes alternate in dashes.
    for seg_id, rids in users.items():
        seg = sc.segments[seg_id]
        u = np.linspace(0.0, seg.length, max(2, int(seg.length / DRAW_STEP_M) + 1))
        x, y, _ = seg.poses(u)
        ax.plot(x, y, color="white", lw=3.8, zorder=3.5, solid_capstyle="butt")
        n = len(rids)
        for k, rid in enumerate(rids):
            style: Any = "-" if n == 1 else (k * 4.0, (4.0, 4.0 * (n - 1)))
            ax.plot(x, y, color=colours[rid], lw=2.2, ls=style, zorder=4)
    # Direction arrows along each route.
    for rid, route in sc.routes.items():
        n = max(1, int(route.length / ARROW_EVERY_M))
        for k in range(n):
            px, py, th = route.pose_at((k + 0.5) * route.length / n)
            d = 0.09
            ax.annotate(
                "",
                xy=(px + d * math.cos(th), py + d * math.sin(th)),
                xytext=(px - d * math.cos(th), py - d * math.sin(th)),
                zorder=5,
                arrowprops={
                    "arrowstyle": "-|>",
                    "color": colours[rid],
                    "lw": 1.6,
                    "mutation_scale": 13,
                },
            )
    # Vehicles: a car-sized outline at the start pose; ego cars filled, all labelled.
    L, W = sc.vehicle.length, sc.vehicle.width
    for v in sc.vehicles:
        vx, vy, th = sc.routes[v.route].pose_at(v.s0)
        ct, st = math.cos(th), math.sin(th)
        corners = [
            (vx + ct * a - st * b, vy + st * a + ct * b)
            for a, b in ((L / 2, W / 2), (-L / 2, W / 2), (-L / 2, -W / 2), (L / 2, -W / 2))
        ]
        ax.add_patch(
            Polygon(
                corners,
                closed=True,
                zorder=6,
                lw=1.2,
                ec="black",
                fc=colours[v.route] if v.ego else "white",
            )
        )
        # Label on the left of travel, clear of the road.
        lx, ly = vx - st * 0.17, vy + ct * 0.17
        ax.text(
            lx,
            ly,
            str(v.id),
            fontsize=8,
            ha="center",
            va="center",
            zorder=7,
            weight="bold" if v.ego else "normal",
            bbox={"boxstyle": "round,pad=0.12", "fc": "white", "ec": "none", "alpha": 0.8},
        )
    # Scale bar below the floor.
    y0 = -0.35
    ax.plot([0.0, 1.0], [y0, y0], color="black", lw=3, solid_capstyle="butt")
    for xb in (0.0, 1.0):
        ax.plot([xb, xb], [y0 - 0.06, y0 + 0.06], color="black", lw=1.5)
    ax.text(0.5, y0 - 0.1, f"1 m  ({sc.scale:g} m full scale)", ha="center", va="top", fontsize=9)
    ax.text(w, y0, f"floor {w:g} m x {h:g} m", ha="right", va="center", fontsize=9, color="#555555")

    handles: list[Any] = [
        Line2D([], [], color=colours[r], lw=2.5, label=f"{r} ({sc.routes[r].length:.2f} m)")
        for r in sorted(sc.routes)
    ]
    handles += [
        Patch(color=ZONE_COLOUR, alpha=0.7, label="conflict zone (S)"),
        Patch(color=CONTROL_COLOUR, alpha=0.45, label="control zone (L)"),
        Patch(fc="#555555", ec="black", label="ego vehicle (start)"),
        Patch(fc="white", ec="black", label="other vehicle (start)"),
    ]
    ax.legend(
        handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False
    )
    ax.set_xlim(-0.25, w + 0.25)
    ax.set_ylim(-0.65, h + 0.25)
    ax.set_xlabel("x (m, testbed)")
    ax.set_ylabel("y (m, testbed)")
    ax.set_title(
        f"{sc.name}: {len(sc.routes)} routes, {len(sc.zones)} conflict zones, "
        f"{len(sc.vehicles)} vehicles (1:{sc.scale:g})"
    )
    ax.grid(True, color="#eeeeee", lw=0.6, zorder=0)
    fig.tight_layout()
    return fig
