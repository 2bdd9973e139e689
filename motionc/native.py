"""Native helpers: the system C compiler, atomic build folders, and small robot-independent C helpers
(`runtime/motionc_parse.c`, `motionc_fk.c`) built once and cached. Imports no solver stack.

A cache entry is a folder holding a library and build.json, which records the library's sha256 and
size; `usable_entry` checks both before anything loads the library, and a damaged entry (truncated,
emptied, changed, removed, or partial) is removed and rebuilt with one line on stderr."""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import shutil
import subprocess
import sys
from importlib.resources import files
from pathlib import Path

from motionc import fsio
from motionc.cache import atomic_write_bytes, cache_dir
from motionc.errors import MotioncError

RUNTIME_DIR = Path(str(files("motionc").joinpath("runtime")))  # package data


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise MotioncError("no C compiler found (install gcc, or set CC); or use --backend interpreted")
    return cc


@functools.lru_cache(maxsize=8)
def compiler_id(cc: str) -> str:
    """The first line of `cc --version` (cache-key material). Remembered in the user cache per compiler
    binary (`compilers/`, keyed by its resolved path, size, mtime and inode: an upgrade or another
    compiler is a new key), so a warm run starts no process for it; a compiler that is not an ELF
    binary (a wrapper script, whose target could change unseen) is asked every time."""
    tag = None
    try:
        exe = Path(shutil.which(cc) or cc).resolve()
        with open(exe, "rb") as f:
            if f.read(4) == b"\x7fELF":
                st = exe.stat()
                tag = hashlib.sha256(f"{exe}|{st.st_size}|{st.st_mtime_ns}|{st.st_ino}".encode()).hexdigest()[:24]
        entry = cache_dir("compilers") / f"{tag}.txt" if tag else None
        if entry is not None and entry.is_file() and (got := entry.read_text()).strip():
            return got  # exactly the line it stored: the same key material
    except (OSError, MotioncError):
        entry = None
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout.splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        return cc
    if entry is not None and out.strip():
        try:
            atomic_write_bytes(entry, out.encode())
        except OSError:
            pass  # a read-only cache: asked again next time
    return out


def run_compiler(cmd: list[str], what: str) -> None:
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise MotioncError(f"C compilation of {what} failed: {(p.stderr.strip().splitlines() or ['?'])[0]}")


MANIFEST = "build.json"  # in every cache entry: what was built, and the library's sha256 and size


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def entry_damage(final: Path, lib: Path) -> str | None:
    """Why the cache entry `final` (a folder holding `lib` and build.json) cannot be trusted, or None
    if it is whole: the library's size and sha256 are checked against build.json before anything
    loads it. An absent entry is not damaged: returns None (check `final.exists()`)."""
    if not os.path.lexists(final):
        return None
    if not final.is_dir():
        return "not a folder"
    try:
        rec = json.loads((final / MANIFEST).read_text())
        sha, size = rec["sha256"], int(rec["size"])
    except FileNotFoundError:
        return f"partial entry: no {MANIFEST}"
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"{MANIFEST} unreadable ({type(exc).__name__})"
    try:
        st = lib.stat()
    except OSError:
        return f"{lib.name} removed"
    if not lib.is_file():
        return f"{lib.name} is not a file"
    if st.st_size == 0:
        return f"{lib.name} emptied"
    if st.st_size != size:
        return f"{lib.name} is {st.st_size} bytes, {size} when built (truncated or changed)"
    try:
        got = file_sha256(lib)
    except OSError as exc:
        return f"{lib.name} unreadable ({exc.strerror})"
    if got != sha:
        return f"{lib.name} changed: sha256 {got[:12]}, {sha[:12]} when built"
    return None


def usable_entry(final: Path, lib: Path) -> tuple[bool, str | None]:
    """(True, None) if the entry is whole; else (False, why) after moving a damaged entry out of the
    way (why = None if there was no entry)."""
    why = entry_damage(final, lib)
    if why is None:
        return final.is_dir(), None
    remove_entry(final)
    return False, why


