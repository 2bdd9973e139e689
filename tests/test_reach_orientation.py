"""Orientation targets projected into the reachable set (motionc.solver.reach_orientation, issue 18)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from motionc import so3
from motionc.solver.reach_orientation import blend_weights, position_first, slerp_towards


def test_position_first_splits_the_pose_level_only():
    assert position_first((("wrist_position", "wrist_orientation"), ("elbow_position",))) == \
        (("wrist_position",), ("wrist_orientation", "elbow_position"))
    assert position_first((("wrist_orientation", "wrist_position", "elbow_position"),)) == \
        (("wrist_position",), ("wrist_orientation", "elbow_position"))
    assert position_first((("wrist_position", "wrist_orientation"),)) == (("wrist_position",), ("wrist_orientation",))
    assert position_first((("wrist_position",), ("wrist_orientation",), ("elbow_position",))) is None
    assert position_first((("wrist_position",), ("wrist_orientation", "elbow_position"))) is None


def test_blend_weights_and_geodesic_blend():
    mask = np.zeros(40, dtype=bool)
    mask[15:18] = True
    w = blend_weights(mask, 5)
    assert np.all(w[mask] == 1.0) and np.all(w[:11] == 0.0) and np.all(w[23:] == 0.0)
    assert np.all(np.diff(w[10:16]) > 0) and np.all(np.diff(w[17:23]) < 0)  # ramps, no step
    assert not blend_weights(np.zeros(5, dtype=bool), 5).any()
    rng = np.random.default_rng(0)
    Ra, Rb = so3.exp(rng.normal(size=(6, 3))), so3.exp(rng.normal(size=(6, 3)))
    ang = so3.angle_between(Ra, Rb)
    assert np.allclose(slerp_towards(Ra, Rb, np.zeros(6)), Ra)
    assert np.allclose(slerp_towards(Ra, Rb, np.ones(6)), Rb, atol=1e-9)
    half = slerp_towards(Ra, Rb, np.full(6, 0.5))
    assert np.allclose(so3.angle_between(Ra, half), ang / 2) and np.allclose(so3.angle_between(half, Rb), ang / 2)


@pytest.mark.slow
def test_rby1_iclone_reaches_its_mapped_wrists_with_projection(shared, tmp_path):
    """RB-Y1 (robot init, unedited) on cmu_iclone_006_15: with the pose on level 1 its hand orientations
    cost the wrist positions (frames more than 50 mm from the mapped target: over a fifth before the
    reachability pass searched the lower levels' branches too, 2 % since); with the orientation
    projected, at most 10 %, fewer frames unreachable, the wrists nearer the mapped targets (mean),
    the tracked wrists reached (file re-checked with Pinocchio alone), no joint limit violated, the
    projected frames flagged in /ik/status."""
    from motionc.compiler import compile_clip, to_trajectory
    from motionc.export.trajectory import write_trajectory
    from motionc.robot import load_robot
    from motionc.robot.onboard import init_robot
    from motionc.solver.options import SolverOptions
    from tests.recompute import recompute

    init_robot(shared / "robots" / "rainbow_rby1" / "rby1a_1.2_nomesh.xml", tmp_path / "rby1")
    robot = load_robot(tmp_path / "rby1")
    assert robot.config.retarget.project_orientation
    clip = shared / "mocap" / "cmu_iclone_006_15.bvh"
    opts = SolverOptions.from_robot(robot)
    off_cfg = dataclasses.replace(robot.config, retarget=dataclasses.replace(robot.config.retarget,
                                                                             project_orientation=False))
    off = compile_clip(clip, dataclasses.replace(robot, config=off_cfg), opts).summary
    c = compile_clip(clip, robot, opts)
    on = c.summary
    assert off["frames_orientation_projected"] == 0 and off["fraction_far_from_mapped"] > 0.0, off
    assert on["frames_orientation_projected"] > 0 and on["fraction_far_from_mapped"] <= 0.10, on
    assert on["wrist_pos_err_mapped_mean"] < off["wrist_pos_err_mapped_mean"]
    assert on["frames_unreachable"] < off["frames_unreachable"]
    r = recompute(write_trajectory(tmp_path / "on.h5", to_trajectory(c)))
    for s in ("left", "right"):
        assert r[f"{s}_wrist_pos"].max() < 2e-3
    assert r["limit_violation"] <= 1e-9
    assert ((c.status & 2) > 0).sum() >= on["frames_orientation_projected"]


def test_projection_runs_with_hierarchical_solvers_and_a_pose_level_only(ruina):
    """`Compiler.position_first`: the stepper of the split levels for hqp-* on the paper's levels; none
    for the single-QP baselines (qp, wqp) nor for levels that already put the position first."""
    from motionc.compiler import Compiler
    from motionc.solver.options import SolverOptions

    three = (("wrist_position",), ("wrist_orientation",), ("elbow_position",))
    for solver in ("qp", "wqp"):
        assert Compiler(ruina, SolverOptions.from_robot(ruina, solver=solver), "interpreted").position_first() is None
    assert Compiler(ruina, SolverOptions.from_robot(ruina, levels=three), "interpreted").position_first() is None
    st = Compiler(ruina, SolverOptions.from_robot(ruina, solver="hqp-original"), "interpreted").position_first()
    assert st is not None and st.opts.solver == "hqp-nullspace"
    assert st.opts.levels == (("wrist_position",), ("wrist_orientation", "elbow_position"))


def test_projection_takes_the_position_first_branch_search_where_the_tracker_sticks(ruina):
    """`project`'s position-first motion: the tracker alone follows one branch and, from the
    calibration pose, misses wrist positions that configurations inside the limits reach (targets:
    the poses of 3 random configurations, 40 frames each, with random orientations no configuration
    reaches there); repaired by the global IK (`global_ik.repair_lower` on position errors) it reaches
    far more of them, inside the limits, and only frames it reaches get a projected orientation."""
    from motionc.metrics import achieved_poses
    from motionc.retarget import RobotTargets
    from motionc.robot import SIDES
    from motionc.solver.backends import stepper
    from motionc.solver.options import SolverOptions
    from motionc.solver.reach_orientation import project

    opts = SolverOptions.from_robot(ruina, collision=False)
    st_pos = stepper(ruina, dataclasses.replace(opts, solver="hqp-nullspace", levels=position_first(opts.levels)))
    rng = np.random.default_rng(3)
    lo, hi = ruina.limits.lower, ruina.limits.upper
    N = 120
    ach = achieved_poses(st_pos, np.repeat(rng.uniform(lo, hi, (3, ruina.nq)), 40, axis=0))
    no = np.zeros(N, dtype=bool)
    tg = RobotTargets({s: ach[f"{s}_wrist_pos"] for s in SIDES}, {s: so3.exp(rng.normal(size=(N, 3))) for s in SIDES},
                      {s: ach[f"{s}_elbow_pos"] for s in SIDES}, no, no, no)
    lagging = {f"{s}_wrist_pos": np.zeros((N, 3)) for s in SIDES}  # the compile's wrists: off everywhere
    tol = ruina.config.retarget.reach_tol
    reached = {}
    for g in (False, True):
        out, projected, Qp, _ = project(st_pos, tg, ruina.q_calibration, lagging, 1 / 60, tol, global_=g)
        r = achieved_poses(st_pos, Qp)
        e = {s: np.linalg.norm(r[f"{s}_wrist_pos"] - tg.wrist_pos[s], axis=1) for s in SIDES}
        reached[g] = int(np.sum(np.maximum(*e.values()) <= tol))
        assert np.all((Qp >= lo - 1e-9) & (Qp <= hi + 1e-9))
        assert np.all(projected <= np.any([e[s] <= tol for s in SIDES], axis=0))  # projected: a side reached
        for s in SIDES:  # a reached side's orientation target is the one reached
            k = e[s] <= tol
            assert np.allclose(so3.angle_between(out.wrist_rot[s][k], r[f"{s}_wrist_rot"][k]), 0.0, atol=1e-6)
    assert reached[True] >= reached[False] + N // 5, reached  # measured: 90 against 53 of 120
