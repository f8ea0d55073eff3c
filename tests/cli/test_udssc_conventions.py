"""The command-line conventions of ``udssc`` and every subcommand: --version, exit codes (0 ok,
1 runtime failure, 2 usage or bad input), -q/-v, plain help texts, times with units, the map
format from the file's extension, and --vehicles naming a vehicle that is not there."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tty
from pathlib import Path

import pytest

from cityspec.cliopts import parse_length, parse_time, version
from udssc.cli import _subparsers, build_parser, main

REPO = Path(__file__).resolve().parents[2]
UDSSC = Path(sys.executable).parent / "udssc"
FIXTURE = REPO / "tests" / "cityspec" / "data" / "two_loops.yaml"
DEFAULT = REPO / "scenarios" / "udssc.yaml"


def _all_parsers() -> list[argparse.ArgumentParser]:
    out: list[argparse.ArgumentParser] = []

    def walk(p: argparse.ArgumentParser) -> None:
        out.append(p)
        for child in _subparsers(p):
            walk(child)

    walk(build_parser())
    return out


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    try:
        rc = main(list(argv))
    except SystemExit as exc:  # argparse: --version, --help, usage errors
        rc = int(exc.code or 0)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# -- --version and help --------------------------------------------------------------------------


def test_version_from_the_installed_program() -> None:
    proc = subprocess.run([str(UDSSC), "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    assert proc.stdout == f"udssc {version()}\n"
    assert version() == "0.1.0"  # pyproject.toml's


def test_every_command_answers_version_and_has_q_and_v(capsys: pytest.CaptureFixture[str]) -> None:
    parsers = _all_parsers()
    progs = [p.prog for p in parsers]
    for name in ("udssc sim", "udssc demo", "udssc plan", "udssc analyze", "udssc map"):
        assert name in progs
    assert "udssc scenario check" in progs and "udssc nano info" in progs
    for p in parsers:
        options = {s for a in p._actions for s in a.option_strings}
        assert {"--version", "-q", "--quiet", "-v", "--verbose"} <= options, p.prog
        words = p.prog.split()[1:]
        rc, out, _ = _run(capsys, *words, "--version")
        assert (rc, out) == (0, f"udssc {version()}\n"), p.prog


def test_help_texts_are_plain(capsys: pytest.CaptureFixture[str]) -> None:
    for p in _all_parsers():
        text = p.format_help()
        assert "`" not in text, p.prog
        words = text.lower().split()
        for internal in ("lazily", "imported", "readme's", "sans-io", "helper", "issue", "core"):
            assert internal not in words, (p.prog, internal)
    # The time rule is stated where time options are.
    sim = next(p for p in _all_parsers() if p.prog == "udssc sim")
    assert "Times take a unit: 20ms, 0.5s, 2s" in " ".join(sim.format_help().split())


# -- exit codes ----------------------------------------------------------------------------------


def test_exit_2_for_usage_and_bad_input(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, _, err = _run(capsys, "sim", str(FIXTURE), "-o", str(tmp_path), "--no-such-option")
    assert rc == 2 and "unrecognized arguments: --no-such-option" in err
    rc, _, err = _run(capsys, "sim", str(tmp_path / "none.yaml"), "-o", str(tmp_path / "r"))
    assert rc == 2 and err.startswith(f"udssc: error: {tmp_path / 'none.yaml'}")
    assert "Traceback" not in err
    rc, _, err = _run(capsys, "frobnicate")
    assert rc == 2 and "invalid choice: 'frobnicate'" in err


def test_exit_1_when_the_run_fails(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    # Every packet lost: no car ever gets a trajectory. That is a failed run, not a table of "-".
    out = tmp_path / "lost"
    rc, printed, err = _run(
        capsys, "sim", str(FIXTURE), "-o", str(out), "--duration", "2", "--loss", "100%", "-q"
    )
    assert rc == 1
    assert "no car tracked a trajectory in this run" in err
    assert (out / "summary.json").exists() and "route" in printed  # what it has is written


def test_exit_1_when_a_device_does_not_answer(capsys: pytest.CaptureFixture[str]) -> None:
    master, slave = os.openpty()  # a serial port with nothing behind it
    try:
        tty.setraw(slave)
        port = os.ttyname(slave)
        rc, out, err = _run(capsys, "nano", "info", port, "--timeout", "300ms")
    finally:
        os.close(master)
        os.close(slave)
    assert rc == 1 and out == ""
    assert err == f"udssc: error: {port}: no VERSION within 0.3 s\n"


def test_exit_0_on_success(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, printed, _ = _run(capsys, "sim", str(FIXTURE), "-o", str(tmp_path), "--duration", "2")
    assert rc == 0 and "collisions: 0" in printed


# -- -q / -v -------------------------------------------------------------------------------------


def _no_cpu(text: str) -> str:
    return re.sub(r"in [0-9.]+ s CPU", "in … s CPU", text)


def test_quiet_and_verbose(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    base = ["sim", str(FIXTURE), "-o", str(tmp_path / "r"), "--duration", "1"]
    rc, normal_out, normal_err = _run(capsys, *base)
    assert rc == 0
    assert normal_err.startswith("udssc sim: two-loops, 3 vehicles, 1 s, into ")
    rc, quiet_out, quiet_err = _run(capsys, *base, "-q")
    assert rc == 0 and quiet_err == ""
    # The results stay, all but the CPU time the run took.
    assert _no_cpu(quiet_out).splitlines()[1:] == _no_cpu(normal_out).splitlines()[1:]
    rc, _, verbose_err = _run(capsys, "-v", *base)  # before the command works as well
    assert rc == 0
    first = verbose_err.splitlines()[0]
    assert first.startswith("udssc command=sim ") and "duration=1.0" in first
    assert "udssc sim: two-loops" in verbose_err


# -- times with units ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "bare", "seconds"),
    [
        ("20ms", False, 0.02),
        ("0.5s", False, 0.5),
        ("2s", False, 2.0),
        ("1.5min", False, 90.0),
        (".25s", False, 0.25),
        ("20", True, 20.0),
        ("1e-3s", False, 0.001),
    ],
)
def test_times_parse_with_their_units(text: str, bare: bool, seconds: float) -> None:
    assert parse_time(text, bare_seconds=bare) == pytest.approx(seconds)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("20", "'20' has no unit; write 20ms or 20s"),
        ("20h", "'20h' is not a time"),
        ("fast", "'fast' is not a time"),
        ("1e999s", "'1e999s' is not finite"),
    ],
)
def test_times_without_or_with_bad_units_are_refused(text: str, message: str) -> None:
    with pytest.raises(ValueError, match="^" + message.replace("(", r"\(")):
        parse_time(text, bare_seconds=False)


def test_sim_and_demo_time_options(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    p = build_parser()
    times = ["--delay", "20ms", "--jitter", "0.005s", "--mocap-latency", "5ms"]
    a = p.parse_args(
        ["sim", "x.yaml", "-o", "r", *times, "--mocap-noise", "0.3mm", "--duration", "1.5min"]
    )
    assert (a.delay, a.jitter, a.mocap_latency) == pytest.approx((0.02, 0.005, 0.005))
    assert (a.mocap_noise, a.duration) == pytest.approx((0.0003, 90.0))
    a = p.parse_args(["demo", "--duration", "20", "--free-flow"])
    assert a.duration == 20.0
    for option in ("--delay", "--jitter", "--mocap-latency"):
        rc, out, err = _run(capsys, "sim", str(FIXTURE), "-o", str(tmp_path), option, "20")
        assert rc == 2 and out == ""
        assert f"error: argument {option}: '20' has no unit; write 20ms or 20s" in err
    rc, _, err = _run(capsys, "sim", str(FIXTURE), "-o", str(tmp_path), "--mocap-noise", "0.3")
    assert rc == 2 and "'0.3' has no unit; write 0.3mm or 0.3m" in err
    rc, _, err = _run(capsys, "demo", "--duration", "0s")
    assert rc == 2 and "argument --duration: 0s must be more than 0 s" in err


def test_plan_analyze_and_nano_time_options() -> None:
    p = build_parser()
    a = p.parse_args(["plan", "x.yaml", "-o", "d", "--step", "50ms", "--duration", "2min"])
    assert (a.step, a.duration) == pytest.approx((0.05, 120.0))
    a = p.parse_args(["nano", "info", "emu://", "--timeout", "500ms"])
    assert a.timeout == pytest.approx(0.5)
    with pytest.raises(SystemExit):
        p.parse_args(["plan", "x.yaml", "-o", "d", "--step", "0.05"])


# -- map formats ---------------------------------------------------------------------------------

MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF-"}


@pytest.mark.parametrize("ext", ["png", "svg", "pdf", "SVG"])
def test_map_writes_the_format_its_extension_names(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, ext: str
) -> None:
    out = tmp_path / f"city.{ext}"
    rc, printed, _ = _run(capsys, "map", str(FIXTURE), "-o", str(out), "--dpi", "40")
    assert rc == 0 and printed.startswith(f"wrote {out}")
    head = out.read_bytes()[:400]
    if ext.lower() == "svg":
        assert head.startswith(b"<?xml") and b"<svg" in head
    else:
        assert head.startswith(MAGIC[ext])


@pytest.mark.parametrize("name", ["city.jpg", "city", "city.png.txt"])
def test_map_refuses_an_extension_it_cannot_write(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, name: str
) -> None:
    out = tmp_path / name
    rc, printed, err = _run(capsys, "map", str(FIXTURE), "-o", str(out))
    assert rc == 2 and printed == ""
    assert err.startswith(f"udssc: error: {out}: cannot tell the format from the extension")
    assert "name the file .png, .svg or .pdf" in err
    assert not out.exists()


# -- --vehicles ----------------------------------------------------------------------------------


def test_analyze_vehicles_with_no_such_vehicle_is_an_error(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    run = tmp_path / "run"
    assert _run(capsys, "sim", str(FIXTURE), "-o", str(run), "--duration", "2", "-q")[0] == 0
    args = ["analyze", str(run), "-o", str(tmp_path / "a"), "--no-plots", "--duration", "2"]
    rc, out, err = _run(capsys, *args, "--vehicles", "99")
    assert rc == 2 and out == ""
    assert err == f"udssc: error: --vehicles: no vehicle 99 in {run}\n"
    assert not (tmp_path / "a" / "report.txt").exists()
    rc, out, _ = _run(capsys, *args, "--vehicles", "1,2")
    assert rc == 0 and (tmp_path / "a" / "report.txt").exists()


def test_lengths_parse_with_their_units() -> None:
    assert parse_length("0.3mm") == pytest.approx(0.0003)
    assert parse_length("2cm") == pytest.approx(0.02)
    with pytest.raises(ValueError, match="has no unit"):
        parse_length("2")
