"""Compile the CAV client's 50 Hz path with mypyc (``make native``): extension modules beside the
sources in cav_client/ (or in ``--out DIR``, on a copy of the package), and the digests of the
sources they came from (cav_client/native-build.json), without which they are not used.

Optional: without mypyc (the test extra) or a C compiler and the Python headers it says so and
exits 0 with ``--if-possible``, and the client runs its Python sources. See docs/native.md.

    .venv/bin/python tools/build_native.py [--out DIR] [--if-possible]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import sysconfig
import tempfile
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cav_client import native  # noqa: E402


def missing() -> str | None:
    """Why a build cannot run here, or None."""
    try:
        import mypyc.build  # noqa: F401
        import setuptools  # noqa: F401
    except ImportError as err:
        return f"{err.name} is not installed (pip install '.[test]')"
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").exists():
        return "the Python headers are missing (Debian: python3-dev)"
    cc = sysconfig.get_config_var("CC") or "cc"
    if shutil.which(cc.split()[0]) is None:
        return f"no C compiler ({cc})"
    return None


def build(out: Path | None = None) -> Path:
    """Compile the group; returns the package directory that holds the result."""
    from mypyc.build import mypycify
    from setuptools import setup

    if out is None:
        base = ROOT
    else:
        base = out
        (base / "cav_client").mkdir(parents=True, exist_ok=True)
        for src in (ROOT / "cav_client").glob("*.py"):
            shutil.copy2(src, base / "cav_client" / src.name)
    pkg = base / "cav_client"
    (pkg / native.MANIFEST.name).unlink(missing_ok=True)  # not current until the build succeeds
    paths = [f"cav_client/{m.rpartition('.')[2]}.py" for m in native.MODULES]
    if out is not None:  # the copy imports cityspec and arduino_proto from this checkout
        os.environ["MYPYPATH"] = os.pathsep.join(
            p for p in (str(ROOT), os.environ.get("MYPYPATH", "")) if p
        )
    with tempfile.TemporaryDirectory(prefix="udssc-native-") as tmp:
        cwd = os.getcwd()
        os.chdir(base)
        try:
            with warnings.catch_warnings():
                # setuptools' and wheel's deprecation notices say nothing about this build
                warnings.simplefilter("ignore")
                exts = mypycify(paths, group_name=native.GROUP, target_dir=f"{tmp}/c")
                setup(
                    name="udssc-native",
                    ext_modules=exts,
                    script_args=["-q", "build_ext", "--inplace", "--build-temp", f"{tmp}/o"],
                )
        finally:
            os.chdir(cwd)
    manifest = {"python": sys.version.split()[0], "sources": native.source_digests(pkg)}
    (pkg / native.MANIFEST.name).write_text(json.dumps(manifest, indent=1) + "\n")
    return pkg


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="build on a copy of cav_client/ in this directory")
    ap.add_argument("--if-possible", action="store_true",
                    help="exit 0, saying why, where mypyc or a compiler is missing")  # fmt: skip
    args = ap.parse_args()
    why = missing()
    if why is not None:
        print(f"build_native: not built: {why}; the client runs its Python sources")
        return 0 if args.if_possible else 1
    try:
        pkg = build(args.out)
    except (Exception, SystemExit) as err:  # setuptools ends a failed compile with SystemExit
        if not args.if_possible:
            raise
        # Whatever it left is not recorded as current, so the client keeps to its sources.
        print(f"build_native: not built: the compile failed ({err}); the client runs its Python"
              " sources")  # fmt: skip
        return 0
    print(f"build_native: {len(native.MODULES)} modules compiled into {pkg}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
