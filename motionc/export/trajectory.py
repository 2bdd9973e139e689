"""The trajectory file (HDF5). Schema: docs/trajectory-format.md. Written atomically.

`write_trajectory(path, data)` writes to a temporary file beside `path`, fsyncs it and renames it over
`path`, so a reader never sees a partial file under the final name.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from motionc.errors import MotioncError

FORMAT = "motionc.trajectory"
FORMAT_VERSION = 1
_STR = h5py.string_dtype("utf-8")


@dataclass
class Trajectory:
    """In-memory image of a trajectory file: root attributes and datasets by HDF5 path."""

    attrs: dict = field(default_factory=dict)
    datasets: dict[str, np.ndarray] = field(default_factory=dict)
    summary: dict = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.datasets[key.lstrip("/")]


def _attr(v):
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v)
    if v is None:
        return ""
    return v


def write_trajectory(path: str | Path, traj: Trajectory) -> Path:
    """Write atomically (temporary file, fsync, rename). Returns the final path."""
    path = Path(path)
    if path.exists() and path.is_dir():
        raise MotioncError("output is a directory", path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise MotioncError("output folder does not exist", parent)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w", track_order=True) as f:
            for k, v in traj.attrs.items():
                f.attrs[k] = _attr(v)
            for name, arr in traj.datasets.items():
                arr = np.asarray(arr)
                if arr.dtype.kind in "UO":
                    f.create_dataset(name, data=np.asarray(arr, dtype=object), dtype=_STR)
                else:
                    f.create_dataset(name, data=arr)
            g = f.create_group("summary")
            for k, v in traj.summary.items():
                g.attrs[k] = _attr(v)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        dfd = os.open(parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_trajectory(path: str | Path) -> Trajectory:
    """Read a whole trajectory file. Raises MotioncError if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise MotioncError("file not found", path)
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise MotioncError(f"not a {FORMAT} file", path)
            attrs = {k: _decode(v) for k, v in f.attrs.items()}
            data: dict[str, np.ndarray] = {}

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset):
                    v = obj[()]
                    if obj.dtype.kind == "O" or h5py.check_string_dtype(obj.dtype):
                        v = np.array([x.decode() if isinstance(x, bytes) else x for x in np.atleast_1d(v)])
                    data[name] = v

            f.visititems(visit)
            summary = {k: _decode(v) for k, v in f["summary"].attrs.items()} if "summary" in f else {}
    except OSError as exc:
        raise MotioncError(f"not a readable HDF5 file ({exc})", path) from None
    return Trajectory(attrs=attrs, datasets=data, summary=summary)


def _decode(v):
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, str) and v[:1] in "[{":
        try:
            return json.loads(v)
        except ValueError:
            return v
    return v
