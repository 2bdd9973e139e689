"""Elbow targets: on the robot's swivel circle, and eased only where asked."""

from __future__ import annotations

import numpy as np

from motionc.retarget import ease_elbow_targets, swivel_project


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
