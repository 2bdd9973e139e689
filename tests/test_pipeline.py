"""End to end on the shared clips, re-checked independently with Pinocchio from the file alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motionc.hqp import SolverOptions
from motionc.pipeline import compile_clip, to_trajectory
from motionc.robot import load_robot
from motionc.trajectory import read_trajectory, write_trajectory

from conftest import SHARED_CLIPS
from recompute import SIDES, recompute

ROOT = Path(__file__).resolve().parent.parent


def _compile(robot, clip, out: Path, solver="hqp-nullspace"):
    c = compile_clip(clip, robot, SolverOptions.from_robot(robot, solver=solver))
    write_trajectory(out, to_trajectory(c))
    return c


@pytest.fixture(scope="module")
def compiled(shared, ruina, tmp_path_factory):
    d = tmp_path_factory.mktemp("compiled")
    res = {}
    for name in SHARED_CLIPS:
        for solver in ("hqp-nullspace", "qp"):
            out = d / f"{name}.{solver}.h5"
            _compile(ruina, shared / "mocap" / name, out, solver)
            res[name, solver] = out
    return res


@pytest.mark.slow
@pytest.mark.parametrize("name", SHARED_CLIPS)
def test_accuracy_recomputed_with_pinocchio(compiled, name):
    e = recompute(compiled[name, "hqp-nullspace"])
    w = np.concatenate([e[f"{s}_wrist_pos"] for s in SIDES])
    o = np.concatenate([e[f"{s}_wrist_rot"] for s in SIDES])
    assert w.mean() < 1e-3, f"wrist error mean {w.mean() * 1e3:.2f} mm"
    assert np.percentile(w, 99) < 5e-3, f"wrist error p99 {np.percentile(w, 99) * 1e3:.2f} mm"
    assert np.degrees(o.mean()) < 1.0
    assert e["limit_violation"] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("name", SHARED_CLIPS)
def test_hqp_elbow_beats_wrist_only_qp(compiled, name):
    h = recompute(compiled[name, "hqp-nullspace"])
    q = recompute(compiled[name, "qp"])
    eh = np.mean([h[f"{s}_elbow_pos"].mean() for s in SIDES])
    eq = np.mean([q[f"{s}_elbow_pos"].mean() for s in SIDES])
    assert eh < eq


@pytest.mark.slow
def test_file_errors_equal_recomputation(compiled):
    path = compiled["cmu_max_131_03.bvh", "hqp-nullspace"]
    t = read_trajectory(path)
    e = recompute(path)
    for s in SIDES:
        for k in ("wrist_pos", "elbow_pos", "wrist_rot"):
            np.testing.assert_allclose(t[f"ik/errors/{s}_{k}"], e[f"{s}_{k}"], atol=1e-9)
    assert t.summary["frames"] == len(t["ik/q"])


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["mjcf", "urdf"])
def test_unitree_h1_2(shared, tmp_path, variant):
    robot = load_robot(ROOT / "tests" / "robots" / f"unitree_h1_2_{variant}.toml")
    out = tmp_path / "h1.h5"
    c = _compile(robot, ROOT / "mocap" / "ellipse.bvh", out)
    e = recompute(out)
    assert e["limit_violation"] == 0.0
    np.testing.assert_allclose(e["right_wrist_pos"], c.errors["right_wrist_pos"], atol=1e-9)
    assert np.isfinite(c.summary["wrist_pos_err_mean"])


def test_sample_clips_compile(ruina, tmp_path):
    for name in ("box_lift", "ellipse"):
        out = tmp_path / f"{name}.h5"
        c = _compile(ruina, ROOT / "mocap" / f"{name}.bvh", out)
        e = recompute(out)
        w = np.concatenate([e[f"{s}_wrist_pos"] for s in SIDES])
        assert w.mean() < 1e-3 and e["limit_violation"] == 0.0
        assert c.summary["frames"] == c.clip.n_frames
