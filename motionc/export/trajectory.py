"""The trajectory file (HDF5). Schema: docs/trajectory-format.md. Written atomically.

`write_trajectory(path, data)` writes HDF5 straight into a temporary file beside `path` (long datasets
as `Stream`s, computed and written chunk by chunk: memory stays bounded), fsyncs it and links or
renames it to `path` (`motionc.fsio`), so a reader never sees a partial file under the final name.
Since format_version 2, /qd /qdd /tau /operator/* are stored as float32 (`FLOAT32`), the rest float64.
`read_trajectory` decodes a file (float64 arrays whatever it stores); `check_trajectory` is the entry
check of `validate` and `inspect` (format, version, datasets, shapes, finiteness, time, model hash).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from motionc import fsio
from motionc.errors import MotioncError
from motionc.native import file_sha256

FORMAT = "motionc.trajectory"
FORMAT_VERSION = 2  # 2: /qd /qdd /tau /operator/* stored as float32 (1: all float64; still read)
# Datasets (names, or group prefixes ending in "/") stored as float32: relative rounding error <= 2**-24
# = 6e-8 (under 3e-6 N m on a 50 N m force): far below any actuator's resolution (docs/trajectory-format.md)
FLOAT32 = ("qd", "qdd", "tau", "operator/")
UNFILTERED = ("qd", "qdd", "tau")  # contiguous, raw: lzf saves 4-14 % of these float32 samples at ~10x the write time
MAX_READ_BYTES = 4 * 2**30  # a file declaring more data than this is refused before reading
_STR = h5py.string_dtype("utf-8")


class Stream:
    """Datasets produced together in row chunks (the smoothed samples: /time, /q, /qd, /qdd, /tau), so
    a long trajectory is never held whole: `rows(a, b)` returns {name: rows a..b-1} for every column.
    `columns`: name -> (shape of one row, dtype); `length`: rows of each."""

    def __init__(self, length: int, columns: dict[str, tuple[tuple, np.dtype]], rows, chunk: int = 1 << 15):
        self.length, self.columns, self.rows, self.chunk = int(length), dict(columns), rows, int(chunk)

    def blocks(self):
        """(a, b, {name: rows a..b-1}) over the whole length, in order."""
        for a in range(0, self.length, self.chunk):
            b = min(self.length, a + self.chunk)
            yield a, b, self.rows(a, b)


class Column:
    """One dataset of a `Stream`: shape and dtype known, rows computed when written (or, for callers
    that want the array, by `np.asarray(column)`)."""

    def __init__(self, stream: Stream, name: str):
        self.stream, self.name = stream, name
        row, self.dtype = stream.columns[name]
        self.dtype = np.dtype(self.dtype)
        self.shape = (stream.length,) + tuple(row)

    def __array__(self, dtype=None, copy=None):
        out = np.empty(self.shape, dtype=self.dtype)
        for a, b, d in self.stream.blocks():
            out[a:b] = d[self.name]
        return out if dtype is None else out.astype(dtype)

    def __len__(self) -> int:
        return self.shape[0]


@dataclass
class Trajectory:
    """Image of a trajectory file: root attributes and datasets by HDF5 path (numpy arrays, or
    `Column`s of a `Stream` written chunk by chunk)."""

    attrs: dict = field(default_factory=dict)
    datasets: dict[str, np.ndarray | Column] = field(default_factory=dict)
    summary: dict = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        v = self.datasets[key.lstrip("/")]
        return np.asarray(v) if isinstance(v, Column) else v


def _attr(v):
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v)
    if v is None:
        return ""
    return v


def stored_dtype(name: str, dtype) -> np.dtype:
    """The dtype dataset `name` is stored with: float32 for a float dataset named in `FLOAT32`."""
    dtype = np.dtype(dtype)
    f32 = dtype.kind == "f" and dtype.itemsize > 4 and any(name == k or (k.endswith("/") and name.startswith(k))
                                                           for k in FLOAT32)
    return np.dtype(np.float32) if f32 else dtype


# Per-frame and per-sample datasets are chunked and compressed losslessly (byte shuffle + a filter
# h5py always ships; docs/trajectory-format.md has the size/speed measurements); small ones, and the
# float32 per-sample ones (`UNFILTERED`), are stored contiguous as they are.
COMPRESSION = os.environ.get("MOTIONC_H5_COMPRESSION", "lzf")  # lzf | gzip | none
GZIP_LEVEL = 1
CHUNK_BYTES = 1 << 18  # ~256 kB of rows per chunk
MIN_COMPRESSED = CHUNK_BYTES  # bytes: a dataset smaller than one chunk is stored as it is (contiguous)


def _storage(shape: tuple, dtype: np.dtype, name: str = "") -> dict:
    """create_dataset keyword arguments for a numeric dataset `name` of `shape`: chunked rows with
    shuffle + compression, or {} (contiguous, unfiltered) for a small, non-numeric or `UNFILTERED` one.
    No trial compression decides it: the filter stores a chunk it cannot shrink as it is, and every
    dataset compressed here shrinks on real clips (docs/trajectory-format.md, "Storage and size")."""
    dtype = np.dtype(dtype)
    row = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
    if (COMPRESSION == "none" or len(shape) == 0 or shape[0] * row < MIN_COMPRESSED or dtype.kind not in "fiub"
            or name in UNFILTERED):
        return {}
    row8 = int(np.prod(shape[1:], dtype=np.int64)) * max(8, dtype.itemsize)  # float32 rows chunked as float64's
    rows = max(1, min(shape[0], CHUNK_BYTES // max(1, row8)))
    opts = {"chunks": (rows,) + tuple(shape[1:]), "shuffle": dtype.itemsize > 1, "compression": COMPRESSION}
    if COMPRESSION == "gzip":
        opts["compression_opts"] = GZIP_LEVEL
    return opts


STREAM_ROWS = 1 << 15  # rows of a `Stream` computed and written at a time (rounded to whole chunks)


def write_trajectory(path: str | Path, traj: Trajectory, force: bool = True, inputs: Iterable = ()) -> Path:
    """Write atomically: HDF5 straight into a temporary file beside `path` (`Stream` columns chunk by
    chunk, so memory stays bounded), fsync, link or rename (`motionc.fsio`).

    Refuses a target that is not a regular file or is one of `inputs`; with `force=False` also an
    existing file, including one a concurrent writer created meanwhile. A failed write (a full disk)
    is one clean error and leaves the previous file. Signals are held while h5py runs (it may swallow
    a KeyboardInterrupt) and raised between its calls. Returns `path`."""
    path = Path(path)
    with fsio.atomic_file(path, force=force, inputs=inputs) as tmp:
        fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        try:
            fo = fsio.ReservedFile(fd, _size_bound(traj))  # a full disk fails here, before HDF5 writes
            # held for the file's life: h5py writes via `fo` when its objects are freed (a raise there: SIGSEGV)
            with fsio.deferred_signals():
                f = h5py.File(fo, "w", track_order=True)
                try:
                    _fill(f, traj, tmp, fo)
                except BaseException:
                    try:
                        f.close()
                    except Exception:  # noqa: BLE001 - the first error is the one reported
                        pass
                    raise
                f.close()
            fo.finish()
        finally:
            os.close(fd)
    return path


def _size_bound(traj: Trajectory) -> int:
    """Bytes the file cannot exceed: every dataset stored raw (a filter that does not shrink a chunk
    leaves it raw), strings and attributes, plus HDF5's own structures (object headers, chunk indexes)."""
    n = 0
    for v in traj.datasets.values():
        if isinstance(v, Column):
            n += int(np.prod(v.shape, dtype=np.int64)) * v.dtype.itemsize
        else:
            v = np.asarray(v)
            n += sum(len(str(x).encode()) + 32 for x in v.ravel()) if v.dtype.kind in "UO" else v.nbytes
    n += sum(len(str(_attr(x)).encode()) + 256 for x in (*traj.attrs.values(), *traj.summary.values()))
    return int(n * 1.02) + (1 << 20) + 4096 * len(traj.datasets)


