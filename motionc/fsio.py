"""Output safety: every file or folder motionc writes goes through here (docs/robustness.md).

- `check_target(path, inputs, force)`: refuse to write over anything that is not a regular file (a
  device such as /dev/null, a folder, a FIFO) and over any input of the command (same resolved path
  or same inode), and over an existing file without `force`.
- `atomic_file(path, ...)`: a context manager yielding a temporary path beside the target; on success
  the file is fsynced and committed: without `force` by `os.link(tmp, dst)`, which fails if `dst`
  appeared meanwhile (a concurrent writer: the loser gets a MotioncError, exit 2), with `force` by
  `os.replace` (atomic). The target is either the previous file or the complete new one.
- `atomic_folder(path, ...)`: the same for a folder built in a temporary folder and renamed at the end.
- Temporary names carry the writer's pid (`.NAME.PID-RANDOM.motionc-tmp`): a later run removes the ones
  whose process is gone (`clean_stale`), e.g. after SIGKILL.
- Signals: `install_signal_handlers()` (the CLI) turns SIGTERM into `Terminated` and SIGINT into
  KeyboardInterrupt, so every `except BaseException` cleanup runs; a signal is also remembered, so a
  commit after an exception that some library swallowed still refuses (`check_signal`);
  `deferred_signals()` holds them while such a library runs (h5py building the file image).
  Exit codes (cliexit.py): 130 after SIGINT, 143 after SIGTERM, 129 after SIGHUP (handled as SIGTERM).

- `ReservedFile`: a file object whose disk space is reserved up front, for libraries that crash on a
  failed write (HDF5): the trajectory writer streams into it.

Over 400 lines: the checks, the commits and the cleanup share the temporary-name and signal state;
split, each part would need the others' internals.

Test-only hook: `MOTIONC_TEST_PAUSE_IN_WRITE=SECONDS` makes `pause_point("write", tmp)` print one line
`motionc: test pause in write: TMP` to stderr and sleep (the trajectory writer calls it with the HDF5
file half written), so a test can send a real signal to a process that is inside the write.
"""

from __future__ import annotations

import errno
import io
import os
import re
import secrets
import shutil
import signal
import stat
import sys
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from motionc.errors import MotioncError

TMP_SUFFIX = ".motionc-tmp"
_TMP_RE = re.compile(r"^\.(.+)\.(\d+)-[0-9a-f]{8}(\.[a-z]+)?" + re.escape(TMP_SUFFIX) + "$")
EXIT_SIGINT = 130  # 128 + SIGINT
EXIT_SIGTERM = 143  # 128 + SIGTERM

_live: set[Path] = set()  # temporary files and folders of this process, not yet committed or removed
_signal: list[int] = []  # signals received
_armed: list[bool] = [False]  # a command runs: signals raise (before that, they end the process at once)
_deferred: list[int] = [0]  # inside `deferred_signals()`: a signal is only remembered


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived (a BaseException, as KeyboardInterrupt is: `except Exception` does not
    catch it)."""


SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)  # SIGHUP: the terminal went away; as SIGTERM


def _raise(signum: int):
    raise KeyboardInterrupt if signum == signal.SIGINT else Terminated


def _handler(signum, frame):
    _signal.append(signum)
    if not _armed[0]:  # still starting up (imports): nothing written yet, end quietly
        cleanup_all()
        os._exit(128 + signum)
    if not _deferred[0]:
        _raise(signum)


def install_signal_handlers(armed: bool = True) -> None:
    """SIGINT -> KeyboardInterrupt, SIGTERM and SIGHUP -> Terminated (main thread only). Unarmed
    (while the command line starts up) a signal ends the process at once with 128 + its number."""
    _armed[0] = armed
    for s in SIGNALS:
        signal.signal(s, _handler)


def check_signal() -> None:
    """Raise if a signal arrived, even if its exception was swallowed on the way (e.g. in a `__del__`)."""
    if _signal:
        _raise(_signal[-1])


@contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT/SIGTERM while a library that may swallow the exception runs (h5py raises from
    `__dealloc__` and prints "Exception ignored"); raise on leaving if one arrived."""
    _deferred[0] += 1
    try:
        yield
    finally:
        _deferred[0] -= 1
    if not _deferred[0]:
        check_signal()


def exit_code(exc: BaseException) -> int:
    """128 + the signal's number: 130 SIGINT, 143 SIGTERM, 129 SIGHUP."""
    if _signal:
        return 128 + _signal[-1]
    return EXIT_SIGTERM if isinstance(exc, Terminated) else EXIT_SIGINT


