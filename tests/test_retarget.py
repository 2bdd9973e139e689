"""Elbow targets: on the robot's swivel circle (about the point its upper arm swings about), at the
operator's swivel angle where asked, and eased only where asked."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from motionc import so3
from motionc.retarget import ease_elbow_targets, sphere_fit, swivel_keep, swivel_project


def test_swivel_projection_is_the_nearest_feasible_elbow():
    rng = np.random.default_rng(0)
    L1, L2 = 0.28, 0.25
    sh = np.zeros((200, 3))
    u = rng.normal(size=(200, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    wrist = u * rng.uniform(0.08, 0.52, size=(200, 1))
    elbow = rng.normal(scale=0.3, size=(200, 3))
    e = swivel_project(elbow, sh, wrist, L1, L2)
    np.testing.assert_allclose(np.linalg.norm(e - sh, axis=1), L1, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(wrist - e, axis=1), L2, atol=1e-9)
    # nearest among the circle's points, sampled
    for k in range(0, 200, 20):
        w, d = wrist[k], np.linalg.norm(wrist[k])
        a = (L1**2 - L2**2 + d**2) / (2 * d)
        r = np.sqrt(L1**2 - a**2)
        n = w / d
        x = np.cross(n, [1.0, 0, 0]) if abs(n[0]) < 0.9 else np.cross(n, [0, 1.0, 0])
        x /= np.linalg.norm(x)
        y = np.cross(n, x)
        t = np.linspace(0, 2 * np.pi, 20001)
        circle = a * n + r * (np.cos(t)[:, None] * x + np.sin(t)[:, None] * y)
        best = np.linalg.norm(circle - elbow[k], axis=1).min()
        assert np.linalg.norm(e[k] - elbow[k]) <= best + 1e-6


def test_easing_blends_only_around_flagged_frames():
    N = 100
    elbow, ref = np.zeros((N, 3)), np.ones((N, 3))
    worse = np.zeros(N, dtype=bool)
    worse[50] = True
    out, changed = ease_elbow_targets(elbow, ref, worse, lead=10, ramp=5)
    np.testing.assert_allclose(out[40:53], 1.0)  # fully eased from `lead` before to 2 after
    assert np.all(out[:35] == 0) and np.all(out[58:] == 0)
    assert np.all(np.diff(out[34:41, 0]) >= 0) and changed.sum() == int((out[:, 0] > 0).sum())


def test_sphere_fit_finds_the_centre_the_upper_arm_swings_about():
    """Elbows of a shoulder whose axes meet 60 mm beside the shoulder frame: the fit finds that point
    (and the radius); a cap too small to tell a centre falls back to the given point."""
    rng = np.random.default_rng(1)
    c, R = np.array([0.0, 0.06, 0.01]), 0.33
    v = rng.normal(size=(3000, 3))
    P = c + R * v / np.linalg.norm(v, axis=1, keepdims=True)
    got, r = sphere_fit(P, np.zeros(3))
    np.testing.assert_allclose(got, c, atol=1e-9)
    assert abs(r - R) < 1e-9
    cap = c + R * np.array([0.0, 0.0, -1.0]) + rng.normal(scale=1e-3, size=(500, 3))  # no sphere in noise
    got, r = sphere_fit(cap, c)
    np.testing.assert_array_equal(got, c)


def _arm(rng, n, sh, L1, L2):
    """n random elbow/wrist positions of a spherical shoulder at sh with links L1, L2 (m)."""
    a = rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = rng.normal(size=(n, 3))
    b -= np.sum(b * a, axis=1, keepdims=True) * a * rng.uniform(0.0, 0.9, size=(n, 1))  # bent, never back
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    e = sh + L1 * a
    return e, e + L2 * b


def test_swivel_keep_puts_the_elbow_on_the_circle_at_the_operators_swivel_angle():
    rng = np.random.default_rng(2)
    sh = np.array([0.0, 0.2, 0.4])
    e_h, w_h = _arm(rng, 300, sh, 0.30, 0.27)
    # the same arm for the robot: its elbow is the operator's, exactly
    got = swivel_keep(e_h, np.tile(sh, (300, 1)), w_h, 0.30, e_h, sh, w_h, 0.30, 0.27)
    np.testing.assert_allclose(got, e_h, atol=1e-9)
    # another arm (other proportions, shoulder elsewhere, wrist targets turned by up to 0.5 rad about
    # the shoulder): on the robot's circle, and the elbow's offset from the shoulder-wrist line is the
    # operator's carried by the rotation taking one shoulder-wrist direction onto the other
    c = np.array([0.01, 0.25, 0.35])
    Rw = so3.exp(rng.normal(scale=0.3, size=(300, 3)))
    w = c + np.einsum("nij,nj->ni", Rw, 0.8 * (w_h - sh))
    L1, L2 = 0.36, 0.23
    d = np.linalg.norm(w - c, axis=1)
    ok = (d < L1 + L2) & (d > L1 - L2)
    got = swivel_keep(e_h[ok], np.tile(sh, (ok.sum(), 1)), w_h[ok], 0.30, e_h[ok], c, w[ok], L1, L2)
    np.testing.assert_allclose(np.linalg.norm(got - c, axis=1), L1, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(w[ok] - got, axis=1), L2, atol=1e-9)

    def off(e, s, wr):  # unit offset of the elbow from the shoulder-wrist line, and that line's direction
        u = (wr - s) / np.linalg.norm(wr - s, axis=1, keepdims=True)
        v = (e - s) - np.sum((e - s) * u, axis=1, keepdims=True) * u
        return v / np.linalg.norm(v, axis=1, keepdims=True), u

    vh, uh = off(e_h[ok], sh, w_h[ok])
    vr, ur = off(got, c, w[ok])
    straight = np.linalg.norm(np.cross(e_h[ok] - sh, uh), axis=1) < 0.2 * 0.30  # blended there, by design
    k = np.cross(uh, ur)
    cth = np.sum(uh * ur, axis=1, keepdims=True)
    carried = vh * cth + np.cross(k, vh) + k * np.sum(k * vh, axis=1, keepdims=True) / (1 + cth)
    assert (~straight).sum() > 100
    np.testing.assert_allclose(vr[~straight], carried[~straight], atol=1e-9)


def test_the_swivel_circle_holds_for_a_real_arm_with_offset_shoulder_axes(shared):
    """H1-2's shoulder axes do not meet at its shoulder frame: about the shoulder frame, the circle of
    elbows for a wrist position misses the real elbow by centimetres; about the fitted centre
    (`ArmWorkspace.elbow_centre`), by millimetres. Real configurations, Pinocchio's FK."""
    import pinocchio as pin

    from motionc.retarget import robot_workspace
    from motionc.robot import load_robot
    from motionc.robot.model import _quiet_stderr

    with _quiet_stderr():
        robot = load_robot(Path(__file__).parent / "robots" / "unitree_h1_2_mjcf.toml")
    ws = robot_workspace(robot)["left"]
    m, d = robot.model, robot.model.createData()
    arm = robot.arms["left"]
    ids = [m.getFrameId(f) for f in (robot.root_frame, arm.elbow_frame, arm.wrist_frame)]
    rng = np.random.default_rng(3)
    E, W = [], []
    for q in rng.uniform(robot.limits.lower, robot.limits.upper, size=(300, robot.nq)):
        pin.framesForwardKinematics(m, d, q)
        root = d.oMf[ids[0]]
        E.append(root.actInv(d.oMf[ids[1]].translation))
        W.append(root.actInv(d.oMf[ids[2]].translation))
    E, W = np.array(E), np.array(W)
    fitted = np.linalg.norm(swivel_project(E, ws.elbow_centre, W, ws.upper_arm, ws.forearm) - E, axis=1)
    r0 = float(np.linalg.norm(E - ws.shoulder, axis=1).mean())
    frame = np.linalg.norm(swivel_project(E, ws.shoulder, W, r0, ws.forearm) - E, axis=1)
    assert np.linalg.norm(ws.elbow_centre - ws.shoulder) > 0.03
    assert fitted.mean() < 0.01 and fitted.mean() < 0.3 * frame.mean(), (fitted.mean(), frame.mean())


