"""The trajectory file (HDF5). Schema: docs/trajectory-format.md. Written atomically.

`write_trajectory(path, data)` writes to a temporary file beside `path`, fsyncs it and links or renames
it to `path` (`motionc.fsio`), so a reader never sees a partial file under the final name.
`read_trajectory` decodes a file; `check_trajectory` is the entry check of `validate` and `inspect`
(format, version, datasets and shapes, finiteness, increasing time, the model's hash).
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
FORMAT_VERSION = 1
MAX_READ_BYTES = 4 * 2**30  # a file declaring more data than this is refused before reading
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


# Per-frame and per-sample datasets are chunked and compressed losslessly (byte shuffle + a filter
# h5py always ships; docs/corpus.md has the size/speed measurements); small ones stay contiguous.
COMPRESSION = os.environ.get("MOTIONC_H5_COMPRESSION", "lzf")  # lzf | gzip | none
GZIP_LEVEL = 1
CHUNK_BYTES = 1 << 18  # ~256 kB of rows per chunk
MIN_COMPRESSED = 4096  # bytes: smaller datasets are stored as they are


MIN_SAVING = 0.15  # compress only datasets whose first chunk deflates by at least this fraction


def _pays(chunk: np.ndarray) -> bool:
    """Whether compressing pays: the byte-shuffled first chunk, deflated (level 1) as an estimate of
    the filter, shrinks by MIN_SAVING. Noise-like samples (accelerations) are stored as they are."""
    import zlib

    b = np.ascontiguousarray(chunk).view(np.uint8).reshape(-1, chunk.dtype.itemsize).T.tobytes()
    return len(zlib.compress(b, 1)) <= (1 - MIN_SAVING) * len(b)


def _storage(arr: np.ndarray) -> dict:
    """create_dataset keyword arguments for a numeric array: chunked rows, shuffle + compression where
    it pays (`_pays`)."""
    if COMPRESSION == "none" or arr.ndim == 0 or arr.nbytes < MIN_COMPRESSED or arr.dtype.kind not in "fiub":
        return {}
    rows = max(1, min(arr.shape[0], CHUNK_BYTES // max(1, arr[0].nbytes)))
    if not _pays(arr[:max(1, min(rows, (1 << 16) // max(1, arr[0].nbytes)))]):  # a 64 kB sample decides
        return {"chunks": (rows,) + arr.shape[1:]}
    opts = {"chunks": (rows,) + arr.shape[1:], "shuffle": arr.dtype.itemsize > 1, "compression": COMPRESSION}
    if COMPRESSION == "gzip":
        opts["compression_opts"] = GZIP_LEVEL
    return opts


def write_trajectory(path: str | Path, traj: Trajectory, force: bool = True, inputs: Iterable = ()) -> Path:
    """Write atomically (temporary file beside `path`, fsync, link or rename: `motionc.fsio`).

    Refuses a target that is not a regular file or is one of `inputs`; with `force=False` also an
    existing file, including one a concurrent writer created meanwhile. The HDF5 image is built in
    memory and written with plain file I/O, so a full disk is one clean error (HDF5 itself may crash
    when its writes fail). Returns `path`."""
    path = Path(path)
    with fsio.atomic_file(path, force=force, inputs=inputs) as tmp:
        with fsio.deferred_signals():  # h5py may swallow a KeyboardInterrupt: raised after the image instead
            image = memoryview(file_image(traj))  # slices without copies
        with open(tmp, "xb") as fh:
            half = len(image) // 2
            fh.write(image[:half])
            fh.flush()
            fsio.pause_point("write", tmp)  # test-only hook (MOTIONC_TEST_PAUSE_IN_WRITE), the file half written
            fh.write(image[half:])
    return path


def file_image(traj: Trajectory) -> bytes:
    """The bytes of the HDF5 file of `traj` (h5py's in-memory core driver: nothing touches the disk)."""
    with h5py.File(f"motionc-image-{id(traj)}.h5", "w", driver="core", backing_store=False, track_order=True) as f:
        for k, v in traj.attrs.items():
            f.attrs[k] = _attr(v)
        for i, (name, arr) in enumerate(traj.datasets.items()):
            arr = np.asarray(arr)
            if arr.dtype.kind in "UO":
                f.create_dataset(name, data=np.asarray(arr, dtype=object), dtype=_STR)
            else:
                f.create_dataset(name, data=arr, **_storage(arr))
            if i == len(traj.datasets) // 2:
                fsio.pause_point("image", Path(f.filename))  # test-only (MOTIONC_TEST_PAUSE_IN_IMAGE)
        g = f.create_group("summary")
        for k, v in traj.summary.items():
            g.attrs[k] = _attr(v)
        f.flush()
        return f.id.get_file_image()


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
                    total[0] += obj.size * obj.dtype.itemsize
                    if total[0] > MAX_READ_BYTES:  # declared sizes, checked before anything is read
                        raise MotioncError(f"dataset /{name} of shape {obj.shape} takes the file's data over the "
                                           f"bound of {MAX_READ_BYTES / 2**30:g} GiB", path)
                    v = obj[()]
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
OPTIONAL = {"qd": ("T", "n"), "qdd": ("T", "n"), "ik/time_in_output": ("N",), "limits/velocity": ("n",),
            "limits/acceleration": ("n",), "limits/jerk": ("n",)}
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
                               f"{t.datasets[name][k + 1]!r} after {t.datasets[name][k]!r})", path)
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
