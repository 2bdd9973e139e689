"""The user cache directory (XDG) and atomic writes into it."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir(*parts: str) -> Path:
    """`$MOTIONC_CACHE` or `$XDG_CACHE_HOME/motionc` or `~/.cache/motionc`, created on demand."""
    base = os.environ.get("MOTIONC_CACHE")
    if base:
        root = Path(base)
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "motionc"
    d = root.joinpath(*parts)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        from motionc.errors import MotioncError

        raise MotioncError(f"cannot create the cache folder ({exc.strerror or exc}); set MOTIONC_CACHE to a "
                           "writable folder", d) from None
    return d


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file beside `path` (named as `motionc.fsio` names them, so a stale one is
    recognised), fsync, then rename over it."""
    from motionc import fsio

    fsio.clean_stale(path.parent)
    tmp = fsio.tmp_path(path)
    try:
        with open(tmp, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        fsio.discard(tmp)
