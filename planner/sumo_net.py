"""Write a planner.network.Network as netconvert plain XML and build the SUMO network.

Baseline: a fixed-time signal (``tlLogic type="static"``) at the nodes of a signalized
intersection, priority junctions elsewhere (the minor road yields at merges; the ring has
priority at a roundabout). Optimal: conflict-zone nodes are ``unregulated`` (no signal, no
priority: the coordinators keep vehicles apart there).

Internal links are omitted (``--no-internal-links``) and every edge carries its exact map
length, so route lengths equal the map's (× scale): see docs/planner.md for why.
"""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from cityspec.errors import UdsscError
from cityspec.scenario import Scenario, Signal
from planner.network import Edge, Network

YELLOW_S = 3.0  # s, amber at the end of each green window (shorter when the window is short)
LANE_WIDTH = 3.2  # m, SUMO's default; the cars are 2.5 m wide at full scale
STOP_MARGIN = 1.0  # m, beyond two car lengths, between a waiting car's nose and the node


def sumo_home() -> Path:
    """Where the eclipse-sumo wheel (or $SUMO_HOME) keeps bin/sumo and bin/netconvert."""
    env = os.environ.get("SUMO_HOME")
    if env and (Path(env) / "bin" / "netconvert").exists():
        return Path(env)
    try:
        import sumo  # the eclipse-sumo wheel
    except ImportError as err:
        raise UdsscError(
            "Eclipse SUMO is not installed: pip install 'udssc[sim]' "
            "(eclipse-sumo, libsumo, sumolib)"
        ) from err
    return Path(sumo.SUMO_HOME)


def binary(name: str) -> Path:
    """Path of a SUMO binary (netconvert, sumo)."""
    path = sumo_home() / "bin" / name
    if not path.exists():
        found = shutil.which(name)
        if not found:
            raise UdsscError(f"SUMO binary {name!r} not found under {sumo_home()} or on PATH")
        return Path(found)
    return path


@dataclass(frozen=True)
class Connection:
    """One link through a node: from an edge onto the next, with the routes that use it."""

    from_edge: str
    """Incoming edge id."""
    to_edge: str
    """Outgoing edge id."""
    routes: tuple[str, ...]
    """Route ids driving this link."""


def connections(net: Network) -> list[Connection]:
    """Every edge-to-edge link the routes use, in a stable order."""
    use: dict[tuple[str, str], list[str]] = {}
    for rid, r in net.routes.items():
        for a, b in zip(r.edges, r.edges[1:] + r.edges[:1], strict=True):
            use.setdefault((a, b), [])
            if rid not in use[(a, b)]:
                use[(a, b)].append(rid)
    return [Connection(a, b, tuple(rs)) for (a, b), rs in use.items()]


def edge_priorities(sc: Scenario, net: Network) -> dict[str, int]:
    """Edge priorities for right of way: minor approaches 1, normal 2, roundabout ring 3.

    At a merge (or an unsignalized intersection) the main road is the approach of the first
    route in the zone's ``priority`` (default: the order of ``crossings``); the others yield.
    """
    prio = {eid: 2 for eid in net.edges}
    users: dict[str, list[str]] = {}
    for rid, r in net.routes.items():
        for e in r.edges:
            users.setdefault(e, []).append(rid)
    order = {z.id: list(z.right_of_way()) for z in sc.zones}
    for node in net.nodes.values():
        ins = net.in_edges(node.id)
        if node.zone_type == "roundabout":
            for e in ins:
                ring = net.nodes[e.from_node].zone == node.zone
                prio[e.id] = 3 if ring else 1
            for e in net.out_edges(node.id):
                if net.nodes[e.to_node].zone == node.zone:
                    prio[e.id] = 3
        elif len(ins) > 1 and node.zone_type in ("merge", "intersection"):
            rank = order.get(node.zone or "", [])

            def first(e: Edge, rank: list[str] = rank) -> int:
                return min((rank.index(r) for r in users.get(e.id, []) if r in rank), default=99)

            main = min(ins, key=lambda e: (first(e), int(e.id[1:])))
            for e in ins:
                if e is not main and prio[e.id] != 3:
                    prio[e.id] = 1
    return prio


