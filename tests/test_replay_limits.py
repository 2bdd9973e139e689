"""The dynamic replay's actuator limits (validate.dynamics.replay) on a one-joint model: what a
position servo's ctrlrange bounds (its set-point), what forcerange and a motor's ctrlrange bound (force)."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

# a Ruina-like wrist: position servo kp 80, kv 3, set-point range = joint range (inheritrange), 30 N m,
# viscous damping 2 N m s/rad: moving fast toward a limit needs force toward it, beyond what kp times the
# distance left to the limit gives
XML = """<mujoco><compiler angle="radian"/><option timestep="0.002" integrator="implicitfast"/>
<worldbody><body name="link"><joint name="j" axis="1 0 0" range="-1.5 1.5" damping="2" armature="0.05"/>
<geom type="capsule" fromto="0 0 0 0 0 -0.1" size="0.03" mass="0.5"/></body></worldbody>
<actuator>{act}</actuator></mujoco>"""
SERVO = '<position joint="j" kp="80" kv="3" {rng} forcerange="-30 30"/>'


def _run(act: str, A: float, w: float, dur: float = 1.5):
    """Replay q_ref = A sin(w t) (rad) through the model's actuator; (tracking error max rad, cut steps,
    tau_ff (S,), Qs, Qds, the drive)."""
    from motionc.validate.dynamics import drive, inverse_dynamics, replay

    m = mujoco.MjModel.from_xml_string(XML.format(act=act))
    d = mujoco.MjData(m)
    t = np.arange(0.0, dur, m.opt.timestep)
    Qs, Qds, Qdds = (np.c_[A * np.sin(w * t)], np.c_[A * w * np.cos(w * t)], np.c_[-A * w * w * np.sin(w * t)])
    qadr, dadr = np.array([0]), np.array([0])
    tau = inverse_dynamics(mujoco, m, d, m.qpos0.copy(), qadr, dadr, Qs, Qds, Qdds)
    dr = drive(mujoco, m, d, m.qpos0.copy(), ["j"], qadr, dadr, {})
    rp = replay(mujoco, m, d, m.qpos0.copy(), qadr, dadr, dr, Qs, Qds, tau, (np.full(1, -30.0), np.full(1, 30.0)))
    return float(np.abs(rp.q - Qs).max()), int(rp.saturated_dof[0]), tau[:, 0], Qs[:, 0], Qds[:, 0], dr


def test_feed_forward_near_a_limit_is_not_a_set_point_cut():
    """A feasible swing to 0.08 rad of the limits at up to 13 rad/s: the force stays inside the
    forcerange and the set-point (q_ref) inside the ctrlrange, so nothing is cut and the servo tracks,
    though the control that carries feed-forward and velocity reference (q_ref + (tau_ff + kv qd_ref) / kp)
    leaves the ctrlrange (before: counted as a cut, the force clipped, 50 mrad of error)."""
    err, cut, tau, q, qd, dr = _run(SERVO.format(rng='inheritrange="1"'), A=1.42, w=9.0)
    folded = q + (tau + dr.kd[0] * qd) / dr.kp[0]
    assert np.abs(tau).max() < 30.0 and np.abs(q).max() <= 1.5  # feasible
    assert np.abs(folded).max() > 1.5 + 0.02  # the case the old rule cut (not vacuous)
    assert cut == 0 and err < 0.005, (cut, err)


def test_set_point_beyond_the_ctrlrange_is_cut():
    """The same swing through a servo whose set-point range is narrower than the motion (+-1.2 rad):
    the steps are counted as cut and the joint cannot follow."""
    err, cut, *_ = _run(SERVO.format(rng='ctrlrange="-1.2 1.2"'), A=1.42, w=9.0)
    assert cut > 50 and err > 0.05, (cut, err)


def test_force_beyond_the_forcerange_is_cut():
    """Twice as fast: the damping alone needs 2 x 25.6 N m > 30: cut and tracking lost, set-point in range."""
    err, cut, tau, *_ = _run(SERVO.format(rng='inheritrange="1"'), A=1.42, w=18.0)
    assert np.abs(tau).max() > 30.0
    assert cut > 0 and err > 0.05, (cut, err)


def test_motor_ctrlrange_bounds_the_force():
    """A torque motor: its ctrlrange is the force; the same feasible swing passes with +-30 and is cut
    with +-8 N m."""
    ok = _run('<motor joint="j" ctrlrange="-30 30"/>', A=1.42, w=9.0)
    low = _run('<motor joint="j" ctrlrange="-8 8"/>', A=1.42, w=9.0)
    assert ok[1] == 0 and ok[0] < 0.005, ok[:2]
    assert low[1] > 50 and low[0] > 0.05, low[:2]
