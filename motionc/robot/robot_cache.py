"""What a compile needs of a robot's model, cached so that a robot seen before loads without Pinocchio:
the data `motionc.robot.model` derives (joint names, limits, locked and calibration configurations;
`$MOTIONC_CACHE/robot/`, JSON, floats as Python's repr: they read back bit for bit), written once every
check of the model against the config has passed; and the C RNEA's parameters (`motionc.robot.effort`;
`$MOTIONC_CACHE/dynamics/`, npz), written once that evaluator agreed with Pinocchio on the model. Both
keyed by the config's and the model's bytes (`entry`). Imports numpy only.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

VERSION = "2"  # bump when `_build` derives its data differently (2: the payload's sha256 stored)


def _pinocchio_version() -> str:
    """The installed Pinocchio wheel's version (its `pin-*.dist-info` on sys.path; found without
    importing it or importlib.metadata, 30 ms), so an upgrade that parses models differently is a new
    key; "" where it is installed otherwise (conda)."""
    import sys

    for d in sys.path:
        found = sorted(Path(d).glob("pin-*.dist-info")) if d and Path(d).is_dir() else []
        if found:
            return found[-1].name[len("pin-"):-len(".dist-info")]
    return ""


def entry(cfg_file: Path, model_file: Path) -> tuple[str, Path | None]:
    """(key, cache file or None): sha256 over the config's bytes and the model's (MJCF: with its
    includes, as `robot.effort` keys what MuJoCo compiles) and Pinocchio's version; ("", None) where a
    file cannot be read."""
    from motionc.errors import MotioncError
    from motionc.robot.effort import _mjcf_files

    h = hashlib.sha256(f"{VERSION}|{model_file}|{_pinocchio_version()}|".encode())
    try:
        h.update(hashlib.sha256(cfg_file.read_bytes()).digest())
        for f in _mjcf_files(model_file) if model_file.suffix.lower() == ".xml" else [model_file]:
            h.update(hashlib.sha256(f.read_bytes()).digest())
    except OSError:  # unreadable: no cache, the model loader says what is wrong
        return "", None
    key = h.hexdigest()
    try:
        from motionc.cache import cache_dir

        return key, cache_dir("robot") / f"{key[:32]}.json"
    except MotioncError:  # no usable cache folder: load the model every time
        return key, None


def read(entry: Path | None) -> dict | None:
    """The data `model._build` derived, from a cache entry; None if missing, not one, or damaged (its
    payload's sha256 is stored beside it)."""
    if entry is None or not entry.is_file():
        return None
    try:
        raw = json.loads(entry.read_text())
        body = json.dumps(raw["data"], sort_keys=True)
        if hashlib.sha256(body.encode()).hexdigest() != raw["sha256"]:
            return None  # damaged (a stray edit, a flipped digit): built from the model again
        d = raw["data"]
        out = {"joint_names": tuple(str(j) for j in d["joint_names"]),
               "locked": {str(k): float(v) for k, v in d["locked"].items()},
               **{k: np.asarray(d[k], dtype=float) for k in ("q_full", "lower", "upper", "q_cal")}}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    n = len(out["joint_names"])
    ok = n > 0 and all(out[k].shape == (n,) for k in ("lower", "upper", "q_cal")) and out["q_full"].ndim == 1
    return out if ok else None


def write(entry: Path | None, d: dict) -> None:
    """Store what `model._build` derived (after its checks passed)."""
    if entry is None:
        return
    from motionc.cache import atomic_write_bytes

    try:
        data = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in d.items()}
        body = json.dumps(data, sort_keys=True)
        atomic_write_bytes(entry, json.dumps({"sha256": hashlib.sha256(body.encode()).hexdigest(),
                                              "data": data}).encode())
    except OSError:
        pass  # a read-only cache only costs the next run the same work


DYNAMICS_VERSION = "1"  # bump when `robot.effort._rnea_params` reads something else
_BODY_WIDTH = {"R0": 9, "p0": 3, "axis": 3, "com": 3, "inertia": 9}  # per-body rows of several values


def read_dynamics(robot, keys: tuple, per_body: tuple) -> tuple[dict | None, Path | None]:
    """(`robot.effort._rnea_params` of the robot's reduced model from the user cache, or None; the
    cache entry, or None without a cache): written once the C evaluator agreed with Pinocchio on this
    model (`write_dynamics`), so a compile of a robot seen before sets up its dynamics without
    Pinocchio. `keys`: the arrays an entry holds; `per_body`: those with one row per body."""
    from motionc.cache import cache_dir
    from motionc.errors import MotioncError

    key = getattr(robot, "cache_key", "")
    if not key:
        return None, None
    try:
        entry = cache_dir("dynamics") / f"{key[:32]}-v{DYNAMICS_VERSION}.npz"
    except MotioncError:
        return None, None
    if not entry.is_file():
        return None, entry
    try:
        with np.load(entry) as z:
            p = {k: z[k] for k in z.files}
        ints = ("parent", "kind", "iv")
        p = {k: np.ascontiguousarray(v, dtype=np.int64 if k in ints else float) for k, v in p.items()}
        nb, nv = len(p["kind"]), len(p["armature"])
        ok = (set(p) == set(keys) and nv == robot.nq and p["gravity"].shape == (3,)
              and all(p[k].shape[:1] == (nb,) for k in per_body)
              and all(p[k].shape == (nb, w) for k, w in _BODY_WIDTH.items() if k in p)
              and p["damping"].shape == p["friction"].shape == p["armature"].shape == (nv,)
              and np.all((p["iv"] >= 0) & (p["iv"] < nv)) and np.all(p["parent"] < np.arange(nb))
              and np.all(p["parent"] >= -1))  # what the C evaluator indexes with stays in bounds
    except Exception:  # noqa: BLE001 - a corrupt entry: set up from the model again
        return None, entry
    return (p if ok else None), entry


def write_dynamics(entry: Path | None, p: dict) -> None:
    """Store `robot.effort._rnea_params` (after the C evaluator agreed with Pinocchio on them)."""
    if entry is None:
        return
    import io

    from motionc.cache import atomic_write_bytes

    buf = io.BytesIO()
    np.savez(buf, **p)
    try:
        atomic_write_bytes(entry, buf.getvalue())
    except OSError:
        pass  # a read-only cache only costs the next run the same set-up
