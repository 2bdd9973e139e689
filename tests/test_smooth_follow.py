"""Under `time-scale` the output follows its reference (issue 13: H1-2 `cmu_mb_01_01` lagged it by up
to 0.39 rad where the IK sat at the wrists' position limits): knots clipped at a limit are held there
at rest, Ruckig's targets use the exact braking distance, and a chase that still lags is slowed down."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_smooth import assert_within_limits

from motionc.robot import JointLimits
from motionc.smooth import MARGIN, brake_distance, clip_knots, smooth
from motionc.smooth_local import LAG_TOL


def lag(s) -> float:
    """Largest |output - reference| (rad) at the reference's knots (their times in the output)."""
    tk = s.knot_time[s.knot_time <= s.time[-1]]
    q = np.array([np.interp(tk, s.time, s.q[:, j]) for j in range(s.q.shape[1])]).T
    return float(np.abs(q - s.samples.Q.evaluate(tk, 0)).max())


def test_brake_distance_is_ruckigs_own_brake():
    """The jerk-limited braking distance equals the excursion of Ruckig's time-optimal brake to rest
    (velocity control) where the joint moves towards the limit, and bounds it otherwise."""
    from ruckig import ControlInterface, InputParameter, Ruckig, Trajectory

    rng = np.random.default_rng(3)
    otg, inp, tr = Ruckig(1), InputParameter(1), Trajectory(1)
    inp.control_interface = ControlInterface.Velocity
    exact = 0
    for _ in range(400):
        A, J = rng.uniform(10, 500), 10 ** rng.uniform(2, 5)
        v, a = rng.uniform(-3, 3), rng.uniform(-A, A)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v], [a]
        inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1e3], [A], [J]
        otg.calculate(inp, tr)
        ex = max(0.0, tr.position_extrema[0].max)
        d = float(brake_distance(np.array([v]), np.array([a]), A, J)[0])
        assert d >= ex - 1e-9 * (1 + ex), (v, a, A, J, d, ex)
        if v > 0:
            assert d <= ex * (1 + 1e-6) + 1e-12, (v, a, A, J, d, ex)
            exact += 1
    assert exact > 150


def test_brake_distance_of_arrays_is_elementwise():
    """Arrays (only the joints moving towards the limit computed) give each element's own result bit for
    bit, 0 where the joint moves away (v <= 0 and a <= 0 after the v < 0, a > 0 case is counted from 0)."""
    rng = np.random.default_rng(5)
    v, a = rng.normal(size=(60, 7)), rng.normal(size=(60, 7)) * 30
    v[::5], a[::4] = 0.0, -0.0
    A, J = rng.uniform(5, 50, 7), rng.uniform(100, 3000, 7)
    d = brake_distance(v, a, A, J)
    one = np.array([[brake_distance(v[i, j:j + 1], a[i, j:j + 1], A[j], J[j])[0] for j in range(7)] for i in range(60)])
    assert d.tobytes() == one.tobytes()
    away = (v <= 0) & (a <= 0)
    assert away.any() and np.all(d[away] == 0) and np.all(d[~away & (v > 0)] > 0)


def test_clipped_knots_rest_inside_the_margin():
    lim = JointLimits(np.array([-0.5, -1.0]), np.array([0.5, 1.0]), np.ones(2), np.ones(2), np.ones(2))
    q = np.array([[0.3, 0.0], [0.6, 0.999], [-0.7, -1.2]])
    v, a = np.full((3, 2), 0.4), np.full((3, 2), -2.0)
    qc, vc, ac = clip_knots(q, v, a, lim)
    assert np.allclose(qc, [[0.3, 0.0], [0.5 - MARGIN, 1 - MARGIN], [-0.5 + MARGIN, -1 + MARGIN]])
    out = np.array([[0, 0], [1, 1], [1, 1]], bool)
    assert np.all(vc[out] == 0) and np.all(ac[out] == 0) and np.all(vc[~out] == 0.4) and np.all(ac[~out] == -2)


def test_a_joint_held_at_its_limit_does_not_drag_the_others():
    """H1-2-like limits (wrist pitch +-0.463 rad, 9 rad/s, 80 rad/s^2, 2000 rad/s^3): one joint's IK sits
    at its position limits (clipped sine), two others move. Before: the clipped knots were Ruckig
    targets off the reference and the synchronised chases lagged by 0.115 rad; now the output is on
    its reference within LAG_TOL, and every limit holds."""
    lim = JointLimits(np.array([-0.463, -2.0, -2.0]), np.array([0.463, 2.0, 2.0]), np.full(3, 9.0),
                      np.full(3, 80.0), np.full(3, 2000.0))
    t = np.arange(0, 8, 1 / 120)
    q = np.stack([np.clip(0.7 * np.sin(2 * np.pi * 0.4 * t), -0.463, 0.463),
                  1.2 * np.sin(2 * np.pi * 0.7 * t + 0.3), 0.8 * np.sin(2 * np.pi * 1.1 * t)], axis=1)
    s = smooth(t, q, lim, 500.0)
    assert_within_limits(s, lim)
    assert lag(s) < LAG_TOL
    assert s.max_deviation < 0.02


@st.composite
def mocap_like(draw):
    """Sums of sines (0.1-1.5 Hz) over 1-4 joints, clipped at random position limits, random limits."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    n, fps = int(rng.integers(1, 5)), float(rng.choice([30, 60, 120]))
    half = rng.uniform(0.3, 2.0, n)
    lim = JointLimits(-half, half, rng.uniform(2, 30, n), rng.uniform(20, 500, n), 10 ** rng.uniform(3, 5, n))
    t = np.arange(0, rng.uniform(2, 5), 1 / fps)
    q = sum(rng.uniform(0.2, 1.0, n) * half * np.sin(2 * np.pi * rng.uniform(0.1, 1.5, n) * t[:, None]
                                                     + rng.uniform(0, 6, n)) for _ in range(3))
    return t, np.clip(q, -half, half), lim


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=mocap_like())
def test_time_scale_follows_its_reference_on_random_clips(case):
    """Time-scale on random mocap-like clips pushed into their position limits: every limit holds and
    the output is on its reference within 2 LAG_TOL at every knot (main before: up to 0.93 rad)."""
    t, q, lim = case
    s = smooth(t, q, lim, 500.0)
    assert_within_limits(s, lim)
    assert lag(s) < 2 * LAG_TOL
