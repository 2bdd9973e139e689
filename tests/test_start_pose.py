"""The clip's start pose (motionc.solver.tracking.start_pose) and what it decides on RB-Y1."""

from __future__ import annotations

import numpy as np
import pytest

from motionc import layout
from motionc.metrics import achieved_poses
from motionc.robot import SIDES
from motionc.solver.backends import stepper
from motionc.solver.options import SolverOptions
from motionc.solver.tracking import start_pose


def _targets(st, Q: np.ndarray) -> np.ndarray:
    """(len(Q), 30) task targets reached by configurations Q (reachable by construction)."""
    ach = achieved_poses(st, Q)
    return layout.pack({s: ach[f"{s}_wrist_pos"] for s in SIDES}, {s: ach[f"{s}_wrist_rot"] for s in SIDES},
                       {s: ach[f"{s}_elbow_pos"] for s in SIDES})


@pytest.mark.slow
def test_rby1_hqp_wrist_no_worse_than_the_wrist_only_qp(shared, tmp_path):
    """RB-Y1 (robot init, unedited) on cmu_mb_01_01: the HQP's whole compile lands its wrists as near
    the mapped targets (eq. 2) as the wrist-only QP's (mean over both wrists and all frames; it was
    1.91 against 0.30 mm when the HQP's start left its left arm in a branch that lagged on 2574 of
    2751 frames and the reachability pass's ramps out of it missed by up to 254 mm), with at most
    half the QP's elbow error and few frames out of reach (docs/benchmarks.md)."""
    from motionc.compiler import compile_clip
    from motionc.robot import load_robot
    from motionc.robot.onboard import init_robot

    init_robot(shared / "robots" / "rainbow_rby1" / "rby1a_1.2_nomesh.xml", tmp_path / "rby1")
    robot = load_robot(tmp_path / "rby1")
    clip = shared / "mocap" / "cmu_mb_01_01.bvh"
    opts = SolverOptions.from_robot(robot)
    h = compile_clip(clip, robot, opts).summary
    q = compile_clip(clip, robot, opts.wrist_only()).summary
    assert h["wrist_pos_err_mapped_mean"] <= q["wrist_pos_err_mapped_mean"], (h, q)
    assert h["elbow_pos_err_mean"] <= 0.5 * q["elbow_pos_err_mean"], (h, q)
    assert h["frames_unreachable"] <= 0.05 * h["frames"] and h["fraction_far_from_mapped"] <= 0.01, h
    assert h["wrist_pos_err_mean"] < 1e-3 and h["wrist_pos_err_max"] < 20e-3, h


def test_start_clear_of_the_collision_pairs_when_one_is(ruina):
    """Given a clearance function, the start is one it counts as clear when any start is: here a
    made-up one that calls every configuration touching whose left shoulder joint is within 0.05 rad
    of the start chosen without it; with none clear (every configuration touching), the choice is
    the one without clearance."""
    st = stepper(ruina, SolverOptions.from_robot(ruina))
    rng = np.random.default_rng(5)
    lo, hi = ruina.limits.lower, ruina.limits.upper
    t = _targets(st, rng.uniform(lo + 0.2 * (hi - lo), lo + 0.8 * (hi - lo), (1, ruina.nq)))[0]
    q_free, _ = start_pose(st, t)
    j = int(ruina.arm_indices("left")[0])

    def clearance(Q):
        return np.where(np.abs(np.atleast_2d(Q)[:, j] - q_free[j]) < 0.05, -0.01, 0.01)

    q, err = start_pose(st, t, clearance=clearance)
    assert clearance(q[None])[0] > 0, (q[j], q_free[j])
    assert np.isfinite(err)
    q_none, _ = start_pose(st, t, clearance=lambda Q: np.full(len(np.atleast_2d(Q)), -0.01))
    assert np.array_equal(q_none, q_free)
