"""``udssc demo``: the whole city in real time over real UDP loopback sockets.

Separate processes, as on a real testbed: the world (every car's emulated Nano behind its own
pty, the cars' bodies, the motion capture sending a real Vicon UDP stream), the mainframe daemon,
and one CAV client per car opening its Nano's pty like /dev/ttyUSB0. The demo drives the
experiment through the mainframe's control socket (arm, start, stop), shows progress, stops
everything with SIGTERM, then summarises the run from the logs the processes wrote.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from citysim.demo_config import DemoLayout, write_cav_configs, write_configs
from citysim.demo_timing import raise_priority
from citysim.faults import START_FILE, Fault
from cityspec.cliopts import RuntimeFailure
from cityspec.errors import UdsscError
from cityspec.profiles import SpeedProfile
from cityspec.scenario import Scenario
from mainframe.control import request

SUPERVISION_FILE = "supervisor.json"
"""the mainframe's supervisor report at the end of the run (ctl status), in the run directory"""

READY_TIMEOUT_S = 60.0
"""s (wall), how long the processes may take to come up"""
ARM_HOLD_S = 1.5
"""s (experiment clock), cars hold their start pose between arm and start"""
PROGRESS_S = 10.0
"""s (experiment clock) between progress lines"""
STOP_TAIL_S = 3.0
"""s (experiment clock), the fleet brakes to rest after stop before the processes end"""

Say = Callable[[str], None]


class RunFailed(RuntimeFailure):
    """The run cannot go on (a runtime failure, exit 1): a step timed out or was refused."""


class ProcessDied(RunFailed):
    """A process of the demo ended before the demo ended it."""

    def __init__(self, name: str, code: int, tail: str) -> None:
        self.name = name
        self.code = code
        super().__init__(f"{name} {exit_text(code)} during the run; its log ends:\n{tail}")


def exit_text(code: int) -> str:
    """``exited with 1`` or ``was killed by SIGKILL``."""
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"was killed by {signal.Signals(-code).name}"
    return f"exited with {code}"


class Fleet:
    """The demo's processes; ``close`` always ends every one of them."""

    def __init__(self, layout: DemoLayout, time_scale: float) -> None:
        self.layout = layout
        self.env = dict(os.environ, UDSSC_TIME_SCALE=repr(time_scale), PYTHONUNBUFFERED="1")
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.priorities: dict[str, str] = {}
        """process name → the scheduling priority it was given"""
        self._files: list[Any] = []

    def start(self, name: str, code: str, *args: str) -> None:
        out = open(self.layout.process_logs / f"{name}.log", "wb")  # noqa: SIM115 - kept open
        self._files.append(out)
        cmd = [sys.executable, "-c", code, *args]
        self.procs[name] = subprocess.Popen(
            cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=self.env
        )
        self.priorities[name] = raise_priority(name, self.procs[name].pid)

    def check_alive(self) -> None:
        """Raise ProcessDied for the first process that has ended."""
        dead = {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}
        if dead:
            name, rc = next(iter(dead.items()))
            raise ProcessDied(name, rc, self.log_tail(name))

    def log_tail(self, name: str) -> str:
        """The last lines of a process's stdout and stderr."""
        path = self.layout.process_logs / f"{name}.log"
        with contextlib.suppress(OSError):
            return path.read_text(errors="replace")[-800:]
        return ""

    def close(self, stages: list[list[str]] | None = None) -> dict[str, int | None]:
        """SIGTERM stage by stage, each waited for before the next (clients first, so they
        brake their motors while the world still holds their ptys), then the rest."""
        stages = [list(g) for g in (stages or [list(self.procs)])]
        named = {n for g in stages for n in g}
        stages.append([n for n in self.procs if n not in named])
        for group in stages:
            group = [n for n in group if n in self.procs]
            for n in group:
                if self.procs[n].poll() is None:
                    self.procs[n].send_signal(signal.SIGTERM)
            deadline = time.monotonic() + 10.0
            for n in group:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.procs[n].wait(max(0.1, deadline - time.monotonic()))
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        for f in self._files:
            f.close()
        return {n: p.returncode for n, p in self.procs.items()}


