"""Independent re-check of a trajectory file with Pinocchio alone (no motionc kinematics)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pinocchio as pin

SIDES = ("left", "right")


def recompute(path: Path) -> dict:
    """Per-frame wrist/elbow errors (m, rad) of /ik/q against /targets, and limit violations."""
    with h5py.File(path, "r") as f:
        a = dict(f.attrs)
        names = [n.decode() if isinstance(n, bytes) else n for n in f["joint_names"][()]]
        q_ik = f["ik/q"][()]
        targets = {k: f[f"targets/{k}"][()] for k in f["targets"]}
    model_file = a["model_file"]
    model = pin.buildModelFromUrdf(model_file) if model_file.endswith(".urdf") else pin.buildModelFromMJCF(model_file)
    data = model.createData()
    q_full = np.array(json.loads(a["locked_q_full"]))
    idx = [model.joints[model.getJointId(n)].idx_q for n in names]
    root = model.getFrameId(a["root_frame"])
    frames = {f"{s}_{k}": model.getFrameId(a[f"{s}_{k}_frame"]) for s in SIDES for k in ("wrist", "elbow")}
    N = q_ik.shape[0]
    out = {f"{s}_{k}": np.zeros(N) for s in SIDES for k in ("wrist_pos", "wrist_rot", "elbow_pos")}
    for i in range(N):
        q = q_full.copy()
        q[idx] = q_ik[i]
        pin.framesForwardKinematics(model, data, q)
        T_root = data.oMf[root]
        for s in SIDES:
            Tw = T_root.actInv(data.oMf[frames[f"{s}_wrist"]])
            Te = T_root.actInv(data.oMf[frames[f"{s}_elbow"]])
            out[f"{s}_wrist_pos"][i] = np.linalg.norm(Tw.translation - targets[f"{s}_wrist_pos"][i])
            out[f"{s}_elbow_pos"][i] = np.linalg.norm(Te.translation - targets[f"{s}_elbow_pos"][i])
            out[f"{s}_wrist_rot"][i] = np.linalg.norm(pin.log3(targets[f"{s}_wrist_rot"][i].T @ Tw.rotation))
            if f"{s}_wrist_pos_mapped" in targets:  # distance to the mapped target (eq. 2, before clamps)
                out.setdefault(f"{s}_wrist_pos_mapped", np.zeros(N))[i] = np.linalg.norm(
                    Tw.translation - targets[f"{s}_wrist_pos_mapped"][i])
    lo = model.lowerPositionLimit[idx]
    hi = model.upperPositionLimit[idx]
    out["limit_violation"] = float(max(0.0, (lo - q_ik).max(), (q_ik - hi).max()))
    return out
