"""The operator's skeleton from a trajectory file, scaled to the robot, for the video and the HTML player.

The file's `/operator/*` datasets (written by `compiler.to_trajectory`, docs/trajectory-format.md)
hold the clip's keypoints in the operator's pelvis frame (m): shoulders, elbows, wrists and the hand
frames. `operator_skeleton` scales them by robot arm length / operator arm length, about the
operator's mean shoulder midpoint, puts that midpoint on the robot's shoulder midpoint and then
shifts everything by `offset` (root frame, m): beside the robot, or over it with a zero offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionc.export.trajectory import Trajectory
from motionc.layout import SIDES

BONES = (("pelvis", "chest"), ("chest", "left_shoulder"), ("chest", "right_shoulder"),
         ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"), ("left_wrist", "left_hand"),
         ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"), ("right_wrist", "right_hand"))


@dataclass(frozen=True)
class Skeleton:
    """Operator keypoints in the robot's root frame (m), one row per compiled mocap frame."""

    points: dict[str, np.ndarray]  # name -> (N, 3)
    bones: tuple[tuple[str, str], ...]
    scale: float  # robot arm length / operator arm length


def has_operator(traj: Trajectory) -> bool:
    return all(f"operator/{s}_{k}_pos" in traj.datasets for s in SIDES for k in ("shoulder", "elbow", "wrist"))


def arm_length(shoulder: np.ndarray, elbow: np.ndarray, wrist: np.ndarray) -> float:
    """Median shoulder-elbow plus elbow-wrist distance (m) over rows of (N, 3) arrays."""
    return float(np.median(np.linalg.norm(elbow - shoulder, axis=-1)) + np.median(np.linalg.norm(wrist - elbow,
                                                                                                 axis=-1)))


def beside(robot_pts: dict[str, np.ndarray], side_by_side: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """(robot arm length m, robot shoulder midpoint (3,), skeleton offset (3,)) from the robot's
    `{side}_{shoulder,elbow,wrist}` points in its root frame: the skeleton stands to the robot's right
    (-y), clear of its arms, or on it when not `side_by_side`."""
    arm = float(np.mean([arm_length(robot_pts[f"{s}_shoulder"], robot_pts[f"{s}_elbow"], robot_pts[f"{s}_wrist"])
                         for s in SIDES]))
    arm = arm if arm > 1e-3 else 0.5
    chest = 0.5 * (robot_pts["left_shoulder"] + robot_pts["right_shoulder"])
    width = float(np.linalg.norm(robot_pts["left_shoulder"] - robot_pts["right_shoulder"]))
    offset = np.array([0.0, -(width + 1.5 * arm), 0.0]) if side_by_side else np.zeros(3)
    return arm, chest, offset


def operator_skeleton(traj: Trajectory, robot_arm_m: float, robot_chest: np.ndarray,
                      offset: np.ndarray) -> Skeleton | None:
    """The skeleton in the robot's root frame; None if the file holds no operator keypoints.
    `robot_arm_m`: the robot's shoulder-to-wrist length (m); `robot_chest`: its shoulder midpoint
    in the root frame (3,); `offset`: where the skeleton goes relative to the robot (3,), m."""
    if not has_operator(traj):
        return None
    op = {f"{s}_{k}": np.asarray(traj[f"operator/{s}_{k}_pos"], dtype=float)
          for s in SIDES for k in ("shoulder", "elbow", "wrist")}
    arm = np.mean([arm_length(op[f"{s}_shoulder"], op[f"{s}_elbow"], op[f"{s}_wrist"]) for s in SIDES])
    scale = float(robot_arm_m / arm) if arm > 1e-6 else 1.0
    chest = 0.5 * (op["left_shoulder"] + op["right_shoulder"])
    pts = {"pelvis": np.zeros_like(chest), "chest": chest, **op}
    for s in SIDES:
        fore = np.linalg.norm(op[f"{s}_wrist"] - op[f"{s}_elbow"], axis=1, keepdims=True)
        rot = traj.datasets.get(f"operator/{s}_wrist_rot")
        if rot is not None:  # the hand: along the hand frame's x axis (wrist to fingertips)
            pts[f"{s}_hand"] = op[f"{s}_wrist"] + 0.35 * fore * np.asarray(rot)[:, :, 0]
    c = np.median(chest, axis=0)
    anchor = np.asarray(robot_chest, dtype=float) + np.asarray(offset, dtype=float)
    placed = {k: anchor + scale * (v - c) for k, v in pts.items()}
    bones = tuple(b for b in BONES if b[0] in placed and b[1] in placed)
    return Skeleton(placed, bones, scale)