# -- temporary names and their cleanup

def tmp_path(target: Path, tag: str = "") -> Path:
    """A fresh temporary name beside `target` carrying this process's pid; registered for cleanup."""
    name = target.name[:200]  # the file system's 255-byte bound holds for the temporary name too
    p = target.parent / f".{name}.{os.getpid()}-{secrets.token_hex(4)}{'.' + tag if tag else ''}{TMP_SUFFIX}"
    _live.add(p)
    return p


def _remove(p: Path) -> None:
    try:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    except OSError:
        pass


def discard(p: Path) -> None:
    """Remove a temporary file or folder of ours and forget it."""
    _remove(p)
    _live.discard(p)


def cleanup_all() -> None:
    """Remove every temporary file and folder this process still has (on an interrupt, at exit): the
    ones it made (their names carry its pid), not those a forked child inherited from its parent."""
    for p in list(_live):
        m = _TMP_RE.match(p.name)
        if m is None or int(m.group(2)) == os.getpid():
            discard(p)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(folder: Path) -> list[Path]:
    """Remove temporary files and folders in `folder` left by motionc processes that are gone."""
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        m = _TMP_RE.match(e.name)
        if m and not _alive(int(m.group(2))):
            target = Path(folder) / m.group(1)
            if m.group(3) == ".old" and not os.path.lexists(target):  # killed while swapping: put it back
                try:
                    os.rename(e.path, target)
                    continue
                except OSError:
                    pass
            _remove(Path(e.path))
            removed.append(Path(e.path))
    return removed


def pause_requested(where: str) -> bool:
    """Test-only: whether `pause_point(where, ...)` would pause (what prepares for it is skipped otherwise)."""
    return bool(os.environ.get(f"MOTIONC_TEST_PAUSE_IN_{where.upper()}"))


def pause_point(where: str, tmp: Path, held: bool = False) -> None:
    """Test-only: `MOTIONC_TEST_PAUSE_IN_WRITE=SECONDS` pauses here (see the module docstring).
    `held`: the pause stands for a library call, signals wait for its end (0.2 s after the first; a
    line says it ended, and whether with a signal held); else a signal ends it."""
    s = os.environ.get(f"MOTIONC_TEST_PAUSE_IN_{where.upper()}")
    if not s:
        return
    sys.stderr.write(f"motionc: test pause in {where}: {tmp}\n")
    sys.stderr.flush()
    end = time.monotonic() + float(s)
    while time.monotonic() < end:
        time.sleep(0.02)
        if not held:
            check_signal()  # a signal held meanwhile (`deferred_signals`) ends the pause
        elif _signal:  # the call it stands for returns 0.2 s after the signal: no race with the test's timing
            end = min(end, time.monotonic() + 0.2)
    if held:
        sys.stderr.write(f"motionc: test pause in {where} ended{' with a signal held' if _signal else ''}\n")
        sys.stderr.flush()


# -- checks of a target path

def _same(a: os.stat_result, b: os.stat_result) -> bool:
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _stat(p: Path) -> os.stat_result | None:
    try:
        return os.stat(p)
    except OSError:
        return None


def _input_list(inputs: Iterable) -> list[tuple[Path, os.stat_result | None]]:
    out = []
    for p in inputs:
        if p is None:
            continue
        p = Path(p)
        out.append((Path(os.path.realpath(p)), _stat(p)))
    return out


def _is_input(dst: Path, st: os.stat_result | None, inputs) -> Path | None:
    for p, s in _input_list(inputs):
        if p == dst or (st is not None and s is not None and _same(st, s)):
            return p
    return None


def _resolve(path: str | Path, parent: str) -> tuple[Path, Path, os.stat_result | None]:
    """(`path`, its real path, that path's stat or None); MotioncError naming the folder it goes in
    (called `parent` in the message) when that folder is missing or not a folder."""
    path = Path(path)
    dst = Path(os.path.realpath(path))
    if not dst.parent.is_dir():
        missing = "is not a folder" if os.path.lexists(dst.parent) else "does not exist"
        raise MotioncError(f"{parent} {missing}", path.parent)
    return path, dst, _stat(dst)


