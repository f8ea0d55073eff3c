"""Per-CAV fleet status built from STATUS packets: link, loss from sequence gaps, battery, mode,
errors. Sans-IO: every method takes ``now`` (s, monotonic)."""

from __future__ import annotations

from dataclasses import dataclass

from cityspec.wire import REASON_WORDS, ErrorCode, Mode, Reason, Status
from cityspec.wire_info import CarInfo

_MAX_GAP = 1000  # a larger forward jump in seq is a restarted client, not 1000 lost packets
_REJECT_WORDS = {
    "auth_missing": "not authenticated: status without a tag (the car has no key)",
    "auth_bad": "not authenticated: wrong key (tag does not match)",
    "auth_unexpected": "not authenticated: the car signs, this mainframe has no key for it",
    "session": "session handshake pending (status not bound to this mainframe's session)",
    "replay": "status rejected as a replay",
}


@dataclass(frozen=True)
class FleetRow:
    """One line of ``udssc-mainframe ctl status``."""

    vehicle_id: int
    """id of the CAV"""
    route: str
    """route id it drives"""
    link: str
    """'up' (status within the link timeout), 'down' (it stopped), 'never', or 'none' (a
    human-driven car: no client, no link)"""
    status_age_s: float | None
    """s since the last accepted status, None if never"""
    loss_pct: float
    """%, status packets lost (sequence gaps) out of those expected"""
    mode: str
    """the mode the CAV reports (lower case), '-' if never heard; a human-driven car's is
    'tracked' (a fresh pose from motion capture) or 'untracked'"""
    soc: int | None
    """%, state of charge"""
    battery_v: float | None
    """V, battery voltage"""
    lateral_m: float | None
    """m, last reported lateral error"""
    along_m: float | None
    """m, last reported along-path error"""
    overruns: int | None
    """count, the CAV's control-loop overruns"""
    last_error: str
    """the latest error: the CAV's failsafe cause or the mainframe's view of the link"""
    reason: str
    """why the CAV is not driving, in words ('-' when it is): what the CAV reports, or why the
    mainframe cannot hear it (no status, not authenticated, ...)"""
    rejected: int
    """count, status packets from this CAV rejected by the mainframe (auth, replay, malformed)"""
    driver: str = "cav"
    """'cav' (commanded) or 'human' (tracked by motion capture only, never sent a packet)"""
    speed_mps: float | None = None
    """m/s, its speed as motion capture measures it (None: not measured, or no fresh pose)"""


