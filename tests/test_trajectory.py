"""The trajectory file: schema, atomic writes."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from motionc.compiler import compile_clip, to_trajectory
from motionc.export.trajectory import Trajectory, read_trajectory, write_trajectory
from motionc.solver.options import SolverOptions

ROOT = Path(__file__).resolve().parent.parent

REQUIRED_ATTRS = ["format", "format_version", "robot", "model_file", "root_frame", "left_wrist_frame",
                  "right_wrist_frame", "left_elbow_frame", "right_elbow_frame", "clip", "clip_sha256",
                  "clip_fps", "solver", "motionc_version", "locked_joints", "locked_q_full"]


@pytest.fixture(scope="module")
def compiled(ruina):
    return compile_clip(ROOT / "mocap" / "ellipse.bvh", ruina, SolverOptions.from_robot(ruina), frames="0:150")


def test_schema(compiled, tmp_path):
    p = write_trajectory(tmp_path / "t.h5", to_trajectory(compiled))
    with h5py.File(p) as f:
        for a in REQUIRED_ATTRS:
            assert a in f.attrs, a
        N, n = 150, 14
        assert f["joint_names"].shape == (n,) and h5py.check_string_dtype(f["joint_names"].dtype).encoding == "utf-8"
        assert f["time"].shape == (N,) and f["q"].shape == (N, n)
        assert f["ik/time"].shape == (N,) and f["ik/q"].shape == (N, n)
        for s in ("left", "right"):
            assert f[f"targets/{s}_wrist_pos"].shape == (N, 3)
            assert f[f"targets/{s}_wrist_rot"].shape == (N, 3, 3)
            assert f[f"targets/{s}_elbow_pos"].shape == (N, 3)
        for k in ("wrist_pos_err_mean", "wrist_pos_err_max", "elbow_pos_err_mean", "elbow_pos_err_max",
                  "wrist_rot_err_mean", "frames_clamped", "limit_hits", "solve_time_s"):
            assert k in f["summary"].attrs, k
    t = read_trajectory(p)
    assert t.attrs["locked_joints"] == {"hip_pitch": 0.0, "waist_yaw": 0.0, "waist_roll": 0.0, "waist_pitch": 0.0}
    np.testing.assert_array_equal(t["ik/q"], compiled.solution.q)
    rot = t["targets/left_wrist_rot"]
    np.testing.assert_allclose(rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12)


def test_failed_write_keeps_previous_file(compiled, tmp_path):
    p = write_trajectory(tmp_path / "t.h5", to_trajectory(compiled))
    before = p.read_bytes()
    broken = to_trajectory(compiled)
    broken.datasets["bad"] = np.array([object(), 1], dtype=object)  # h5py cannot store this
    with pytest.raises((TypeError, ValueError)):
        write_trajectory(p, broken)
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["t.h5"]


def test_not_a_trajectory(tmp_path):
    from motionc.errors import MotioncError

    p = tmp_path / "x.h5"
    with h5py.File(p, "w") as f:
        f["a"] = 1
    with pytest.raises(MotioncError, match="not a motionc.trajectory"):
        read_trajectory(p)
    (tmp_path / "y.h5").write_text("nope")
    with pytest.raises(MotioncError, match="HDF5"):
        read_trajectory(tmp_path / "y.h5")
    with pytest.raises(MotioncError, match="not found"):
        read_trajectory(tmp_path / "z.h5")
    assert isinstance(Trajectory(), Trajectory)
