"""`csv`: one row per sample: time, root position, root quaternion (w, x, y, z), every joint.

Header row of names: `time, root_x, root_y, root_z, root_qw, root_qx, root_qy, root_qz`, then the
model's 1-DOF joints by name in model order. Values are written with 17 significant digits, so a
reader gets back the very same float64 values. Schema: docs/exports.md.
"""

from __future__ import annotations

import io
from typing import BinaryIO

import numpy as np

from motionc.export.motion import RobotMotion

ROOT_COLUMNS = ("root_x", "root_y", "root_z", "root_qw", "root_qx", "root_qy", "root_qz")


def columns(motion: RobotMotion) -> list[str]:
    return ["time", *ROOT_COLUMNS, *motion.joint_names]


def table(motion: RobotMotion) -> np.ndarray:
    """(T, 8 + J): the rows of the file."""
    return np.column_stack([motion.time, motion.root_pos, motion.root_quat, motion.joint_pos])


def write(f: BinaryIO, motion: RobotMotion) -> None:
    text = io.StringIO()
    np.savetxt(text, table(motion), delimiter=",", fmt="%.17g", header=",".join(columns(motion)), comments="")
    f.write(text.getvalue().encode())
