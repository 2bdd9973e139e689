"""`amp`: the IsaacLab humanoid-AMP motion file (numpy .npz), bodies by MuJoCo forward kinematics.

Keys: `fps` () int, `dof_names` (D,), `body_names` (B,), `dof_positions` (T, D), `dof_velocities`
(T, D), `body_positions` (T, B, 3), `body_rotations` (T, B, 4) (w, x, y, z), `body_linear_velocities`
(T, B, 3), `body_angular_velocities` (T, B, 3); world frame. IsaacLab's loader casts to float32; the
file keeps float64. `fps` is an integer there: a rate more than 1e-4 (relative) from a whole number is
refused. docs/exports.md.
"""

from __future__ import annotations

from typing import BinaryIO

import numpy as np

from motionc.errors import MotioncError
from motionc.export.motion import RobotMotion, body_states


def write(f: BinaryIO, motion: RobotMotion) -> None:
    if abs(motion.fps - round(motion.fps)) > 1e-4 * motion.fps:  # BVH frame times are rounded (1/60: 0.016667)
        raise MotioncError(f"the amp layout stores fps as an integer; the rate is {motion.fps:g} Hz "
                           "(pass --fps with a whole number)", motion.source)
    b = body_states(motion)
    np.savez(f, fps=np.array(int(round(motion.fps)), dtype=np.int64), dof_names=np.array(motion.joint_names),
             body_names=np.array(b.names), dof_positions=motion.joint_pos, dof_velocities=motion.joint_vel,
             body_positions=b.pos, body_rotations=b.quat, body_linear_velocities=b.lin_vel,
             body_angular_velocities=b.ang_vel)