class CavLink:
    """What the mainframe knows about one CAV's uplink."""

    def __init__(self, vehicle_id: int, route: str, human: bool = False) -> None:
        self.vehicle_id = vehicle_id
        self.route = route
        self.human = human
        """a human-driven car: it has no link (a status claiming its id is refused)"""
        self.last: Status | None = None
        self.last_at: float | None = None
        self.received = 0
        self.lost = 0
        self.duplicates = 0
        self.rejected = 0
        self.last_error = ""
        self.last_reject = ""
        """the reason of the latest rejected status, cleared by the next accepted one"""
        self._last_seq: int | None = None
        self.info: CarInfo | None = None
        """the CAV's latest CAR_INFO (firmware, Nano link, calibration, why not driving)"""
        self.info_at: float | None = None
        """s, when it arrived"""

    def on_info(self, now: float, info: CarInfo) -> None:
        self.info, self.info_at = info, now

    def on_reject(self, reason: str) -> None:
        self.rejected += 1
        self.last_reject = reason
        self.last_error = f"rejected {reason}"

    def on_status(self, now: float, st: Status) -> None:
        if self._last_seq is not None:
            gap = (st.seq - self._last_seq) & 0xFFFFFFFF
            if gap == 0 or gap >= 1 << 31:
                self.duplicates += 1  # reordered or repeated: not a loss, not news
                return
            if gap <= _MAX_GAP:
                self.lost += gap - 1
        self._last_seq = st.seq
        self.last_reject = ""
        self.received += 1
        self.last, self.last_at = st, now
        if st.error != ErrorCode.NONE:
            self.last_error = st.error.name.lower()

    def rejected_words(self, now: float, timeout_s: float) -> str:
        """Why the mainframe cannot hear this CAV although it sends ('' when it can)."""
        if self.last_reject and not self.alive(now, timeout_s):
            return _REJECT_WORDS.get(self.last_reject, f"status rejected: {self.last_reject}")
        return ""

    def alive(self, now: float, timeout_s: float) -> bool:
        return self.last_at is not None and now - self.last_at <= timeout_s

    def row(
        self, now: float, timeout_s: float, speed_mps: float | None = None, tracked: bool = False
    ) -> FleetRow:
        """``speed_mps`` and ``tracked`` (a fresh pose) come from motion capture."""
        if self.human:
            return FleetRow(
                vehicle_id=self.vehicle_id,
                route=self.route,
                link="none",
                status_age_s=None,
                loss_pct=0.0,
                mode="tracked" if tracked else "untracked",
                soc=None,
                battery_v=None,
                lateral_m=None,
                along_m=None,
                overruns=None,
                last_error="-",
                reason="-" if tracked else "not seen by motion capture",
                rejected=self.rejected,
                driver="human",
                speed_mps=speed_mps,
            )
        st = self.last
        expected = self.received + self.lost
        link = "never" if st is None else ("up" if self.alive(now, timeout_s) else "down")
        err = self.last_error
        if link == "down":
            err = "no status"
        if link != "up" and self.last_reject:
            reason = self.rejected_words(now, timeout_s)
        elif link == "never":
            reason = "no status from the car (client not running or unreachable)"
        elif link == "down":
            reason = "no status for the link timeout (car stopped or unreachable)"
        else:
            reason = REASON_WORDS[Reason(st.reason)] if st is not None else "-"
        return FleetRow(
            vehicle_id=self.vehicle_id,
            route=self.route,
            link=link,
            status_age_s=None if self.last_at is None else now - self.last_at,
            loss_pct=100.0 * self.lost / expected if expected else 0.0,
            mode="-" if st is None else Mode(st.mode).name.lower(),
            soc=None if st is None else st.soc,
            battery_v=None if st is None else st.battery_mv / 1000.0,
            lateral_m=None if st is None else st.lateral,
            along_m=None if st is None else st.along,
            overruns=None if st is None else st.loop_overruns,
            last_error=err or "-",
            rejected=self.rejected,
            reason=reason,
            speed_mps=speed_mps,
        )


def format_table(rows: list[dict[str, object]]) -> str:
    """The fleet table printed by ``ctl status`` (rows as FleetRow dicts)."""
    head = [
        "id",
        "route",
        "link",
        "driver",
        "age s",
        "loss %",
        "mode",
        "soc %",
        "batt V",
        "lat mm",
        "along mm",
        "overruns",
        "v m/s",
        "rejected",
        "last error",
        "why not driving",
    ]

    def num(v: object, fmt: str, scale: float = 1.0) -> str:
        return "-" if v is None else format(float(v) * scale, fmt)  # type: ignore[arg-type]

    lines = [head]
    for r in rows:
        lines.append(
            [
                str(r["vehicle_id"]),
                str(r["route"]),
                str(r["link"]),
                str(r.get("driver", "cav")),
                num(r["status_age_s"], ".1f"),
                num(r["loss_pct"], ".1f"),
                str(r["mode"]),
                "-" if r["soc"] is None else str(r["soc"]),
                num(r["battery_v"], ".2f"),
                num(r["lateral_m"], ".1f", 1e3),
                num(r["along_m"], ".1f", 1e3),
                "-" if r["overruns"] is None else str(r["overruns"]),
                num(r.get("speed_mps"), ".3f"),
                str(r["rejected"]),
                str(r["last_error"]),
                str(r.get("why") or r.get("reason") or "-"),
            ]
        )
    widths = [max(len(line[c]) for line in lines) for c in range(len(head))]
    return "\n".join(
        "  ".join(
            cell.rjust(w) if c not in (1, 2, 3, 6, 14, 15) else cell.ljust(w)
            for c, (cell, w) in enumerate(zip(line, widths, strict=True))
        ).rstrip()
        for line in lines
    )
