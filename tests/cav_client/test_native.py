"""The compiled client (mypyc, tools/build_native.py) against its Python sources: the same bytes
from the same recorded run, and the sources used whenever the build is not theirs."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cav_client import native

ROOT = Path(__file__).resolve().parents[2]
RUN = Path(__file__).with_name("native_run.py")


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory whose cav_client/ holds sources and a build of them: a copy of the one
    ``make native`` made, when it is current, else a build made here (about a minute)."""
    base = tmp_path_factory.mktemp("native")
    if native.built() and native.current():
        shutil.copytree(native.PACKAGE_DIR, base / "cav_client",
                        ignore=shutil.ignore_patterns("__pycache__", "bench"))  # fmt: skip
    else:
        proc = subprocess.run([sys.executable, str(ROOT / "tools" / "build_native.py"), "--out",
                               str(base)], capture_output=True, text=True, check=False)  # fmt: skip
        assert proc.returncode == 0, proc.stdout + proc.stderr
    assert native.built(base / "cav_client") and native.current(base / "cav_client")
    return base


def _python(base: Path, code_or_file: list[str], *, pure: bool = False) -> str:
    env = dict(os.environ, PYTHONPATH=str(base))
    env.pop(native.ENV, None)
    if pure:
        env[native.ENV] = "1"
    proc = subprocess.run([sys.executable, *code_or_file], env=env, capture_output=True,
                          text=True, check=False, cwd=base)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()[-1]


def test_compiled_and_pure_give_the_same_bytes(build: Path, tmp_path: Path) -> None:
    compiled = json.loads(_python(build, [str(RUN), str(tmp_path / "c")]))
    pure = json.loads(_python(build, [str(RUN), str(tmp_path / "p")], pure=True))
    assert compiled["running"] == "compiled" and compiled["describe"].startswith("compiled")
    assert pure["running"] == "pure" and native.ENV in pure["describe"]
    # every car's log and events, all their rows, and the state changes the faults caused
    assert compiled["logs"] == pure["logs"] == 8
    assert compiled["rows"] == pure["rows"] > 1000
    assert compiled["changes"] == pure["changes"] > 8
    assert compiled["sha256"] == pure["sha256"]


SHOW = (
    "from cav_client import native; import cav_client.core as c, cav_client.runner as r; "
    "print(native.running(), native.describe(), c.__file__.endswith('.py'), "
    "r.__file__.endswith('.py'), sep='|')"
)


def test_a_stale_build_is_not_used(build: Path, tmp_path: Path) -> None:
    shutil.copytree(build / "cav_client", tmp_path / "cav_client")
    assert _python(tmp_path, ["-c", SHOW]).startswith("compiled|compiled (mypyc")
    pkg = tmp_path / "cav_client"
    for name in ("lateral.py", "params.py"):  # a compiled module, then one the compiled ones use
        src = pkg / name
        before = src.read_text()
        src.write_text(before + "\n# edited after the build\n")
        running, words, core_py, runner_py = _python(tmp_path, ["-c", SHOW]).split("|")
        assert (running, core_py, runner_py) == ("pure", "True", "True")  # all the sources
        assert "older than the sources: make native" in words
        src.write_text(before)
    assert _python(tmp_path, ["-c", SHOW]).startswith("compiled|")


def test_the_sources_run_when_asked(build: Path) -> None:
    running, words, core_py, runner_py = _python(build, ["-c", SHOW], pure=True).split("|")
    assert (running, core_py, runner_py) == ("pure", "True", "True")
    assert words == f"pure Python ({native.ENV} is set)"
