"""Which way a skeleton faces, from its feet: a fully mirrored joint map (every left role on the body's
right) is refused (`check_handedness`; docs/robustness.md, "Mirrored joint maps"). Imports numpy only.
"""

from __future__ import annotations

import numpy as np

from motionc.errors import MotioncError
from motionc.layout import SIDES
from motionc.numeric import median

FOOT_SHARE = 0.1  # the ankle: the deepest joint of a leg chain with at least this share of its length below it


def feet_joints(parents: np.ndarray, offsets: np.ndarray, J: dict[str, int]) -> dict[str, tuple[int, int]] | None:
    """Per side (ankle, toe end) of the leg below the `*_hip` joint, or None where the map gives no
    legs (a hip's subtree holds an arm role - an upper-body map, the shoulders standing in for the
    hips - or nothing). The toe end ends the longest chain below the hip; the ankle is the deepest
    joint on that chain with at least FOOT_SHARE of the chain's length still below it (thigh and shin
    are 80-90 % of a leg chain, the foot the rest). Parents precede children (BVH file order)."""
    seg = np.linalg.norm(offsets, axis=1)
    depth = np.zeros(len(parents))
    for j, p in enumerate(parents):
        depth[j] = seg[j] + (depth[p] if p >= 0 else 0.0)
    arm = {J[f"{s}_{k}"] for s in SIDES for k in ("shoulder", "elbow", "wrist")}
    out = {}
    for s in SIDES:
        h = J[f"{s}_hip"]
        below = np.zeros(len(parents), dtype=bool)
        for j, p in enumerate(parents):
            below[j] = j == h or (p >= 0 and below[p])
        sub = np.flatnonzero(below)
        if arm & set(sub.tolist()) or len(sub) < 3:
            return None
        end = int(sub[np.argmax(depth[sub])])
        length = depth[end] - depth[h]
        chain = [end]
        while chain[-1] != h:
            chain.append(int(parents[chain[-1]]))
        ankle = next((j for j in chain if depth[end] - depth[j] >= FOOT_SHARE * length), h)
        if length <= 0 or ankle == h:
            return None
        out[s] = (ankle, end)
    return out


def check_handedness(feet: dict[str, np.ndarray], jmap, source) -> bool:
    """A fully mirrored map (every left role on the body's right) is refused. Its pelvis frame is still a
    proper rotation, with forward (left hip line x up) pointing backwards, and its shoulders still sit
    on their own side of it (`check_sides` passes), so only something front-back asymmetric shows it:
    the feet, whose toes point forward of the ankles in any human pose. `feet[side]`: (M, 3) on frames spread over
    the clip, toe end minus ankle (`feet_joints`) in the map's pelvis frame; the median over them of its x
    component over its length must be positive. Returns whether it decided: not when the feet point
    nowhere in particular (|median| < 0.2, e.g. zero-length feet), nor without legs (upper-body maps:
    undecidable from the geometry, docs/robustness.md). `jmap`: the `keypoints.JointMap` (for the error)."""
    if not feet:
        return False
    x = [feet[s][:, 0] / np.maximum(np.linalg.norm(feet[s], axis=1), 1e-12) for s in SIDES]
    along = median(np.mean(x, axis=0))
    if abs(along) < 0.2:
        return False
    if along < 0:
        j = jmap.joints
        raise MotioncError(f"joint map '{jmap.name}': left and right are mirrored: left_hip={j['left_hip']} and "
                           f"left_shoulder={j['left_shoulder']} are on the body's right (the toes point backwards "
                           "in the map's pelvis frame); swap every left_* and right_* role", source)
    return True
