"""Plots of a closed-loop run: tracking errors over time, and the cars' paths on the map.
matplotlib (the ``plot`` extra) is imported lazily; without it the CLI says how to get it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from citysim.lockstep import CarTrace
from cityspec.errors import UdsscError
from cityspec.scenario import Scenario

ROUTE_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UdsscError("plots need matplotlib: pip install 'udssc[plot]'") from None
    return plt


def route_colours(scenario: Scenario) -> dict[str, str]:
    return {r: ROUTE_COLOURS[i % len(ROUTE_COLOURS)] for i, r in enumerate(scenario.routes)}


def plot_tracking(
    scenario: Scenario, errors: Mapping[int, Mapping[str, Sequence[float]]], path: Path, title: str
) -> None:
    """Lateral and along-path error (mm) against experiment time, one line per car."""
    plt = _pyplot()
    colours = route_colours(scenario)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    seen: set[str] = set()
    for v in scenario.vehicles:
        e = errors.get(v.id)
        if not e or not e["t"]:
            continue
        label = v.route if v.route not in seen else None
        seen.add(v.route)
        t = np.asarray(e["t"])
        ax1.plot(t, 1000 * np.asarray(e["lateral"]), lw=0.7, color=colours[v.route], label=label)
        ax2.plot(t, 1000 * np.asarray(e["along"]), lw=0.7, color=colours[v.route])
    ax1.set_ylabel("lateral error [mm]")
    ax2.set_ylabel("along-path error [mm]")
    ax2.set_xlabel("experiment time [s]")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.axhline(0.0, color="k", lw=0.5)
    if seen:  # no CAV (every car human-driven): no tracking errors, no legend
        ax1.legend(title="route", loc="upper right", ncol=4, fontsize=8)
    ax1.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_paths(scenario: Scenario, traces: Sequence[CarTrace], path: Path, title: str) -> None:
    """The roads, and each car's true path over the run coloured by route."""
    plt = _pyplot()
    colours = route_colours(scenario)
    fig, ax = plt.subplots(figsize=(8, 8))
    w, h = scenario.floor
    ax.add_patch(plt.Rectangle((0, 0), w, h, fill=False, color="0.6", lw=1))
    for rid, route in scenario.routes.items():
        s = np.linspace(0.0, route.length, max(200, int(route.length * 100)))
        x, y = route.position(s)
        ax.plot(x, y, color="0.82", lw=7, solid_capstyle="round", zorder=1)
        ax.plot(
            x,
            y,
            color=colours[rid],
            lw=0.6,
            ls="--",
            zorder=2,
            label=f"{rid} ({route.length:.2f} m)",
        )
    for z in scenario.zones:
        c = z.crossings[0]
        zx, zy = scenario.routes[c.route].position([c.s + c.length / 2])
        ax.plot(zx, zy, "o", ms=14, mfc="none", mec="k", mew=1.0, zorder=3)
        ax.annotate(z.type, (zx[0], zy[0]), xytext=(9, 9), textcoords="offset points", fontsize=8)
    for tr in traces:
        t = np.asarray(tr.t)
        run = t >= 0.0
        if not np.any(run):
            continue
        x, y = np.asarray(tr.x)[run], np.asarray(tr.y)[run]
        ax.plot(x, y, color=colours[tr.route], lw=1.2, alpha=0.9, zorder=4)
        ax.plot(x[0], y[0], "o", color=colours[tr.route], ms=5, zorder=5)
        ax.annotate(
            str(tr.vehicle_id), (x[0], y[0]), xytext=(3, 3), textcoords="offset points", fontsize=7
        )
    ax.set_aspect("equal")
    ax.set_xlim(-0.1, w + 0.1)
    ax.set_ylim(-0.1, h + 0.1)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