def _fill(f: h5py.File, traj: Trajectory, tmp: Path, fo: fsio.ReservedFile) -> None:
    """Attributes, datasets (arrays whole, `Column`s created empty), then every `Stream` in blocks
    (a failed write of `fo` is raised between blocks, from Python code)."""
    streams: dict[int, tuple[Stream, dict]] = {}  # id -> (stream, its first block)
    dsets: dict[str, h5py.Dataset] = {}
    with fsio.deferred_signals():
        for k, v in traj.attrs.items():
            f.attrs[k] = _attr(v)
    for i, (name, arr) in enumerate(traj.datasets.items()):
        with fsio.deferred_signals():
            if isinstance(arr, Column):
                st = arr.stream
                if id(st) not in streams:
                    streams[id(st)] = (st, st.rows(0, min(st.length, STREAM_ROWS)))
                dt = stored_dtype(name, arr.dtype)
                dsets[name] = f.create_dataset(name, shape=arr.shape, dtype=dt, **_storage(arr.shape, dt, name))
            else:
                arr = np.asarray(arr)
                if arr.dtype.kind in "UO":
                    f.create_dataset(name, data=np.asarray(arr, dtype=object), dtype=_STR)
                else:
                    arr = arr.astype(stored_dtype(name, arr.dtype), copy=False)  # numpy rounds to nearest
                    f.create_dataset(name, data=arr, **_storage(arr.shape, arr.dtype, name))
            if i == len(traj.datasets) // 2:
                fsio.pause_point("image", tmp, held=True)  # test-only (MOTIONC_TEST_PAUSE_IN_IMAGE), signals held
        fsio.check_signal()
    with fsio.deferred_signals():
        g = f.create_group("summary")
        for k, v in traj.summary.items():
            g.attrs[k] = _attr(v)
    paused = False
    for st, first in streams.values():
        cols = [(n, c.name) for n, c in traj.datasets.items() if isinstance(c, Column) and c.stream is st]
        rows = max([dsets[n].chunks[0] for n, _ in cols if dsets[n].chunks] or [1])
        step = max(rows, STREAM_ROWS // rows * rows)  # whole chunks per block: no chunk is written twice
        a = 0
        while a < st.length:
            b = min(st.length, a + step)
            n0 = len(first[cols[0][1]]) if first is not None else 0
            block = {c: first[c][a:b] for _, c in cols} if b <= n0 else st.rows(a, b)
            with fsio.deferred_signals():
                for n, c in cols:
                    dsets[n][a:b] = np.asarray(block[c], dtype=dsets[n].dtype)
            fo.check()
            fsio.check_signal()  # between blocks, from Python code: a held Ctrl-C ends the write here
            if b > n0:
                first = None
            a = b
            if not paused and a >= st.length // 2:
                paused = _pause_half_written(f, tmp)
    if not paused:
        _pause_half_written(f, tmp)


def _pause_half_written(f: h5py.File, tmp: Path) -> bool:
    if fsio.pause_requested("write"):  # test-only hook (MOTIONC_TEST_PAUSE_IN_WRITE), the file half written
        with fsio.deferred_signals():
            f.flush()
        fsio.pause_point("write", tmp)
    return True


def read_trajectory(path: str | Path) -> Trajectory:
    """Read a whole trajectory file. Raises MotioncError if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise MotioncError("not a regular file" if path.exists() else "file not found", path)
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise MotioncError(f"not a {FORMAT} file", path)
            attrs = {k: _decode(v) for k, v in f.attrs.items()}
            data: dict[str, np.ndarray] = {}

            total = [0]

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset):
                    total[0] += obj.size * (8 if obj.dtype.kind == "f" else obj.dtype.itemsize)  # as read
                    if total[0] > MAX_READ_BYTES:  # declared sizes, checked before anything is read
                        raise MotioncError(f"dataset /{name} of shape {obj.shape} takes the file's data over the "
                                           f"bound of {MAX_READ_BYTES / 2**30:g} GiB", path)
                    v = obj[()]
                    if obj.dtype.kind == "f" and obj.dtype.itemsize < 8:  # float32 storage: widened exactly
                        v = np.asarray(v, dtype=np.float64)
                    if obj.dtype.kind == "O" or h5py.check_string_dtype(obj.dtype):
                        v = np.array([x.decode() if isinstance(x, bytes) else x for x in np.atleast_1d(v)])
                    data[name] = v

            f.visititems(visit)
            summary = {k: _decode(v) for k, v in f["summary"].attrs.items()} if "summary" in f else {}
    except MotioncError:
        raise
    except OSError as exc:
        raise MotioncError(f"not a readable HDF5 file ({str(exc).splitlines()[0] if str(exc) else exc})",
                           path) from None
    except (KeyError, ValueError, TypeError, RuntimeError, UnicodeDecodeError) as exc:  # damaged inside
        raise MotioncError(f"damaged trajectory file ({type(exc).__name__}: {exc})", path) from None
    return Trajectory(attrs=attrs, datasets=data, summary=summary)


def _targets_shapes() -> dict[str, tuple]:
    out = {}
    for s in ("left", "right"):
        out[f"targets/{s}_wrist_pos"] = ("N", 3)
        out[f"targets/{s}_wrist_rot"] = ("N", 3, 3)
        out[f"targets/{s}_elbow_pos"] = ("N", 3)
    return out


# dataset -> shape (letters: T samples, N frames, n joints); the entry check of validate/inspect
REQUIRED = {"joint_names": ("n",), "time": ("T",), "q": ("T", "n"), "ik/time": ("N",), "ik/q": ("N", "n"),
            "limits/lower": ("n",), "limits/upper": ("n",), **_targets_shapes()}
OPTIONAL = {"qd": ("T", "n"), "qdd": ("T", "n"), "tau": ("T", "n"), "ik/time_in_output": ("N",),
            "limits/velocity": ("n",), "limits/acceleration": ("n",), "limits/jerk": ("n",)}
REQUIRED_ATTRS = ("format", "format_version", "model_file", "model_sha256", "root_frame")


def check_trajectory(t: Trajectory, path: str | Path, allow_model_change: bool = False,
                     need_model: bool = True) -> list[str]:
    """Refuse (MotioncError naming the file and dataset or attribute) a file validate/inspect cannot
    trust: wrong format or version, a missing dataset or a wrong shape, a non-finite value, time
    not strictly increasing, a robot model whose sha256 differs from `model_sha256` (unless
    `allow_model_change`: then a warning). Returns the warnings (one line each)."""
    path = Path(path)
    a = t.attrs
    if a.get("format") != FORMAT:
        raise MotioncError(f"not a {FORMAT} file (format attribute {a.get('format')!r})", path)
    v = a.get("format_version")
    if not isinstance(v, int) or isinstance(v, bool) or v < 1:
        raise MotioncError(f"format_version {v!r} is not a version number", path)
    if v > FORMAT_VERSION:
        raise MotioncError(f"format_version {v} is newer than this motionc reads ({FORMAT_VERSION}); "
                           "upgrade motionc", path)
    for k in REQUIRED_ATTRS:
        if k not in a or a[k] in ("", None):
            raise MotioncError(f"attribute '{k}' is missing", path)
        if k != "format_version" and not isinstance(a[k], str):
            raise MotioncError(f"attribute '{k}' is not a string", path)
    lj = a.get("locked_joints", {})
    if not (isinstance(lj, dict) and all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
                                         for v in lj.values())):
        raise MotioncError("attribute 'locked_joints' is not a JSON object of finite joint values", path)
    dims: dict[str, int] = {}
    for name, shape in {**REQUIRED, **OPTIONAL}.items():
        if name not in t.datasets:
            if name in REQUIRED:
                raise MotioncError(f"dataset /{name} is missing", path)
            continue
        arr = np.asarray(t.datasets[name])
        if arr.ndim != len(shape):
            raise MotioncError(f"dataset /{name} has shape {arr.shape}, expected {_shape(shape)}", path)
        for d, want in zip(arr.shape, shape, strict=True):
            if isinstance(want, str):
                want = dims.setdefault(want, d)
            if d != want:
                raise MotioncError(f"dataset /{name} has shape {arr.shape}, expected {_shape(shape, dims)}", path)
        if name == "joint_names":
            if arr.dtype.kind != "U":
                raise MotioncError("dataset /joint_names does not hold strings", path)
            continue
        if arr.dtype.kind not in "fiu":
            raise MotioncError(f"dataset /{name} is not numeric ({arr.dtype})", path)
        bad = ~np.isfinite(arr)
        if bad.any():
            where = np.unravel_index(int(np.argmax(bad)), arr.shape)
            raise MotioncError(f"dataset /{name} holds a non-finite value ({arr[where]} at index "
                               f"{tuple(int(i) for i in where)})", path)
    if dims["n"] < 1 or dims["N"] < 1 or dims["T"] < 2:
        raise MotioncError(f"too little data to check ({dims['T']} samples, {dims['N']} frames, {dims['n']} "
                           "joints; need at least 2 samples)", path)
    for name in ("time", "ik/time"):
        dt = np.diff(t.datasets[name])
        if np.any(dt <= 0):
            k = int(np.argmax(dt <= 0))
            raise MotioncError(f"dataset /{name} is not strictly increasing (sample {k + 1}: "
                               f"{float(t.datasets[name][k + 1]):.9g} after {float(t.datasets[name][k]):.9g} s)", path)
    lo, hi = t.datasets["limits/lower"], t.datasets["limits/upper"]
    if np.any(lo > hi):
        j = t["joint_names"][int(np.argmax(lo > hi))]
        raise MotioncError(f"dataset /limits/lower exceeds /limits/upper (joint {j})", path)
    for k in ("velocity", "acceleration", "jerk"):
        lim = t.datasets.get(f"limits/{k}")
        if lim is not None and np.any(lim <= 0):
            raise MotioncError(f"dataset /limits/{k} holds a limit <= 0", path)
    warnings = []
    model = Path(str(a["model_file"]))
    if not model.is_file():
        if need_model:
            raise MotioncError(f"the robot model this file was compiled for is not found (file {path})", model)
        return [f"{path}: the robot model file {model} is not found (not compared with model_sha256)"]
    sha = file_sha256(model)
    if sha != a["model_sha256"]:
        msg = (f"the robot model changed since {path.name} was written (sha256 {sha[:12]}, the file "
               f"records {str(a['model_sha256'])[:12]})")
        if not allow_model_change:
            raise MotioncError(msg + "; recompile, or pass --allow-model-change", model)
        warnings.append(f"{model}: {msg}; going on (--allow-model-change)")
    return warnings


def _shape(shape, dims=None) -> str:
    dims = dims or {}
    return "(" + ", ".join(str(dims.get(d, d)) for d in shape) + ("," if len(shape) == 1 else "") + ")"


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