def remove_entry(final: Path) -> None:
    """Move a cache entry aside (atomic: a concurrent reader sees it whole or not at all), then delete it."""
    aside = fsio.tmp_path(final, "damaged")
    try:
        os.rename(final, aside)
    except FileNotFoundError:  # another process moved it first
        fsio.discard(aside)
        return
    fsio.discard(aside)


def report_rebuilt(final: Path, why: str) -> None:
    sys.stderr.write(f"motionc: cache entry {final} was damaged ({why}); rebuilt\n")
    sys.stderr.flush()


@contextlib.contextmanager
def build_lock(final: Path):
    """Hold an exclusive lock (`flock`) for building the entry `final`: concurrent builders of one entry
    wait for the first instead of each building it. The lock file lives in a `locks` folder beside the
    entry's folder; the kernel releases it when its holder exits, killed or not. Without `fcntl` (not
    POSIX) or when the lock file cannot be made there is no lock, and the atomic rename alone keeps the
    cache whole."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    locks = final.parent.parent / "locks"
    try:
        locks.mkdir(exist_ok=True)
        f = open(locks / f"{final.parent.name}-{final.name}.lock", "a")  # closed by the with below
    except OSError:  # no lock to be had: build anyway (the rename keeps the entry whole)
        yield
        return
    with f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def build_folder(final: Path, lib: Path, make) -> bool:
    """Run `make(tmp)` in a fresh temporary folder beside `final`, record the library's sha256 and
    size in build.json, then rename the folder into place (atomic). Builders of one entry take turns
    (`build_lock`): one that finds the entry whole once it holds the lock builds nothing and returns
    False (True: it built the entry). Should a builder without the lock still race us, its whole entry
    is kept and ours discarded. The temporary folder is removed on any exception, SIGINT and SIGTERM
    included (`motionc.fsio`), and one left by a killed process is removed by the next build."""
    with build_lock(final):
        if final.is_dir() and entry_damage(final, lib) is None:
            return False  # another process built it while we waited
        fsio.clean_stale(final.parent)
        tmp = fsio.tmp_path(final)
        try:
            tmp.mkdir()
            make(tmp)
            built = tmp / lib.name
            m = tmp / MANIFEST
            rec = json.loads(m.read_text()) if m.is_file() else {}
            rec.update({"library": lib.name, "sha256": file_sha256(built), "size": built.stat().st_size})
            m.write_text(json.dumps(rec, indent=1))
            fsio.check_signal()
            for _ in range(2):
                try:
                    os.rename(tmp, final)
                    break
                except OSError:
                    if entry_damage(final, lib) is None and final.is_dir():
                        break  # a concurrent build won: keep it
                    remove_entry(final)
            else:
                raise MotioncError("could not put the build into the cache", final)
        finally:
            fsio.discard(tmp)
    return True


HELPER_OPT = "-O3"  # the runtime/ helpers' optimisation level (part of their cache key)


def build_helper(name: str) -> Path:
    """A small robot-independent C helper of runtime/ (e.g. motionc_parse), built once and cached."""
    src = RUNTIME_DIR / f"{name}.c"
    cc = compiler()
    # -O3 reorders no floating-point arithmetic (no fast-math; contraction as at -O2): -O2's results bit for
    # bit, the RNEA ~19 % faster (docs/benchmarks.md); v2: entries carry build.json with the library's sha256
    flags = f"{HELPER_OPT} -fPIC -shared|entry-v2".encode()
    key = hashlib.sha256(src.read_bytes() + compiler_id(cc).encode() + flags).hexdigest()[:24]
    final = cache_dir("helpers") / f"{name}-{key}"
    lib = final / f"lib{name}.so"
    ok, why = usable_entry(final, lib)
    if ok:
        return lib
    build_folder(final, lib, lambda tmp: run_compiler(
        [cc, HELPER_OPT, "-fPIC", "-shared", "-o", str(tmp / lib.name), str(src)], name))
    if why:
        report_rebuilt(final, why)
    return lib

