"""Tracking metrics of a joint solution against its targets (root frame)."""

from __future__ import annotations

import numpy as np

from motionc import layout, so3
from motionc.numeric import percentile
from motionc.retarget import RobotTargets
from motionc.robot import SIDES, Robot


def achieved_poses(fk, q: np.ndarray) -> dict[str, np.ndarray]:
    """Wrist/elbow poses in the root frame for each row of q (N, n). `fk` is `TaskModel.fk` (a CasADi
    Function) or a stepper (whose `poses` may run in C)."""
    N = q.shape[0]
    out = fk.poses(q) if hasattr(fk, "poses") else [np.asarray(o) for o in fk.map(N)(q.T)]
    # (rows, N) per output; rotations (3, 3N) -> (N, 3, 3)
    return {name: (o.reshape(3, N, 3).transpose(1, 0, 2) if name.endswith("_rot") else o.T)
            for name, o in zip(layout.FK_OUTPUTS, out, strict=True)}


def tracking_errors(achieved: dict, targets: RobotTargets) -> dict[str, np.ndarray]:
    """Per-frame errors: positions in m, orientations in rad, per side."""
    e = {}
    for s in SIDES:
        e[f"{s}_wrist_pos"] = np.linalg.norm(achieved[f"{s}_wrist_pos"] - targets.wrist_pos[s], axis=1)
        e[f"{s}_wrist_rot"] = so3.angle_between(achieved[f"{s}_wrist_rot"], targets.wrist_rot[s])
        e[f"{s}_elbow_pos"] = np.linalg.norm(achieved[f"{s}_elbow_pos"] - targets.elbow_pos[s], axis=1)
    return e


def summarise(errors: dict, q: np.ndarray, robot: Robot, tol: float = 1e-6) -> dict[str, float]:
    """Summary figures (SI units: m, rad) over both arms."""
    w = np.concatenate([errors[f"{s}_wrist_pos"] for s in SIDES])
    o = np.concatenate([errors[f"{s}_wrist_rot"] for s in SIDES])
    el = np.concatenate([errors[f"{s}_elbow_pos"] for s in SIDES])
    at_lim = (q <= robot.limits.lower + tol) | (q >= robot.limits.upper - tol)
    return {
        "wrist_pos_err_mean": float(w.mean()), "wrist_pos_err_p99": percentile(w, 99),
        "wrist_pos_err_max": float(w.max()),
        "wrist_rot_err_mean": float(o.mean()), "wrist_rot_err_max": float(o.max()),
        "elbow_pos_err_mean": float(el.mean()), "elbow_pos_err_max": float(el.max()),
        "frames_at_limit": int(at_lim.any(axis=1).sum()),
        "limit_hits": int(at_lim.sum()),
    }


FAR_FROM_MAPPED = 0.05  # m: a wrist this far from its mapped target is motion the robot did not do


def mapped_errors(achieved: dict, targets: RobotTargets) -> dict[str, np.ndarray]:
    """Per-frame distances (m) of the achieved wrists/elbows to the mapped targets (eq. 2, before
    any clamp or repair): what the robot could not do. Empty when the targets carry none."""
    if targets.wrist_pos_mapped is None:
        return {}
    e = {}
    for s in SIDES:
        e[f"{s}_wrist_pos"] = np.linalg.norm(achieved[f"{s}_wrist_pos"] - targets.wrist_pos_mapped[s], axis=1)
        e[f"{s}_elbow_pos"] = np.linalg.norm(achieved[f"{s}_elbow_pos"] - targets.elbow_pos_mapped[s], axis=1)
    return e


def summarise_mapped(errors: dict) -> dict[str, float]:
    """Summary figures of `mapped_errors` (m; frames where either wrist is over FAR_FROM_MAPPED)."""
    if not errors:
        return {}
    w = np.concatenate([errors[f"{s}_wrist_pos"] for s in SIDES])
    el = np.concatenate([errors[f"{s}_elbow_pos"] for s in SIDES])
    far = np.max([errors[f"{s}_wrist_pos"] for s in SIDES], axis=0) > FAR_FROM_MAPPED
    return {"wrist_pos_err_mapped_mean": float(w.mean()), "wrist_pos_err_mapped_p99": percentile(w, 99),
            "wrist_pos_err_mapped_max": float(w.max()), "elbow_pos_err_mapped_mean": float(el.mean()),
            "frames_far_from_mapped": int(far.sum()), "fraction_far_from_mapped": float(far.mean())}
