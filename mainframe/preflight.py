"""Preflight: is every car ready for a coordinated run? Sans-IO, from what the mainframe knows:
the status link, the pose age, the battery in STATUS, the authentication counters, and the car's
CAR_INFO (Nano firmware, Nano link, calibration, its own reason for not driving). ``ctl
preflight`` prints it; ``ctl arm`` refuses unless every car passes (``--force`` arms anyway)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

from cityspec.wire import REASON_WORDS, Mode, Reason
from cityspec.wire_info import CALIBRATED, NANO_SEEN, CarInfo

if TYPE_CHECKING:
    from mainframe.core import MainframeCore

MIN_BATTERY_MV = 7400
"""mV: the least battery voltage a car may start a run with (the car stops itself at 7.25 V)"""
INFO_MAX_AGE_S = 3.0
"""s: a CAR_INFO older than this (they come at 1 Hz) counts as missing"""
EMULATOR_BUILD_ID = 0x454D5531
CHECKS = ("link", "pose", "battery", "firmware", "auth", "calibration", "car")
HUMAN_DETAIL = "not checked: human-driven, no udssc client"
"""what a human-driven car's items other than the pose say (only motion capture sees it)"""


@dataclass(frozen=True)
class Check:
    """One line item of a car's preflight."""

    name: str
    """one of CHECKS"""
    ok: bool
    """True when this item does not stop the car from a run"""
    detail: str
    """what was found, in words"""


@dataclass(frozen=True)
class CarPreflight:
    """One car's preflight."""

    vehicle_id: int
    """id of the CAV"""
    checks: tuple[Check, ...]
    """the items, in CHECKS order"""
    human: bool = False
    """a human-driven car: only its pose is checked (it has no client and is never commanded)"""

    @property
    def ready(self) -> bool:
        """True when every item passes."""
        return all(c.ok for c in self.checks)

    def failures(self) -> list[str]:
        """'name: detail' of every failing item."""
        return [f"{c.name}: {c.detail}" for c in self.checks if not c.ok]


def _link(core: MainframeCore, i: int, now: float) -> Check:
    link = core.links[i]
    timeout = core.settings.link_timeout_s
    if link.last_at is None:
        return Check("link", False, "never heard from the car (udssc-cav running? its address?)")
    age = now - link.last_at
    if age > timeout:
        return Check("link", False, f"down: no status for {age:.1f} s")
    row = link.row(now, timeout)
    return Check("link", True, f"up, {row.loss_pct:.1f} % loss")


def _pose(core: MainframeCore, i: int, now: float) -> Check:
    stamp = float(core.pstamp[i])
    if stamp == float("-inf"):
        return Check("pose", False, "no pose from motion capture (object name? tracked?)")
    age = now - stamp
    if age > core.settings.pose_max_age_s:
        return Check("pose", False, f"stale: last pose {age:.1f} s ago")
    return Check("pose", True, f"fresh, {age * 1e3:.0f} ms old")


def _battery(core: MainframeCore, i: int) -> Check:
    st = core.links[i].last
    if st is None:
        return Check("battery", False, "unknown (no status)")
    text = f"{st.battery_mv / 1000:.2f} V, {st.soc} %"
    if st.battery_mv < MIN_BATTERY_MV:
        return Check("battery", False, f"{text}: below {MIN_BATTERY_MV / 1000:.2f} V, charge it")
    return Check("battery", True, text)


def _info(core: MainframeCore, i: int, now: float) -> CarInfo | None:
    link = core.links[i]
    if link.info is None or link.info_at is None or now - link.info_at > INFO_MAX_AGE_S:
        return None
    return link.info


def _firmware(core: MainframeCore, i: int, now: float) -> Check:
    info = _info(core, i, now)
    if info is None:
        return Check("firmware", False, "unknown: no CAR_INFO from the car")
    if not info.flags & NANO_SEEN:
        return Check("firmware", False, f"no VERSION from the Nano (link {info.nano_link})")
    build = "emulated" if info.build_id == EMULATOR_BUILD_ID else f"build {info.build_id:08x}"
    text = f"{info.fw_major}.{info.fw_minor}.{info.fw_patch} {build}"
    if info.nano_link != "ready":
        return Check("firmware", False, f"{text}, Nano link {info.nano_link}: {info.reason}")
    return Check("firmware", True, f"{text}, configured")