def check_target(path: str | Path, inputs: Iterable = (), force: bool = False, what: str = "output") -> Path:
    """The real path to write `path` at, after the checks of the module docstring. Symbolic links
    are followed: the file they point to is the one replaced."""
    path, dst, st = _resolve(path, f"{what} folder")
    if st is not None and not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file (a device, FIFO or socket)"
        raise MotioncError(f"{what} exists and is {kind}; not writing over it", path)
    src = _is_input(dst, st, inputs)
    if src is not None:
        raise MotioncError(f"{what} is an input of this command ({src}); not writing over it", path)
    if st is not None and not force:
        raise MotioncError(f"{what} exists (use --force to overwrite)", path)
    return dst


MAX_INPUT_BYTES = {".bvh": 4 * 2**30, ".c3d": 4 * 2**30, ".toml": 16 * 2**20}  # by suffix; others: no bound


def check_input(path: str | Path, what: str = "input") -> Path:
    """Refuse an input that exists but is not a regular file (a device such as /dev/zero, a FIFO: reading
    it would never end) or is larger than MAX_INPUT_BYTES for its kind. A missing file is left to the
    reader, which names it."""
    path = Path(path)
    st = _stat(path)
    if st is None or stat.S_ISDIR(st.st_mode):
        return path
    if not stat.S_ISREG(st.st_mode):
        raise MotioncError(f"{what} is not a regular file (a device, FIFO or socket)", path)
    bound = MAX_INPUT_BYTES.get(path.suffix.lower())
    if bound is not None and st.st_size > bound:
        raise MotioncError(f"{what} is {st.st_size / 2**20:.0f} MiB, more than the bound of {bound / 2**20:.0f} MiB "
                           f"for a {path.suffix} file", path)
    return path


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def commit_file(tmp: Path, dst: Path, shown: Path, force: bool, inputs: Iterable = (), what: str = "output") -> None:
    """Move the finished temporary file `tmp` to `dst` (see the module docstring)."""
    check_signal()
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    if force:
        check_target(dst, inputs, force=True, what=what)  # again: it may have changed while we worked
        os.replace(tmp, dst)
    else:
        try:
            os.link(tmp, dst)
        except FileExistsError:
            raise MotioncError(f"{what} was created by another process meanwhile; not overwriting it "
                               "(use --force to overwrite)", shown) from None
        except OSError:  # a file system without hard links: O_EXCL creation, then a rename over it
            fd = os.open(dst, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            os.close(fd)
            os.replace(tmp, dst)
    discard(tmp)
    _fsync_dir(dst.parent)


@contextmanager
def atomic_file(path: str | Path, force: bool = False, inputs: Iterable = (), what: str = "output") -> Iterator[Path]:
    """Yield a temporary path beside `path`; write it; on normal exit it becomes `path` atomically."""
    shown = Path(path)
    inputs = list(inputs)
    dst = check_target(shown, inputs, force, what)
    clean_stale(dst.parent)
    tmp = tmp_path(dst)
    try:
        yield tmp
        commit_file(tmp, dst, shown, force, inputs, what)
    except OSError as exc:  # disk full, file too large, no permission: one line, the old file intact
        raise MotioncError(f"could not write the {what}: {_oserror(exc)}", shown) from None
    finally:
        discard(tmp)


def _oserror(exc: OSError) -> str:
    if exc.strerror:
        return exc.strerror
    return (str(exc).splitlines() or [type(exc).__name__])[0][:200]


class ReservedFile(io.RawIOBase):
    """A writable, seekable file object over `fd` whose disk space is reserved up front
    (`posix_fallocate` of `reserve` bytes): a full disk or a file size limit is an OSError here,
    before anything is written, not a failed write inside a library that crashes on one (HDF5
    segfaults when its writes fail). Should a write still fail (past the reservation), the error is
    recorded and the write reported done: `check()` raises it from Python code and the caller
    discards the file. The logical length is what was written; `finish()` truncates to it."""

    def __init__(self, fd: int, reserve: int):
        super().__init__()
        self.fd, self.pos, self.size, self.error = fd, 0, 0, None
        try:
            if reserve > 0:
                os.posix_fallocate(fd, 0, int(reserve))
        except AttributeError:  # no posix_fallocate (macOS): no reservation, failures still recorded
            pass
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                raise

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        self.pos = offset if whence == 0 else self.pos + offset if whence == 1 else self.size + offset
        return self.pos

    def tell(self) -> int:
        return self.pos

    def readinto(self, b) -> int:
        n = max(0, min(len(b), self.size - self.pos))
        data = os.pread(self.fd, n, self.pos) if n else b""
        b[:len(data)] = data
        self.pos += len(data)
        return len(data)

    def write(self, b) -> int:
        n = len(memoryview(b))
        if self.error is None:
            try:
                done = 0
                while done < n:
                    done += os.pwrite(self.fd, memoryview(b)[done:], self.pos + done)
            except OSError as exc:
                self.error = exc
        self.pos += n
        self.size = max(self.size, self.pos)
        return n

    def truncate(self, size: int | None = None) -> int:
        self.size = self.pos if size is None else int(size)
        return self.size

    def flush(self) -> None:
        pass

    def check(self) -> None:
        """Raise the first failed write's OSError, if any."""
        if self.error is not None:
            raise self.error

    def finish(self) -> None:
        """Raise a failed write's error, else cut the file to the length written."""
        self.check()
        os.ftruncate(self.fd, self.size)


def write_bytes(path: str | Path, data: bytes, force: bool = False, inputs: Iterable = (),
                what: str = "output") -> Path:
    """`data` into `path` atomically (the checks and commit of `atomic_file`)."""
    with atomic_file(path, force, inputs, what) as tmp:
        with open(tmp, "xb") as f:
            f.write(data)
    return Path(path)


# -- folders

def check_folder(path: str | Path, inputs: Iterable = (), what: str = "output folder") -> Path:
    """The real path of a folder to (re)create: not a file or device, and holding no input."""
    path, dst, st = _resolve(path, f"{what}'s parent folder")
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise MotioncError(f"{what} exists and is not a folder; not writing over it", path)
    for p, _ in _input_list(inputs):
        if p == dst or dst in p.parents:
            raise MotioncError(f"{what} holds an input of this command ({p}); not writing over it", path)
    if dst == Path(os.path.realpath(".")) or dst in Path(os.path.realpath(".")).parents:
        raise MotioncError(f"{what} is the current folder or one above it; not replacing it", path)
    return dst


def only_files(*names: str):
    """A `replace_ok` predicate: the folder holds nothing but files of these names."""
    return lambda folder: all(p.name in names for p in Path(folder).iterdir())


def check_replaceable(path: str | Path, replace_ok=None, inputs: Iterable = (), what: str = "output folder",
                      hint: str = "") -> Path:
    """`check_folder`, and an existing non-empty folder only if `replace_ok(folder)` says so."""
    dst = check_folder(path, inputs, what)
    if dst.is_dir() and any(dst.iterdir()) and not (replace_ok and replace_ok(dst)):
        raise MotioncError(f"{what} exists and is not empty{hint}; not replacing it", path)
    return dst


@contextmanager
def atomic_folder(path: str | Path, replace_ok=None, inputs: Iterable = (),
                  what: str = "output folder") -> Iterator[Path]:
    """Yield a temporary folder beside `path`; fill it; on normal exit it becomes `path`.

    An existing empty folder is replaced; a non-empty one only if `replace_ok(folder)` says so (it
    is then moved aside, the new one renamed in, the old one removed). Otherwise MotioncError."""
    shown = Path(path)
    inputs = list(inputs)
    dst = check_replaceable(shown, replace_ok, inputs, what)

    def may_replace() -> bool:
        return not dst.exists() or not any(dst.iterdir()) or bool(replace_ok and replace_ok(dst))

    clean_stale(dst.parent)
    tmp = tmp_path(dst)
    tmp.mkdir()
    old = None
    try:
        yield tmp
        check_signal()
        if not may_replace():
            raise MotioncError(f"{what} was filled by another process meanwhile; not replacing it", shown)
        if dst.exists() and any(dst.iterdir()):
            old = tmp_path(dst, "old")
            os.rename(dst, old)
        try:
            os.rename(tmp, dst)  # replaces an empty folder; fails on a non-empty one
        except OSError as exc:
            if old is not None:
                os.rename(old, dst)
                old = None
            raise MotioncError(f"{what} could not be put in place ({exc.strerror}); not replacing it",
                               shown) from None
        _live.discard(tmp)
        _fsync_dir(dst.parent)
    except OSError as exc:
        raise MotioncError(f"could not write the {what}: {_oserror(exc)}", shown) from None
    finally:
        discard(tmp)
        if old is not None:
            if not os.path.lexists(dst):  # interrupted between the two renames: the old folder goes back
                try:
                    os.rename(old, dst)
                except OSError:
                    pass
            discard(old)
