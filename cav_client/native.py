"""The optional compiled client: the 50 Hz path's modules built with mypyc (``make native``,
tools/build_native.py) into extension modules beside their sources.

The Python sources are the reference. Python imports an extension module in preference to the
source of the same name, so a build takes effect by itself; this module decides, once, at the
first import of ``cav_client``, whether it may:

- ``UDSSC_PURE_PYTHON=1`` in the environment: the sources run (a fallback, and the reference run
  of the equivalence test);
- a build whose recorded source digests no longer match the package's sources (any module of
  ``cav_client`` edited after ``make native``): the sources run, and ``describe()`` says the
  build is stale.

It is all or nothing: compiled modules call each other directly, so a compiled core with one
pure module beside it would still run the compiled copy of that module's code.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

MODULES = (
    "cav_client.core",
    "cav_client.estimator",
    "cav_client.lateral",
    "cav_client.longitudinal",
    "cav_client.trajectory",
    "cav_client.tracker",
    "cav_client.nano_link",
    "cav_client.csvlog",
    "cav_client.runner",
)
"""the modules compiled together (one mypyc group)"""
GROUP = "cav_client._native"
"""the mypyc group: its shared library is cav_client/_native__mypyc.*.so"""
ENV = "UDSSC_PURE_PYTHON"
PACKAGE_DIR = Path(__file__).resolve().parent
MANIFEST = PACKAGE_DIR / "native-build.json"
"""written by the build: the SHA-256 of each source of the package it was built from"""

_state = "pure"  # set once by guard(): "compiled", "pure", "forced" or "stale"


def source_digests(directory: Path = PACKAGE_DIR) -> dict[str, str]:
    """file name → SHA-256 (hex) of every module of the package in ``directory``: the compiled
    ones and those they use (params, failsafe, report...), whose types the compiled code relies
    on."""
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(directory.glob("*.py"))
    }


def built(directory: Path = PACKAGE_DIR) -> bool:
    """True when an extension module of the group is present in ``directory``."""
    return any(
        (directory / f"{m.rpartition('.')[2]}{suffix}").exists()
        for m in MODULES
        for suffix in importlib.machinery.EXTENSION_SUFFIXES
    )


def current(directory: Path = PACKAGE_DIR) -> bool:
    """True when ``directory`` holds a build made from its sources as they are now."""
    try:
        recorded = json.loads((directory / MANIFEST.name).read_text())["sources"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return bool(recorded == source_digests(directory))


class _Sources(importlib.abc.MetaPathFinder):
    """Finds the listed modules' .py sources, ahead of their extension modules."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MODULES:
            return None
        leaf = fullname.rpartition(".")[2] + ".py"
        for entry in path if path is not None else sys.path:
            src = Path(entry) / leaf
            if src.is_file():
                return importlib.util.spec_from_file_location(fullname, src)
        return None


def guard() -> None:
    """Decide compiled or pure (cav_client/__init__.py calls it before any listed module is
    imported)."""
    global _state
    if not built():
        _state = "pure"
        return
    if os.environ.get(ENV, "") not in ("", "0"):
        _state = "forced"
    else:
        _state = "compiled" if current() else "stale"
    if _state != "compiled" and not any(isinstance(f, _Sources) for f in sys.meta_path):
        sys.meta_path.insert(0, _Sources())


def running() -> str:
    """'compiled' or 'pure': what the listed modules that are imported now actually are."""
    loaded = [sys.modules[m] for m in MODULES if m in sys.modules]
    ext = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    if loaded and all(str(getattr(m, "__file__", "")).endswith(ext) for m in loaded):
        return "compiled"
    return "pure"


def describe() -> str:
    """What runs, in words (for the start log and the benchmarks)."""
    if _state == "compiled":
        return f"compiled (mypyc, {len(MODULES)} modules)"
    if _state == "forced":
        return f"pure Python ({ENV} is set)"
    if _state == "stale":
        return "pure Python (the compiled modules are older than the sources: make native)"
    return "pure Python"