def signal_phases(
    signal: Signal, links: list[Connection], yellow: float = YELLOW_S
) -> list[tuple[float, str]]:
    """(duration, state) phases of one cycle: a link is green while one of its routes is, and
    amber for the last ``yellow`` s (at most a third) of each green window."""
    cyc = signal.cycle_s
    marks = {0.0, cyc}
    windows: dict[str, list[tuple[float, float, float]]] = {}
    for rid, greens in signal.green.items():
        windows[rid] = []
        for a, b in greens:
            span = (b - a) % cyc or cyc
            y = min(yellow, span / 3)
            windows[rid].append((a % cyc, span, y))
            for m in (a, a + span - y, a + span):
                marks.add(m % cyc)
    pts = sorted(marks)

    def state_at(t: float) -> str:
        out = []
        for link in links:
            ch = "r"
            for rid in link.routes:
                for a, span, y in windows.get(rid, []):
                    d = (t - a) % cyc
                    if d < span - y:
                        ch = "G"
                    elif d < span and ch != "G":
                        ch = "y"
            out.append(ch)
        return "".join(out)

    phases: list[tuple[float, str]] = []
    for a, b in itertools.pairwise(pts):
        if b - a < 1e-9:
            continue
        st = state_at((a + b) / 2)
        if phases and phases[-1][1] == st:
            phases[-1] = (phases[-1][0] + b - a, st)
        else:
            phases.append((b - a, st))
    return phases


def write_plain_xml(sc: Scenario, net: Network, mode: str, directory: Path) -> dict[str, Path]:
    """Nodes, edges, connections and (baseline) signal programs as plain XML files."""
    directory.mkdir(parents=True, exist_ok=True)
    signals = {z.id: z.signal for z in sc.zones if z.signal is not None}
    conns = connections(net)
    prio = edge_priorities(sc, net)
    tl_nodes: dict[str, list[Connection]] = {}
    nodes_xml = ["<nodes>"]
    for n in net.nodes.values():
        if mode == "baseline" and n.zone in signals and n.zone_type == "intersection":
            ntype = "traffic_light"
            tl_nodes[n.id] = [c for c in conns if net.edges[c.from_edge].to_node == n.id]
        elif mode == "optimal" and n.zone is not None:
            ntype = "unregulated"
        else:
            ntype = "priority"
        extra = f' tl="{n.id}"' if ntype == "traffic_light" else ""
        nodes_xml.append(f'  <node id="{n.id}" x="{n.x:.4f}" y="{n.y:.4f}" type="{ntype}"{extra}/>')
    nodes_xml.append("</nodes>")
    edges_xml = ["<edges>"]
    stop_offset = 2 * sc.vehicle.length * sc.scale + STOP_MARGIN
    for e in net.edges.values():
        shape = " ".join(f"{x:.4f},{y:.4f}" for x, y in e.shape)
        head = (
            f'  <edge id="{e.id}" from="{e.from_node}" to="{e.to_node}" numLanes="1" '
            f'speed="{sc.limits.v_urban:.4f}" priority="{prio[e.id]}" spreadType="center" '
            f'width="{LANE_WIDTH}" length="{e.length:.6f}" shape={quoteattr(shape)}'
        )
        end = net.nodes[e.to_node]
        if mode == "baseline" and end.zone is not None and len(net.in_edges(end.id)) > 1:
            # stop two car lengths before the node: a car waiting with its nose at a point
            # junction (or on a tangent merge arc) would overlap the traffic it waits for
            edges_xml.append(head + ">")
            edges_xml.append(f'    <stopOffset value="{stop_offset:.3f}"/>')
            edges_xml.append("  </edge>")
        else:
            edges_xml.append(head + "/>")
    ring = _roundabouts(net)
    for nodes, edges in ring:
        edges_xml.append(f'  <roundabout nodes="{" ".join(nodes)}" edges="{" ".join(edges)}"/>')
    edges_xml.append("</edges>")
    con_xml = ["<connections>"]
    tll_xml = ["<tlLogics>"]
    index: dict[tuple[str, str], tuple[str, int]] = {}
    for nid, links in tl_nodes.items():
        zone = net.nodes[nid].zone
        assert zone is not None
        for i, c in enumerate(links):
            index[(c.from_edge, c.to_edge)] = (nid, i)
        tll_xml.append(f'  <tlLogic id="{nid}" type="static" programID="0" offset="0">')
        for dur, state in signal_phases(signals[zone], links):
            tll_xml.append(f'    <phase duration="{dur:.3f}" state="{state}"/>')
        tll_xml.append("  </tlLogic>")
    for c in conns:
        attrs = f'from="{c.from_edge}" to="{c.to_edge}" fromLane="0" toLane="0"'
        if (c.from_edge, c.to_edge) in index:
            nid, i = index[(c.from_edge, c.to_edge)]
            attrs += f' tl="{nid}" linkIndex="{i}"'
            tll_xml.append(f"  <connection {attrs}/>")
        con_xml.append(f"  <connection {attrs}/>")
    con_xml.append("</connections>")
    tll_xml.append("</tlLogics>")
    files = {
        "nodes": directory / f"{mode}.nod.xml",
        "edges": directory / f"{mode}.edg.xml",
        "connections": directory / f"{mode}.con.xml",
        "tls": directory / f"{mode}.tll.xml",
    }
    for key, lines in (
        ("nodes", nodes_xml),
        ("edges", edges_xml),
        ("connections", con_xml),
        ("tls", tll_xml),
    ):
        files[key].write_text("\n".join(lines) + "\n")
    return files


