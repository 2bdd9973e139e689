"""Symbolic CasADi kinematics against Pinocchio's numeric FK and Jacobians (1e-10, 100 configurations)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from motionc.robot import load_robot
from motionc.robot.kinematics import SymbolicKinematics

TOL = 1e-10


def _check(model: pin.Model, seed: int = 0, n: int = 100) -> float:
    k = SymbolicKinematics(model)
    names = [f.name for f in model.frames][1:]
    F = k.frame_function(names)
    d = model.createData()
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -np.pi)
    hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, np.pi)
    worst = 0.0
    for _ in range(n):
        q = rng.uniform(lo, hi)
        out = F(q)
        pin.framesForwardKinematics(model, d, q)
        pin.computeJointJacobians(model, d, q)
        for i, name in enumerate(names):
            fid = model.getFrameId(name)
            J = pin.getFrameJacobian(model, d, fid, pin.LOCAL_WORLD_ALIGNED)
            worst = max(worst,
                        np.abs(np.asarray(out[3 * i]).ravel() - d.oMf[fid].translation).max(),
                        np.abs(np.asarray(out[3 * i + 1]) - d.oMf[fid].rotation).max(),
                        np.abs(np.asarray(out[3 * i + 2]) - J).max())
    return worst


def test_ruina_full_model(ruina):
    assert ruina.full_model.nq == 18
    assert _check(ruina.full_model) < TOL


def test_ruina_arms(ruina):
    assert ruina.model.nq == 14
    assert _check(ruina.model, seed=1) < TOL


@pytest.mark.parametrize("variant", ["mjcf", "urdf"])
def test_unitree_h1_2(shared, variant):
    robot = load_robot(Path(__file__).parent / "robots" / f"unitree_h1_2_{variant}.toml")
    assert robot.model.nq == 14
    assert _check(robot.model, seed=2) < TOL


def test_a_wrong_kinematics_is_caught(ruina):
    """The comparison bites: shifting one joint placement by 1 um is detected."""
    m = ruina.model.copy()
    m.jointPlacements[3].translation = m.jointPlacements[3].translation + np.array([1e-6, 0, 0])
    k = SymbolicKinematics(m)
    fp = k.frame(ruina.arms["left"].wrist_frame)
    import casadi as ca

    f = ca.Function("f", [k.q], [fp.p])
    d = ruina.model.createData()
    q = ruina.q_calibration
    pin.framesForwardKinematics(ruina.model, d, q)
    ref = d.oMf[ruina.model.getFrameId(ruina.arms["left"].wrist_frame)].translation
    assert np.abs(np.asarray(f(q)).ravel() - ref).max() > TOL
