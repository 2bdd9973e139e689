"""Dynamics of a trajectory in MuJoCo: required joint forces and a replay through any actuators.

`inverse_dynamics`: `mj_inverse` at each sample with contacts disabled (a contact is the collision
checks' business, not a force the trajectory asks of the joints): the generalised force the joint
actuators must produce, passive forces (damping, springs) accounted for.

`replay`: forward simulation (`mj_step`, the model's timestep and integrator) under the controller a
joint driver runs: feed-forward from inverse dynamics of the reference plus PD,
    tau = tau_ff(q_ref, qd_ref, qdd_ref) + Kp (q_ref - q) + Kd (qd_ref - qd),
applied through the model's actuators wherever a joint has one whose force is affine in its control
(`<position>`, `<motor>`, `<velocity>`, `<general>` with fixed gain: ctrl solved for the force
tau / gear), else, or with `[validation] controller = "generalized"`, as a generalised force
(`qfrc_applied`). The actuators' `forcerange` and `ctrlrange` apply: what they cut is counted as
saturation. A servo's ctrlrange bounds its set-point (the reference position, or velocity for a
velocity servo), not the feed-forward the validator folds into its control: Ruina's wrist servos
(ctrlrange = joint range) at 5 rad/s near a limit carry (tau_ff + kv qd_ref) / kp of 0.3 rad, up to
0.1 rad beyond the range, where q_ref and the force are inside theirs (docs/validation.md).
Gains: `[validation.gains]` (`default = {kp, kd}`, or per joint, N m/rad and N m s/rad),
else a position servo's own kp/kv (in joint space: times gear squared), else the PD acts through the
mass matrix at the current state, tau_fb = M(q) (w^2 e + 2 w e_dot), w = 2 pi `pd_bandwidth_hz`
(10 Hz, at most 0.2 / timestep; critically damped): fixed joint gains sized on one configuration
go unstable under explicit integration wherever a light distal joint's apparent inertia drops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def inverse_dynamics(mj, m, d, qpos0, qadr, dadr, Q, Qd, Qdd) -> np.ndarray:
    """(M, n) generalised forces at the driven dofs for samples (M, n) of q, qd, qdd; contacts and
    joint-limit constraints off (the samples are inside the limits; a limit is not a force to plan on)."""
    saved = m.opt.disableflags
    m.opt.disableflags = saved | mj.mjtDisableBit.mjDSBL_CONTACT | mj.mjtDisableBit.mjDSBL_LIMIT
    out = np.zeros_like(Q)
    try:
        for i in range(len(Q)):
            d.qpos[:] = qpos0
            d.qpos[qadr] = Q[i]
            d.qvel[:] = 0
            d.qvel[dadr] = Qd[i]
            d.qacc[:] = 0
            d.qacc[dadr] = Qdd[i]
            mj.mj_inverse(m, d)
            out[i] = d.qfrc_inverse[dadr]
    finally:
        m.opt.disableflags = saved
    return out


@dataclass
class Drive:
    """How each driven dof is actuated."""

    actuator: np.ndarray  # (n,) driving actuator id, -1: generalised force
    gear: np.ndarray  # (n,)
    kp: np.ndarray  # (n,) N m/rad, joint space (0 where `w` is used)
    kd: np.ndarray  # (n,) N m s/rad
    w: np.ndarray  # (n,) rad/s, PD through the mass matrix (0 where kp/kd are used)
    mode: str  # "actuators", "generalized" or "mixed"
    notes: list[str]


def _affine(m, a: int) -> bool:
    return (m.actuator_dyntype[a] == 0 and m.actuator_gaintype[a] == 0 and m.actuator_biastype[a] in (0, 1)
            and m.actuator_gainprm[a][0] != 0)


def drive(mj, m, d, qpos0, names, qadr, dadr, cfg: dict) -> Drive:
    """The actuator and PD gains of each driven joint (see the module docstring)."""
    n = len(names)
    jid = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, s) for s in names]
    act = np.full(n, -1)
    gear = np.ones(n)
    use_act = cfg.get("controller", "actuators") != "generalized"
    for i, j in enumerate(jid):
        for a in range(m.nu):
            if use_act and m.actuator_trntype[a] == mj.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a][0] == j \
                    and _affine(m, a):
                act[i], gear[i] = a, float(m.actuator_gear[a][0])
                break
    w = min(2 * np.pi * float(cfg.get("pd_bandwidth_hz", 10.0)), 0.2 / m.opt.timestep)
    kp, kd, wv = np.zeros(n), np.zeros(n), np.full(n, w)
    gains = cfg.get("gains", {})
    for i, name in enumerate(names):
        a = act[i]
        if a >= 0 and m.actuator_biastype[a] == 1 and m.actuator_biasprm[a][1] < 0:  # a position servo
            kp[i] = -m.actuator_biasprm[a][1] * gear[i] ** 2
            kd[i] = -m.actuator_biasprm[a][2] * gear[i] ** 2
            wv[i] = 0.0
        g = {**gains.get("default", {}), **gains.get(name, {})}
        if "kp" in g or "kd" in g:
            kp[i], kd[i], wv[i] = float(g.get("kp", kp[i])), float(g.get("kd", kd[i])), 0.0
    notes = []
    if (act < 0).any():
        missing = [names[i] for i in np.flatnonzero(act < 0)]
        if use_act:
            notes.append(f"no affine actuator on {', '.join(missing)}: driven by generalised forces")
    mode = "actuators" if (act >= 0).all() else ("generalized" if (act < 0).all() else "mixed")
    return Drive(act, gear, kp, kd, wv, mode, notes)


@dataclass
class Replay:
    q: np.ndarray  # (S, n) simulated joint positions at the sim steps, rad
    saturated: np.ndarray  # (nu,) steps in which the actuator's force or control was cut
    saturated_dof: np.ndarray  # (n,) steps in which a dof's demanded force was cut


def replay(mj, m, d, qpos0, qadr, dadr, dr: Drive, Qs, Qds, tau_ff, limits) -> Replay:
    """Simulate from the reference's first state; Qs, Qds, tau_ff (S, n) at the model's timestep.
    `limits` (lower, upper) (n,): effort limits of generalised-force dofs (as an actuator would cut).

    Integration is `implicitfast` (unless the model's is `implicit`): a servo's damping is far stiffer
    than an explicit step allows on a light joint (RB-Y1's wrist: kv 400 N m s/rad on 0.011 kg m^2,
    2 ms steps: kv dt / I = 73, explicit Euler needs < 2). Each actuator-driven dof's PD damping `kd`
    is its actuator's velocity bias (integrated implicitly, against the reference's end-of-step
    velocity). The actuator's limits are applied here, not by MuJoCo (whose clamp acts on the
    start-of-step force, before the implicit damping): the drive's torque at the step's start,
    `tau_ff + kp e + kd e_dot`, must be inside the actuator's forcerange and the joint's
    actuatorfrcrange, and the set-point inside the ctrlrange (a servo's q_ref or qd_ref, a motor's
    control, i.e. its force), else the step is saturated and the clipped torque is applied as a constant."""
    saved = (m.opt.integrator, m.actuator_biastype.copy(), m.actuator_biasprm.copy(),
             m.actuator_forcelimited.copy(), m.actuator_ctrllimited.copy(), m.jnt_actfrclimited.copy())
    try:
        return _replay(mj, m, d, qpos0, qadr, dadr, dr, Qs, Qds, tau_ff, limits)
    finally:
        (m.opt.integrator, m.actuator_biastype[:], m.actuator_biasprm[:], m.actuator_forcelimited[:],
         m.actuator_ctrllimited[:], m.jnt_actfrclimited[:]) = saved


def _replay(mj, m, d, qpos0, qadr, dadr, dr: Drive, Qs, Qds, tau_ff, limits) -> Replay:
    on = dr.actuator >= 0
    a_on = dr.actuator[on]
    g = dr.gear[on]
    gain = m.actuator_gainprm[:, 0].copy()
    b0, b1 = m.actuator_biasprm[:, 0].copy(), m.actuator_biasprm[:, 1].copy()
    # what the ctrlrange bounds: a servo's set-point (position if it has a position bias, else velocity
    # if a velocity bias), else (a motor) the control itself, i.e. the force
    servo = m.actuator_biastype[a_on] == mj.mjtBias.mjBIAS_AFFINE
    sp_pos = servo & (b1[a_on] != 0)
    sp_vel = servo & ~sp_pos & (m.actuator_biasprm[a_on, 2] != 0)
    b2m = m.actuator_biasprm[a_on, 2].copy()
    lo_f = np.where(m.actuator_forcelimited, m.actuator_forcerange[:, 0], -np.inf)[a_on]
    hi_f = np.where(m.actuator_forcelimited, m.actuator_forcerange[:, 1], np.inf)[a_on]
    lo_c = np.where(m.actuator_ctrllimited, m.actuator_ctrlrange[:, 0], -np.inf)[a_on]
    hi_c = np.where(m.actuator_ctrllimited, m.actuator_ctrlrange[:, 1], np.inf)[a_on]
    jid = m.dof_jntid[dadr]
    jlo = np.where(m.jnt_actfrclimited[jid], m.jnt_actfrcrange[jid, 0], -np.inf)
    jhi = np.where(m.jnt_actfrclimited[jid], m.jnt_actfrcrange[jid, 1], np.inf)
    jf_lo, jf_hi = np.minimum(jlo[on] / g, jhi[on] / g), np.maximum(jlo[on] / g, jhi[on] / g)  # gear < 0
    lo_f, hi_f = np.maximum(lo_f, jf_lo), np.minimum(hi_f, jf_hi)  # in actuator force units
    if m.opt.integrator != mj.mjtIntegrator.mjINT_IMPLICIT:
        m.opt.integrator = mj.mjtIntegrator.mjINT_IMPLICITFAST
    ikd = np.where(dr.w[on] == 0, dr.kd[on], 0.0)  # PD damping integrated implicitly (fixed gains)
    b2 = -ikd / g**2
    m.actuator_biastype[a_on] = mj.mjtBias.mjBIAS_AFFINE
    m.actuator_forcelimited[a_on] = 0
    m.actuator_ctrllimited[a_on] = 0
    m.jnt_actfrclimited[jid[on]] = 0
    others = np.array([a for a in np.setdiff1d(np.arange(m.nu), a_on) if _affine(m, a)], dtype=int)
    m.actuator_biasprm[others, 2] = 0.0  # other actuators (a velocity servo beside a position one): no force
    mj.mj_resetData(m, d)
    d.qpos[:] = qpos0
    d.qpos[qadr] = Qs[0]
    d.qvel[dadr] = Qds[0]
    mj.mj_forward(m, d)
    n = len(qadr)
    S = len(Qs)
    out = np.empty((S, n))
    sat = np.zeros(m.nu, dtype=int)
    sat_dof = np.zeros(n, dtype=int)
    ct = bool((dr.w > 0).any())
    acc, res = np.zeros(m.nv), np.zeros(m.nv)
    for k in range(S):
        q, qd = d.qpos[qadr], d.qvel[dadr]
        out[k] = q  # the state at the reference's time k
        e, ed = Qs[k] - q, Qds[k] - qd
        tau = tau_ff[k] + dr.kp * e + dr.kd * ed
        if ct:
            acc[dadr] = dr.w**2 * e + 2 * dr.w * ed
            mj.mj_mulM(m, d, res, acc)  # M of the last step's forward pass
            tau += res[dadr]
        if on.any():
            L, V = g * q[on], g * qd[on]
            ctrl = (tau[on] / g - b0[a_on] - b1[a_on] * L - b2 * V) / gain[a_on]  # the drive's command
            sp = np.where(sp_pos, -(b0[a_on] + b1[a_on] * g * Qs[k][on]) / gain[a_on],
                          np.where(sp_vel, -(b0[a_on] + b2m * g * Qds[k][on]) / gain[a_on], ctrl))
            ctrl_c = ctrl + np.clip(sp, lo_c, hi_c) - sp  # the set-point held in its ctrlrange
            force = gain[a_on] * ctrl_c + b0[a_on] + b1[a_on] * L + b2 * V
            cut = (sp < lo_c) | (sp > hi_c) | (force < lo_f) | (force > hi_f)
            # unsaturated: the damping acts against the reference's velocity at the end of the step
            free = ctrl + ikd * (Qds[min(k + 1, S - 1)][on] - Qds[k][on]) / (g * gain[a_on])
            held = (np.clip(force, lo_f, hi_f) - b0[a_on] - b1[a_on] * L) / gain[a_on]  # constant force
            d.ctrl[a_on] = np.where(cut, held, free)
            m.actuator_biasprm[a_on, 2] = np.where(cut, 0.0, b2)
            sat[a_on] += cut
            sat_dof[on] += cut
        if len(others):
            d.ctrl[others] = -(b0[others] + b1[others] * d.actuator_length[others]) / gain[others]
        if (~on).any():
            t = tau[~on]
            cut = (t < limits[0][~on]) | (t > limits[1][~on])
            sat_dof[~on] += cut
            d.qfrc_applied[dadr[~on]] = np.clip(t, limits[0][~on], limits[1][~on])
        mj.mj_step(m, d)
    return Replay(out, sat, sat_dof)
