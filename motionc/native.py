"""Native helpers: the system C compiler, atomic build folders, and small robot-independent C helpers
(`runtime/motionc_parse.c`, `motionc_fk.c`) built once and cached. Imports no solver stack."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from importlib.resources import files
from pathlib import Path

from motionc.cache import cache_dir
from motionc.errors import MotioncError

RUNTIME_DIR = Path(str(files("motionc").joinpath("runtime")))  # package data


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise MotioncError("no C compiler found (install gcc, or set CC); or use --backend interpreted")
    return cc


def compiler_id(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout.splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        return cc


def run_compiler(cmd: list[str], what: str) -> None:
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise MotioncError(f"C compilation of {what} failed: {(p.stderr.strip().splitlines() or ['?'])[0]}")


def build_folder(final: Path, lib: Path, make) -> None:
    """Run `make(tmp)` in a fresh temporary folder beside `final`, then rename it into place
    (atomic). If another process got there first, its build is kept and ours discarded."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    try:
        make(tmp)
        try:
            os.rename(tmp, final)
        except OSError:
            if not lib.is_file():
                raise
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def build_helper(name: str) -> Path:
    """A small robot-independent C helper of runtime/ (e.g. motionc_parse), built once and cached."""
    src = RUNTIME_DIR / f"{name}.c"
    cc = compiler()
    key = hashlib.sha256(src.read_bytes() + compiler_id(cc).encode() + b"-O2 -fPIC -shared").hexdigest()[:24]
    final = cache_dir("helpers") / f"{name}-{key}"
    lib = final / f"lib{name}.so"
    if lib.is_file():
        return lib
    build_folder(final, lib, lambda tmp: run_compiler(
        [cc, "-O2", "-fPIC", "-shared", "-o", str(tmp / lib.name), str(src)], name))
    return lib