def _wait_for(what: str, check: Callable[[], bool], fleet: Fleet, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        fleet.check_alive()
        if time.monotonic() > deadline:
            raise RunFailed(f"timed out waiting for {what}")
        time.sleep(0.1)


def _status(layout: DemoLayout) -> dict[str, Any] | None:
    try:
        return request(layout.control_socket, "status", timeout_s=2.0)
    except UdsscError:
        return None


def _command(layout: DemoLayout, cmd: str) -> None:
    try:
        reply = request(layout.control_socket, cmd)
    except UdsscError as err:
        raise RunFailed(f"cannot send {cmd!r}: {err}") from None
    if not reply.get("ok"):
        raise RunFailed(f"mainframe refused {cmd!r}: {reply.get('message')}")


def _fleet_line(status: dict[str, Any], duration: float) -> str:
    every = status.get("fleet", [])
    rows = [r for r in every if r.get("driver", "cav") == "cav"]
    up = sum(1 for r in rows if r["link"] == "up")
    modes = Counter(r["mode"] for r in rows)
    humans = [r for r in every if r.get("driver") == "human"]
    tracked = sum(r["mode"] == "tracked" for r in humans)
    human_text = f"   human-driven tracked {tracked}/{len(humans)}" if humans else ""
    lat = [abs(r["lateral_m"]) for r in rows if r["lateral_m"] is not None]
    t = status.get("t_s") or 0.0
    worst = f"{1000 * max(lat):.1f} mm" if lat else "-"
    mode_text = " ".join(f"{m}:{n}" for m, n in sorted(modes.items()))
    return (
        f"  t = {t:5.1f} / {duration:.0f} s   links up {up}/{len(rows)}   {mode_text}"
        f"   worst lateral {worst}{human_text}"
    )


def run_realtime(
    scenario: Scenario,
    profiles: dict[int, SpeedProfile],
    run_dir: Path,
    duration: float,
    time_scale: float,
    seed: int,
    say: Say,
    desk_port: int | None = None,
    faults: Sequence[Fault] = (),
) -> tuple[DemoLayout, float, list[str]]:
    """Run one experiment in real time (× ``time_scale``): where its logs are, the world
    time (s) of the experiment's start, and what went wrong with the processes (a crash, a
    non-zero exit; empty when all went well). A process that dies ends the run early: the
    fleet is stopped and every process ended, so that what was logged can still be read.
    With ``desk_port`` the mainframe serves its control desk there. The world applies
    ``faults`` to the cars; the demo itself stalls the mainframe (SIGSTOP, SIGCONT)."""
    layout = write_configs(
        scenario, profiles, run_dir, time_scale=time_scale, seed=seed, desk_port=desk_port,
        duration=duration,
    )  # fmt: skip
    if faults:
        world = json.loads(layout.world_spec.read_text())
        world["faults"] = [f.spec() for f in faults if f.kind != "mainframe-stall"]
        layout.world_spec.write_text(json.dumps(world, indent=1))
    mf_stalls = [f for f in faults if f.kind == "mainframe-stall"]
    stalled = False
    st: dict[str, Any] | None = None
    fleet = Fleet(layout, time_scale)
    problems: list[str] = []
    died: str | None = None
    start_world = 0.0
    try:
        fleet.start(
            "world",
            "from citysim.world import main; raise SystemExit(main())",
            str(layout.world_spec),
        )
        ptys_file = layout.world_dir / "ptys.json"
        _wait_for("the world's ptys", ptys_file.exists, fleet, READY_TIMEOUT_S)
        world_info = json.loads(ptys_file.read_text())
        ptys = {int(k): v for k, v in world_info["ptys"].items()}
        write_cav_configs(scenario, layout, ptys)
        fleet.start(
            "mainframe",
            "from mainframe.cli import main; raise SystemExit(main())",
            "--config",
            str(layout.mainframe_config),
        )
        _wait_for(
            "the mainframe's control socket",
            lambda: _status(layout) is not None,
            fleet,
            READY_TIMEOUT_S,
        )
        if desk_port is not None:
            say(f"  control desk: http://127.0.0.1:{desk_port}/ (recording to"
                f" {layout.mainframe_logs / 'recording.mcap'})")  # fmt: skip
        for vid, cfg in layout.cav_configs.items():
            fleet.start(
                f"cav-{vid}",
                "from cav_client.cli import main; raise SystemExit(main())",
                "--config",
                str(cfg),
            )
        n = len(layout.cav_configs)

        def all_up() -> bool:
            st = _status(layout)
            return st is not None and sum(r["link"] == "up" for r in st.get("fleet", [])) == n

        def preflight_ok() -> bool:
            with contextlib.suppress(UdsscError):
                return bool(request(layout.control_socket, "preflight", timeout_s=2.0)["ok"])
            return False

        _wait_for("every car's status link", all_up, fleet, READY_TIMEOUT_S)
        _wait_for("every car's preflight (udssc-mainframe ctl preflight)", preflight_ok, fleet,
                  READY_TIMEOUT_S)  # fmt: skip
        humans = len(scenario.vehicles) - n
        driven = f" and {humans} human-driven (the world drives them)" if humans else ""
        say(f"  {n} CAVs{driven}, the mainframe and the world are up, preflight passed; arming")
        clients = [p for name, p in fleet.priorities.items() if name.startswith("cav-")]
        say(f"  priorities: mainframe {fleet.priorities['mainframe']}, world"
            f" {fleet.priorities['world']}, clients {clients[-1] if clients else '-'}")  # fmt: skip
        _command(layout, "arm")
        time.sleep(ARM_HOLD_S / time_scale)
        _command(layout, "start")
        # World time of the experiment's t = 0, to within one 20 ms tick.
        start_world = (time.monotonic() - world_info["t0_monotonic"]) * time_scale
        (layout.world_dir / START_FILE).write_text(json.dumps({"t_world": start_world}))
        say("  started: t = 0 broadcast to every car")
        next_print = 0.0  # s of experiment time: progress every PROGRESS_S
        while True:
            fleet.check_alive()
            if mf_stalls:
                t_now = (time.monotonic() - world_info["t0_monotonic"]) * time_scale - start_world
                want = any(f.active(t_now) for f in mf_stalls)
                if want != stalled:
                    fleet.procs["mainframe"].send_signal(signal.SIGSTOP if want else signal.SIGCONT)
                    stalled = want
                    say(f"  t = {t_now:.1f} s: mainframe {'stalled' if want else 'resumed'}")
                if stalled:
                    time.sleep(0.02)
                    continue
            st = _status(layout)
            t = (st or {}).get("t_s") or 0.0
            if st is not None and t >= next_print:
                say(_fleet_line(st, duration))
                next_print += PROGRESS_S
            if t >= duration:
                break
            time.sleep(0.1)
        if st is not None and st.get("supervisor"):
            (run_dir / SUPERVISION_FILE).write_text(json.dumps(st["supervisor"], indent=1) + "\n")
        _command(layout, "stop")
        say("  stop sent; cars brake to rest")
        time.sleep(STOP_TAIL_S / time_scale)
    except RunFailed as err:
        problems.append(str(err))
        if isinstance(err, ProcessDied):
            died = err.name
            say(f"  {err.name} {exit_text(err.code)}; stopping the fleet")
        else:
            say(f"  {err}; stopping the fleet")
        with contextlib.suppress(UdsscError):
            _command(layout, "stop")
            time.sleep(STOP_TAIL_S / time_scale)
    finally:
        if stalled:
            fleet.procs["mainframe"].send_signal(signal.SIGCONT)
        clients = [n for n in fleet.procs if n.startswith("cav-")]
        codes = fleet.close([clients, ["mainframe"], ["world"]])
        with contextlib.suppress(OSError):
            layout.control_socket.parent.rmdir()  # the private socket directory, now empty
    for name, rc in codes.items():
        if rc not in (0, None) and name != died:
            problems.append(f"{name} {exit_text(rc)}; its log ends:\n{fleet.log_tail(name)}")
    return layout, start_world, problems
