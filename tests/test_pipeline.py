"""End to end on the shared clips, re-checked independently with Pinocchio from the file alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motionc.compiler import compile_clip, to_trajectory
from motionc.export.trajectory import read_trajectory, write_trajectory
from motionc.robot import load_robot
from motionc.solver.options import SolverOptions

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


def _solver_errors(robot, ref, solver):
    """Errors of `solver` on the default pipeline's targets, from its start (the benchmark's setup)."""
    from motionc.metrics import achieved_poses, tracking_errors
    from motionc.solver.backends import CompiledStepper

    st = CompiledStepper(robot, SolverOptions.from_robot(robot, solver=solver))
    Q = st.run(ref.solution.q_start, ref.targets.packed(), ref.clip.frame_time)
    e = tracking_errors(achieved_poses(st, Q), ref.targets)
    return {k: np.concatenate([e[f"{s}_{k}"] for s in SIDES]) for k in ("wrist_pos", "wrist_rot", "elbow_pos")}


@pytest.mark.slow
@pytest.mark.parametrize("name", SHARED_CLIPS + ["box_lift.bvh", "ellipse.bvh"])
def test_hqp_wrist_no_worse_than_qp_and_elbow_clearly_lower(shared, ruina, name):
    """Issue 6's criterion, as `make bench` measures it: the same targets (elbow errors against the
    retargeted elbow, not the eased one), the same start. "No worse" at a resolution of 0.01 mm for
    the mean, 0.05 mm for the max (mocap itself is good to about 1 mm) and 0.01 deg."""
    clip = (shared / "mocap" / name) if name in SHARED_CLIPS else ROOT / "mocap" / name
    ref = compile_clip(clip, ruina, SolverOptions.from_robot(ruina))
    h, q = _solver_errors(ruina, ref, "hqp-nullspace"), _solver_errors(ruina, ref, "qp")
    for stat, res in ((np.mean, 1e-5), (np.max, 5e-5)):
        assert stat(h["wrist_pos"]) <= stat(q["wrist_pos"]) + res, (stat.__name__, stat(h["wrist_pos"]))
    assert h["wrist_rot"].mean() <= q["wrist_rot"].mean() + np.radians(0.01)
    assert h["elbow_pos"].mean() < 0.5 * q["elbow_pos"].mean()


@pytest.mark.slow
def test_elbow_easing_is_reported_and_errors_stay_against_the_retargeted_elbow(shared, ruina, tmp_path):
    """cmu_iclone_006_15: following its elbow drives the left wrist into its joint limits a few frames
    later; the look-ahead eases those elbow targets, flags the frames (64) and keeps both targets."""
    from motionc.compiler import STATUS_ELBOW_EASED

    c = compile_clip(shared / "mocap" / "cmu_iclone_006_15.bvh", ruina, SolverOptions.from_robot(ruina))
    n = c.summary["frames_elbow_eased"]
    assert n > 0 and int(((c.status & STATUS_ELBOW_EASED) > 0).sum()) == n
    t = read_trajectory(write_trajectory(tmp_path / "e.h5", to_trajectory(c)))
    eased = (t["ik/status"] & STATUS_ELBOW_EASED) > 0
    moved = np.linalg.norm(t["targets/left_elbow_tracked"] - t["targets/left_elbow_pos"], axis=1) > 1e-9
    assert moved.any() and not (moved & ~eased).any()
    e = recompute(tmp_path / "e.h5")  # recompute measures against targets/*_elbow_pos
    np.testing.assert_allclose(t["ik/errors/left_elbow_pos"], e["left_elbow_pos"], atol=1e-9)


def test_compiler_session_builds_once_and_matches_compile_clip(shared, ruina):
    """A `Compiler` session compiles many clips with one workspace and one stepper (and one wrist-only
    QP stepper, built only when wrist first needs it); each clip's result equals `compile_clip`'s."""
    from motionc.compiler import Compiler

    opts = SolverOptions.from_robot(ruina)
    session = Compiler(ruina, opts)
    clips = [shared / "mocap" / "cmu_iclone_006_15.bvh", ROOT / "mocap" / "box_lift.bvh"]
    st = None
    for clip in clips:
        c = session.compile(clip)
        st = st or session.stepper
        assert session.stepper is st
        ref = compile_clip(clip, ruina, opts)
        np.testing.assert_array_equal(c.solution.q, ref.solution.q)
        np.testing.assert_array_equal(c.status, ref.status)
        for s in SIDES:
            np.testing.assert_array_equal(c.targets.tracked_elbow[s], ref.targets.tracked_elbow[s])
    # cmu_iclone_006_15 needs wrist first: the wrist-only stepper was built, once
    assert session._wrist_only is not None and session.wrist_only() is session._wrist_only


@pytest.mark.slow
def test_wrist_first_auto_eases_only_with_collision_avoidance(shared, ruina):
    """`[retarget] wrist_first = "auto"` (the default): without avoidance the global IK pass repairs
    lagging wrists and no elbow target is eased; `true` eases them there as before (cmu_iclone_006_15)."""
    import dataclasses

    clip = shared / "mocap" / "cmu_iclone_006_15.bvh"
    opts = SolverOptions.from_robot(ruina, collision=False)
    assert ruina.config.retarget.wrist_first == "auto"
    c = compile_clip(clip, ruina, opts)
    assert c.summary["frames_elbow_eased"] == 0
    cfg = dataclasses.replace(ruina.config, retarget=dataclasses.replace(ruina.config.retarget, wrist_first=True))
    c = compile_clip(clip, dataclasses.replace(ruina, config=cfg), opts)
    assert c.summary["frames_elbow_eased"] > 0