def _auth(core: MainframeCore, i: int) -> Check:
    link = core.links[i]
    keyed = core.keys.signer(link.vehicle_id) is not None
    if not keyed:
        return Check("auth", True, "off (no key for this car)")
    if link.received == 0 and link.rejected:
        return Check("auth", False, f"every status rejected ({link.last_error}): the car's key?")
    if link.received == 0:
        return Check("auth", False, "HMAC on, no authenticated status yet")
    return Check("auth", True, f"HMAC ok, {link.rejected} rejected")


def _calibration(core: MainframeCore, i: int, now: float) -> Check:
    info = _info(core, i, now)
    if info is None:
        return Check("calibration", False, "unknown: no CAR_INFO from the car")
    if not info.flags & CALIBRATED:
        return Check("calibration", False, "none in the car's config (udssc car calibrate)")
    return Check("calibration", True, "present")


def _car(core: MainframeCore, i: int, now: float) -> Check:
    st = core.links[i].last
    if st is None:
        return Check("car", False, "no status")
    if st.mode == Mode.FAULT:
        info = _info(core, i, now)
        why = info.reason if info is not None and info.reason else st.error.name.lower()
        return Check("car", False, f"fault: {why}")
    return Check("car", True, st.mode.name.lower())


def preflight(core: MainframeCore, now: float) -> list[CarPreflight]:
    """Every car's preflight at ``now``, in fleet order."""
    out = []
    for i, link in enumerate(core.links):
        if core.cavs[i].human:
            link_item = Check("link", True, "none: human-driven, never sent a packet")
            rest = tuple(Check(name, True, HUMAN_DETAIL) for name in CHECKS[2:])
            out.append(CarPreflight(link.vehicle_id, (link_item, _pose(core, i, now), *rest), True))
            continue
        checks = (
            _link(core, i, now),
            _pose(core, i, now),
            _battery(core, i),
            _firmware(core, i, now),
            _auth(core, i),
            _calibration(core, i, now),
            _car(core, i, now),
        )
        out.append(CarPreflight(link.vehicle_id, checks))
    return out


def not_driving(core: MainframeCore, i: int, now: float) -> str:
    """Why car ``i`` is not driving, in words ('' while it reports RUN)."""
    link = core.links[i]
    if link.human:  # never commanded: it drives when its driver does; say when it is unseen
        pose = _pose(core, i, now)
        return "" if pose.ok else pose.detail
    st = link.last
    rejected = link.rejected_words(now, core.settings.link_timeout_s)
    if rejected:  # it sends, but its status does not authenticate (or is not bound yet)
        return rejected
    if st is None:
        return "never heard from the car"
    if now - (link.last_at or now) > core.settings.link_timeout_s:
        return f"no status for {now - (link.last_at or now):.1f} s"
    if st.mode == Mode.RUN:
        return ""
    info = _info(core, i, now)
    if info is not None and info.reason:
        return info.reason
    if st.reason != Reason.NONE:
        return REASON_WORDS[st.reason]
    pose = _pose(core, i, now)
    if not pose.ok:
        return pose.detail
    return f"{st.mode.name.lower()} ({st.error.name.lower()})"


def as_json(rows: list[CarPreflight]) -> list[dict[str, object]]:
    """JSON-serialisable rows for the control socket."""
    return [
        {
            "vehicle_id": r.vehicle_id,
            "driver": "human" if r.human else "cav",
            "ready": r.ready,
            "checks": [asdict(c) for c in r.checks],
        }
        for r in rows
    ]


def format_preflight(rows: list[dict[str, object]]) -> str:
    """The ``ctl preflight`` table: one line per car, PASS/FAIL per item with its detail."""
    lines = []
    for r in rows:
        verdict = "READY" if r["ready"] else "NOT READY"
        who = " (human-driven)" if r.get("driver") == "human" else ""
        lines.append(f"car {r['vehicle_id']}{who}: {verdict}")
        for c in r["checks"]:  # type: ignore[attr-defined]
            mark = "pass" if c["ok"] else "FAIL"
            lines.append(f"  {mark:4}  {c['name']:<11}  {c['detail']}")
    return "\n".join(lines)
