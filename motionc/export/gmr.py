"""`gmr`: the pickle of GMR (General Motion Retargeting), read by its viewers and by TWIST-style loaders.

A pickled dict: `fps` (float), `root_pos` (T, 3) m, `root_rot` (T, 4) in (x, y, z, w) order (GMR's,
not MuJoCo's), `dof_pos` (T, J) rad in model order, `local_body_pos` None, `link_body_list` None
(GMR's defaults), plus `joint_names` (list of J names) so the column order is stated in the file.
Loading a pickle runs code: open only files you trust. Schema: docs/exports.md.
"""

from __future__ import annotations

import pickle
from typing import BinaryIO

from motionc.export.motion import RobotMotion


def data(motion: RobotMotion) -> dict:
    return {"fps": float(motion.fps), "root_pos": motion.root_pos.copy(),
            "root_rot": motion.root_quat[:, [1, 2, 3, 0]].copy(), "dof_pos": motion.joint_pos.copy(),
            "local_body_pos": None, "link_body_list": None, "joint_names": list(motion.joint_names)}


def write(f: BinaryIO, motion: RobotMotion) -> None:
    pickle.dump(data(motion), f, protocol=4)