def test_scales_fitted_to_the_reachable_volume_with_the_box_clamp_too(shared, ruina):
    """`fit_scales` (default) with `reachable_volume = false` (Ruina's box clamp): eq. 3's scales
    shrink until at most `max_outside` of the mapped wrists lie outside the sampled reachable volume;
    without it, cmu_iclone_006_15 maps far more of them outside (which the box then clamps)."""
    import dataclasses

    from motionc.retarget import FIT_TOL, inside, retarget, robot_workspace
    from motionc.sources import load_keypoints

    kp = load_keypoints(shared / "mocap" / "cmu_iclone_006_15.bvh").keypoints
    ws = robot_workspace(ruina)
    rc = ruina.config.retarget
    assert rc.fit_scales and not rc.reachable_volume

    def outside(fit):
        cfg = dataclasses.replace(ruina.config, retarget=dataclasses.replace(rc, fit_scales=fit))
        t = retarget(kp, dataclasses.replace(ruina, config=cfg), ws)
        out = {}
        for s in ("left", "right"):
            P, w = t.wrist_pos_mapped[s], ws[s]
            r = np.linalg.norm(P - w.shoulder, axis=1)
            out[s] = float(np.mean(~inside(P, w.volume) | (r < w.reach_min - FIT_TOL) | (r > w.reach_max + FIT_TOL)))
        return out

    fitted, plain = outside(True), outside(False)
    assert all(v <= rc.max_outside for v in fitted.values()), fitted
    assert max(plain.values()) > 2 * rc.max_outside, plain
