"""Opening the observers a mainframe config asks for: the recording, the live Foxglove server
and the control desk (with its token file)."""

from __future__ import annotations

import os
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cityspec.errors import UdsscError
from mainframe.commands import command

if TYPE_CHECKING:
    from mainframe.runner import MainframeDaemon


async def open_observers(d: MainframeDaemon, log: Any) -> dict[str, Any]:
    """The recording, the live Foxglove server and the control desk, as configured; returns
    what the 'ready' event shows of them."""
    from mainframe.recorder import RECORDING_FILE, Recorder, sdk_available

    cfg, fleet = d.cfg, d.observers.fleet
    geo = cfg.scenario.vehicle
    shown: dict[str, Any] = {}
    if cfg.record or cfg.foxglove_bind is not None:
        if sdk_available():
            rec = Recorder(
                cfg.log_dir / RECORDING_FILE,
                d.core,
                fleet,
                Path(cfg.scenario.path),
                cfg.profile_dir,
                (geo.length, geo.width),
                foxglove_bind=cfg.foxglove_bind,
                horizon_s=cfg.core.horizon_s,
            )
            d.observers.all.append(rec)
            shown["recording"] = str(rec.path)
            if rec.foxglove_port is not None:
                shown["foxglove_port"] = rec.foxglove_port
        else:
            log.warning(
                "not_recording", reason="foxglove-sdk is missing: pip install 'udssc[desk]'"
            )
    if cfg.desk_bind is not None:
        from mainframe.desk import Desk

        desk = Desk(*cfg.desk_bind, cfg.scenario, d.core, fleet, partial(command, d),
                    cfg.core.horizon_s)  # fmt: skip
        try:
            await desk.start()
        except OSError as err:
            raise UdsscError(
                f"cannot serve the desk on {cfg.desk_bind[0]}:{cfg.desk_bind[1]}: {err.strerror}",
                file=str(cfg.path),
                where="desk.bind",
            ) from None
        d.observers.all.append(desk)
        d.desk_url = desk.server.url
        token_file = cfg.log_dir / "desk-url"
        fd = os.open(token_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{desk.server.url}?token={desk.server.token}\n")
        shown["desk"] = desk.server.url
        shown["desk_token_file"] = str(token_file)
    return shown