def _roundabouts(net: Network) -> list[tuple[list[str], list[str]]]:
    """Roundabout zones whose ring edges form one closed cycle (SUMO's <roundabout>)."""
    out = []
    zones = {n.zone for n in net.nodes.values() if n.zone_type == "roundabout"}
    for z in sorted(zs for zs in zones if zs):
        ring = [
            e
            for e in net.edges.values()
            if net.nodes[e.from_node].zone == z and net.nodes[e.to_node].zone == z
        ]
        nxt = {e.from_node: e for e in ring}
        if not ring or len(nxt) != len(ring):
            continue
        cur, seen = ring[0], []
        while cur not in seen:
            seen.append(cur)
            if cur.to_node not in nxt:
                break
            cur = nxt[cur.to_node]
        if len(seen) == len(ring) and cur is ring[0]:
            out.append(([e.from_node for e in seen], [e.id for e in seen]))
    return out


def build_sumo_network(sc: Scenario, net: Network, mode: str, directory: Path) -> Path:
    """Run netconvert on the plain XML; returns the .net.xml path."""
    files = write_plain_xml(sc, net, mode, directory)
    out = directory / f"{mode}.net.xml"
    cmd = [
        str(binary("netconvert")),
        "--node-files", str(files["nodes"]),
        "--edge-files", str(files["edges"]),
        "--connection-files", str(files["connections"]),
        "--tllogic-files", str(files["tls"]),
        "--output-file", str(out),
        "--no-internal-links", "true",
        "--no-turnarounds", "true",
        "--offset.disable-normalization", "true",
        "--tls.guess", "false",
        "--junctions.join", "false",
        "--no-warnings", "true",
    ]  # fmt: skip
    env = dict(os.environ, SUMO_HOME=str(sumo_home()))
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if proc.returncode != 0 or not out.exists():
        raise UdsscError(
            f"netconvert failed ({proc.returncode}): {proc.stderr.strip()[-800:]}",
            file=str(files["edges"]),
        )
    return out
