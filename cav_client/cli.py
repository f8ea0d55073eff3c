"""udssc-cav --config FILE: the car's program. Exit codes: 0 after a clean stop (SIGTERM), 1 a
runtime failure (the listen port taken and the like), 2 usage or bad input."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import socket
import sys
import time
from collections.abc import Sequence

import structlog

from cav_client.config import CavConfig, Endpoint, load_config
from cav_client.core import CavCore
from cav_client.csvlog import RunLog
from cav_client.runner import CavRunner
from cityspec import cliopts
from cityspec.errors import ConfigError, UdsscError
from cityspec.scenario import load_scenario
from cityspec.timebase import from_env
from cityspec.wire_auth import KeyRing, load_key


def make_core(cfg: CavConfig) -> CavCore:
    """The control core for the configured car: its route from the scenario, its key."""
    scenario = load_scenario(cfg.scenario)
    try:
        spec = scenario.vehicle_by_id(cfg.vehicle_id)
    except KeyError:
        raise ConfigError(
            f"vehicle {cfg.vehicle_id} is not in scenario {cfg.scenario}",
            file=cfg.file,
            where="vehicle_id",
        ) from None
    route = scenario.routes[spec.route]
    keys = KeyRing(load_key(cfg.key_file)) if cfg.key_file is not None else None
    return CavCore(cfg.vehicle_id, route, cfg.params, keys)


def build(cfg: CavConfig) -> tuple[CavCore, RunLog]:
    """The core for the configured car, and its run log (created in ``log_dir``)."""
    core = make_core(cfg)
    try:
        runlog = RunLog(cfg.log_dir, cfg.vehicle_id)
    except OSError as exc:
        raise ConfigError(
            f"cannot write logs: {exc.strerror}", file=cfg.file, where="log_dir"
        ) from None
    return core, runlog


class _Stderr:
    """Whatever ``sys.stderr`` is at write time (tests swap it; a bound file may be closed)."""

    def write(self, text: str) -> int:
        return sys.stderr.write(text)

    def flush(self) -> None:
        sys.stderr.flush()


STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
"""the signals that end the car's loop with a controlled stop"""
LOG_LEVELS = {-1: logging.WARNING, 0: logging.INFO, 1: logging.DEBUG}
"""verbosity (-q, none, -v) → the least severe event logged"""


def _configure_logging(level: int = 0) -> None:
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.JSONRenderer(),
        ],
        wrapper_class=structlog.make_filtering_bound_logger(LOG_LEVELS[max(-1, min(1, level))]),
        logger_factory=structlog.PrintLoggerFactory(_Stderr()),  # type: ignore[arg-type]
    )


def resolve_mainframe(cfg: CavConfig) -> CavConfig:
    """The config with ``mainframe.host`` as a numeric address, looked up once at start: an
    unknown host is a config error, not a car that sends its status nowhere."""
    host, port = cfg.mainframe.host, cfg.mainframe.port
    try:
        info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as err:
        raise ConfigError(
            f"cannot resolve {host!r}: {getattr(err, 'strerror', None) or err}",
            file=cfg.file,
            where="mainframe.host",
        ) from None
    return dataclasses.replace(cfg, mainframe=Endpoint(str(info[0][4][0]), port))


def _run(cfg: CavConfig) -> int:
    cfg = resolve_mainframe(cfg)
    core, runlog = build(cfg)
    tb = from_env()  # real time unless a demo runs the city faster
    clock = time.monotonic if tb.scale == 1.0 else tb.now  # read twice a step: no wrapper
    runner = CavRunner(cfg, core, runlog, clock=clock, clock_scale=tb.scale)
    # No event loop: the loop sleeps in time.sleep, and SIGTERM or SIGINT only asks it to stop
    # (the step under way finishes, then BRAKE and the logs closed, exit 0).
    old = {sig: signal.signal(sig, lambda *_: runner.request_stop()) for sig in STOP_SIGNALS}
    try:
        return runner.run_blocking()
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``udssc-cav``."""
    parser = argparse.ArgumentParser(
        prog="udssc-cav",
        description="The car's program: tracks the mainframe's trajectory and drives the Nano.",
        epilog="Events are JSON lines on stderr (the journal). -q: warnings and errors only; "
        "-v: debug events too. Exit codes: 0 after a clean stop (SIGTERM), 1 a runtime failure "
        "(the listen port taken and the like), 2 usage or bad input.",
    )
    parser.add_argument("--config", required=True, help="YAML config (docs/cav-config.md)")
    cliopts.add_common(parser, "udssc-cav")
    args = parser.parse_args(argv)
    _configure_logging(cliopts.verbosity(args))
    try:
        cfg = load_config(args.config)
        return _run(cfg)
    except UdsscError as err:
        print(f"udssc-cav: error: {err}", file=sys.stderr)
        return cliopts.EXIT_USAGE
    except OSError as err:  # the listen port taken, and the like
        print(f"udssc-cav: error: {args.config}: {err.strerror or err}", file=sys.stderr)
        return cliopts.EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
