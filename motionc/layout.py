"""The per-frame task vector: one layout for robot targets and achieved poses (the single owner).

A frame's 30 values, all in the robot's root frame (metres; rotation matrices column-major, i.e.
the columns are the frame's axes in the root frame):

    left_wrist_pos (3) | left_wrist_rot (9) | right_wrist_pos (3) | right_wrist_rot (9)
    | left_elbow_pos (3) | right_elbow_pos (3)

The same layout holds targets (`pack`), the compiled library's forward kinematics
(`motionc_fk_frames`) and the C bundle (`c_header()`: `#define`s). The symbolic forward kinematics
`fk_root` has six named outputs, in `FK_OUTPUTS` order. Imports numpy only.
"""

from __future__ import annotations

import numpy as np

SIDES = ("left", "right")
# (name, size) in order; names are "<side>_<task>"
FIELDS: tuple[tuple[str, int], ...] = (
    ("left_wrist_pos", 3), ("left_wrist_rot", 9), ("right_wrist_pos", 3), ("right_wrist_rot", 9),
    ("left_elbow_pos", 3), ("right_elbow_pos", 3),
)
SLICES: dict[str, slice] = {}
_o = 0
for _name, _n in FIELDS:
    SLICES[_name] = slice(_o, _o + _n)
    _o += _n
N_TARGET = _o  # 30
del _o, _name, _n
# outputs of the symbolic forward kinematics `fk_root(q)`, in order
FK_OUTPUTS = ("left_wrist_pos", "right_wrist_pos", "left_wrist_rot", "right_wrist_rot",
              "left_elbow_pos", "right_elbow_pos")


def pack(wrist_pos: dict, wrist_rot: dict, elbow_pos: dict) -> np.ndarray:
    """Per side (N, 3) positions and (N, 3, 3) rotations -> (N, 30) rows in this layout."""
    N = wrist_pos[SIDES[0]].shape[0]
    T = np.empty((N, N_TARGET))
    for s in SIDES:
        T[:, SLICES[f"{s}_wrist_pos"]] = wrist_pos[s]
        T[:, SLICES[f"{s}_wrist_rot"]] = np.asarray(wrist_rot[s]).transpose(0, 2, 1).reshape(N, 9)
        T[:, SLICES[f"{s}_elbow_pos"]] = elbow_pos[s]
    return T


def unpack(T: np.ndarray) -> dict[str, np.ndarray]:
    """(N, 30) rows -> {"<side>_wrist_pos": (N, 3), "<side>_wrist_rot": (N, 3, 3), "<side>_elbow_pos": (N, 3)}."""
    T = np.atleast_2d(T)
    out = {}
    for name, sl in SLICES.items():
        v = T[:, sl]
        out[name] = v.reshape(-1, 3, 3).transpose(0, 2, 1) if name.endswith("_rot") else v
    return out


def c_header() -> str:
    """`motionc_layout.h`: the layout as C `#define`s (offsets into a 30-value frame)."""
    lines = ["/* motionc task-vector layout (generated from motionc/layout.py; do not edit).",
             " * Root frame, metres; rotations 3x3 column-major. Targets and motionc_fk_frames share it. */",
             "#ifndef MOTIONC_LAYOUT_H", "#define MOTIONC_LAYOUT_H", "",
             f"#define MOTIONC_TARGET_SIZE {N_TARGET}"]
    for name, sl in SLICES.items():
        lines.append(f"#define MOTIONC_{name.upper()} {sl.start}  /* {sl.stop - sl.start} values */")
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def c_columns() -> list[str]:
    """Column names of a CSV of frames in this layout (e.g. `left_wrist_pos_x`, `left_wrist_rot_01`:
    row 0, column 1)."""
    cols = []
    for name, n in FIELDS:
        if n == 3:
            cols += [f"{name}_{c}" for c in "xyz"]
        else:
            cols += [f"{name}_{i}{j}" for j in range(3) for i in range(3)]
    return cols
