"""MuJoCo validation: figures equal an independent Pinocchio recomputation, faults are caught."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from recompute import SIDES, recompute

ROOT = Path(__file__).resolve().parent.parent


def cli(*args, cwd=ROOT):
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}  # as a user runs it
    return subprocess.run([sys.executable, "-m", "motionc.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=600)


@pytest.fixture(scope="module")
def compiled_shared(shared, tmp_path_factory):
    d = tmp_path_factory.mktemp("val")
    out = d / "max.h5"
    r = cli("compile", str(shared / "mocap" / "cmu_max_131_03.bvh"), "-o", str(out), "--frames", "0:400")
    assert r.returncode == 0, r.stderr
    return out


def test_kinematic_errors_equal_pinocchio(compiled_shared, tmp_path):
    r = cli("validate", str(compiled_shared), "-o", str(tmp_path / "rep"), "--no-video")
    assert r.returncode in (0, 1), r.stderr
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    e = recompute(compiled_shared)
    for s in SIDES:
        for k in ("wrist_pos", "elbow_pos"):
            got = summary["kinematic"]["ik"][f"{s}_{k}"]
            assert abs(got["mean"] - e[f"{s}_{k}"].mean()) < 1e-6
            assert abs(got["max"] - e[f"{s}_{k}"].max()) < 1e-6
    names = {c["name"] for c in summary["checks"]}
    assert names == {"joint_limits", "self_collision", "environment_collision", "task_error", "force_limits",
                     "tracking_error"}


def _edited(src: Path, dst: Path, edit) -> Path:
    shutil.copyfile(src, dst)
    with h5py.File(dst, "r+") as f:
        q = f["q"][()]
        edit(q)
        f["q"][...] = q
    return dst


def test_joint_limit_violation_is_caught(compiled_shared, tmp_path):
    def edit(q):
        q[100:140, 3] = 0.3  # the left elbow bent backwards, past its 0 rad limit
    p = _edited(compiled_shared, tmp_path / "lim.h5", edit)
    r = cli("validate", str(p), "--no-video", "-o", str(tmp_path / "r1"))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "FAIL  joint_limits" in r.stdout and "left_elbow" in r.stdout
    assert "validation FAILED" in r.stdout


def _arm_through_torso():
    """A configuration (within the joint limits) whose left arm passes through the torso."""
    import mujoco

    from motionc.robot import load_robot

    r = load_robot("ruina")
    m = mujoco.MjModel.from_xml_path(str(r.model_file))
    d = mujoco.MjData(m)
    adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in r.joint_names]
    torso = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("torso_geom", "chest_geom")}
    arm = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("left_upper_arm_geom", "left_forearm_geom")}
    q = r.q_calibration.copy()
    # swing the left arm inwards, across the chest, with the elbow folded
    for roll in np.linspace(0.0, -0.5, 11):
        for pitch in np.linspace(-0.2, -1.6, 15):
            q[:4] = [pitch, roll, 0.0, -2.4]
            d.qpos[:] = 0
            d.qpos[adr] = q
            mujoco.mj_forward(m, d)
            for c in d.contact[: d.ncon]:
                if c.dist < -0.01 and {c.geom1, c.geom2} & torso and {c.geom1, c.geom2} & arm:
                    return q.copy()
    raise AssertionError("no configuration drives the arm through the torso")


def test_arm_through_torso_is_caught(compiled_shared, tmp_path):
    bad = _arm_through_torso()

    def edit(q):
        q[200:230] = bad
    p = _edited(compiled_shared, tmp_path / "col.h5", edit)
    r = cli("validate", str(p), "--no-video", "-o", str(tmp_path / "r2"))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "FAIL  self_collision" in r.stdout
    line = next(ln for ln in r.stdout.splitlines() if "self_collision" in ln)
    assert "left_" in line and ("torso" in line or "chest" in line)
    assert "PASS  joint_limits" in r.stdout


def test_report_plots_and_video(tmp_path):
    import imageio.v2 as iio

    out = tmp_path / "box.h5"
    r = cli("compile", str(ROOT / "mocap" / "box_lift.bvh"), "-o", str(out), "--frames", "0:90", "--validate")
    assert r.returncode == 0, r.stdout + r.stderr
    rep = tmp_path / "box.report"
    summary = json.loads((rep / "summary.json").read_text())
    assert summary["passed"]
    with h5py.File(out) as f:
        duration = f["time"][-1]
    expected = int(np.floor(duration * 30.0 + 1e-9)) + 1
    reader = iio.get_reader(str(rep / "video.mp4"))
    frames = [reader.get_data(i) for i in range(reader.count_frames())]
    assert len(frames) == expected == summary["video"]["frames"]
    assert np.var(frames[0]) > 0 and np.var(frames[-1]) > 0
    for png in ("joints.png", "tasks.png"):
        img = iio.imread(rep / png)
        assert img.shape[0] > 100 and img.shape[1] > 100 and np.var(img) > 0


def test_view_without_display(tmp_path):
    env_display = os.environ.pop("DISPLAY", None)
    try:
        r = cli("view", str(ROOT / "mocap" / "box_lift.bvh"))  # not a trajectory: one line, exit 2
        assert r.returncode == 2 and "box_lift.bvh" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    finally:
        if env_display is not None:
            os.environ["DISPLAY"] = env_display
