"""`npz`: the BeyondMimic / mjlab motion file (numpy .npz), bodies by MuJoCo forward kinematics.

Keys (T samples, J joints, B bodies; world frame, SI units): `fps` (1,), `joint_names` (J,),
`joint_pos` (T, J), `joint_vel` (T, J), `body_names` (B,), `body_pos_w` (T, B, 3), `body_quat_w`
(T, B, 4) in (w, x, y, z) order, `body_lin_vel_w` (T, B, 3), `body_ang_vel_w` (T, B, 3); and, beyond
that layout, `quat_order` ("wxyz"), `root_body`, `time` (T,) and `joint_locked` (J,). The root
(free joint) is not among the joints: its pose is body `root_body`'s. Schema: docs/exports.md.
"""

from __future__ import annotations

from typing import BinaryIO

import numpy as np

from motionc.export.motion import RobotMotion, body_states


def arrays(motion: RobotMotion) -> dict[str, np.ndarray]:
    b = body_states(motion)
    return {
        "fps": np.array([motion.fps]),
        "joint_names": np.array(motion.joint_names),
        "joint_pos": motion.joint_pos, "joint_vel": motion.joint_vel,
        "body_names": np.array(b.names),
        "body_pos_w": b.pos, "body_quat_w": b.quat, "body_lin_vel_w": b.lin_vel, "body_ang_vel_w": b.ang_vel,
        "quat_order": np.array("wxyz"), "root_body": np.array(motion.root_body),
        "time": motion.time, "joint_locked": motion.locked,
    }


def write(f: BinaryIO, motion: RobotMotion) -> None:
    np.savez(f, **arrays(motion))
