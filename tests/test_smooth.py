"""Smoothing at the control rate: limits hold in the samples a controller sees."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motionc.compiler import compile_clip
from motionc.smooth import fd_derivatives, smooth
from motionc.solver.options import SolverOptions

from conftest import SHARED_CLIPS

ROOT = Path(__file__).resolve().parent.parent
RTOL = 1e-6


def assert_within_limits(s, lim):
    dt = 1.0 / s.rate
    v, a, j = fd_derivatives(s.q, dt)
    assert np.all(np.abs(v) <= lim.velocity * (1 + RTOL)), (np.abs(v) / lim.velocity).max()
    assert np.all(np.abs(a) <= lim.acceleration * (1 + RTOL)), (np.abs(a) / lim.acceleration).max()
    assert np.all(np.abs(j) <= lim.jerk * (1 + RTOL)), (np.abs(j) / lim.jerk).max()
    assert np.all(s.q >= lim.lower) and np.all(s.q <= lim.upper)
    assert np.allclose(np.diff(s.time), dt)


@pytest.fixture(scope="module")
def ik_solutions(shared, ruina):
    out = {}
    for name in SHARED_CLIPS:
        c = compile_clip(shared / "mocap" / name, ruina, SolverOptions.from_robot(ruina))
        out[name] = (c.keypoints.time, c.solution.q)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", SHARED_CLIPS)
@pytest.mark.parametrize("policy", ["time-scale", "track"])
def test_shared_clips_within_limits(ruina, ik_solutions, name, policy):
    t, q = ik_solutions[name]
    s = smooth(t, q, ruina.limits, 500.0, policy)
    assert_within_limits(s, ruina.limits)
    if policy == "track":
        assert s.time_added == pytest.approx(0.0, abs=2e-3)
    else:  # never faster than the clip (the last sample is on the control grid: up to 1/rate short)
        assert s.time_added >= -1.0 / 500.0


def test_no_active_limit_stays_on_the_ik_solution(ruina):
    """A slow, smooth motion: no limit is active, so the output is the quintic reference, within
    1e-4 rad of the IK solution at every frame (the documented bound is the Savitzky-Golay residual;
    on smooth data it is this small)."""
    t = np.arange(0, 4, 1 / 120)
    mid = (ruina.limits.lower + ruina.limits.upper) / 2
    q = mid + 0.3 * np.sin(2 * np.pi * 0.5 * t)[:, None] * np.linspace(0.2, 1, 14)[None]
    for policy in ("time-scale", "track"):
        s = smooth(t, q, ruina.limits, 500.0, policy)
        assert_within_limits(s, ruina.limits)
        assert s.time_added == pytest.approx(0.0, abs=2e-3)
        assert s.ruckig_fraction == 0.0
        assert s.max_deviation < 1e-4


def test_sample_clip_bound(ruina):
    c = compile_clip(ROOT / "mocap" / "box_lift.bvh", ruina, SolverOptions.from_robot(ruina),
                     smoothing={"policy": "track"})
    assert c.smoothed.max_deviation < 0.015  # docs/smoothing.md: measured 0.011 rad
    assert_within_limits(c.smoothed, ruina.limits)


@pytest.mark.parametrize("policy", ["time-scale", "track"])
def test_one_frame_spike(ruina, policy):
    t = np.arange(0, 3, 1 / 120)
    q = np.tile(ruina.q_calibration, (len(t), 1))
    q[:, 3] = -1.0
    q[180, 3] = -1.0 - np.pi / 2  # a 90-degree spike on the elbow for one frame
    s = smooth(t, q, ruina.limits, 500.0, policy)
    assert_within_limits(s, ruina.limits)
    assert np.isfinite(s.q).all()


def test_rest_ends(ruina):
    t = np.arange(0, 2, 1 / 60)
    mid = (ruina.limits.lower + ruina.limits.upper) / 2
    q = mid + 0.24 * np.sin(2 * np.pi * 0.7 * t)[:, None] * np.ones(14)
    s = smooth(t, q, ruina.limits, 500.0, "track", rest_ends=True)
    assert_within_limits(s, ruina.limits)
    assert np.abs(s.qd[0]).max() < 1e-9 and np.abs(s.qdd[0]).max() < 1e-9
    assert np.abs(s.qd[-1]).max() < 1e-6 and np.abs(s.qdd[-1]).max() < 1e-6


def test_bad_rate(ruina):
    from motionc.errors import MotioncError

    with pytest.raises(MotioncError, match="rate"):
        smooth(np.arange(10) / 60, np.zeros((10, 14)), ruina.limits, -5.0)


# --- no limit is broken anywhere: a property over random limits and clips ----------------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from motionc.robot import JointLimits  # noqa: E402


@st.composite
def clip_and_limits(draw, wide: bool = False):
    """A random clip (random walk, pushed past the position limits: clipped) and random limits; `wide`
    reaches limits few robots have (velocity 1 rad/s, acceleration 10 rad/s^2, jerk 100 rad/s^3)
    and clips no robot can follow (0.3 rad per frame)."""
    n = draw(st.integers(1, 4))
    fps = draw(st.sampled_from([30.0, 60.0, 120.0]))
    N = draw(st.integers(8, 120))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    lower = -rng.uniform(0.2, 2.0, n)
    upper = rng.uniform(0.2, 2.0, n)
    v, a, j = ((1.0, 10.0, 2.0) if wide else (2.0, 20.0, 3.0))
    lim = JointLimits(lower, upper, rng.uniform(v, 30.0, n), rng.uniform(a, 500.0, n), 10.0 ** rng.uniform(j, 5.0, n))
    steps = rng.normal(0.0, draw(st.floats(0.005, 0.3 if wide else 0.1)), (N, n)) * (rng.random((N, n)) < 0.7)
    q = np.cumsum(steps, axis=0) + rng.uniform(lower, upper)
    q = np.clip(q * draw(st.floats(0.5, 3.0)), lower * 1.5, upper * 1.5)
    return np.arange(N) / fps, q, lim


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=clip_and_limits(), rest=st.booleans(), rate=st.sampled_from([250.0, 500.0, 1000.0]))
def test_limits_hold_on_random_clips(case, rest, rate):
    """The default policy (time-scale), robot-like limits: every sample within every limit."""
    t, q, lim = case
    assert_within_limits(smooth(t, q, lim, rate, "time-scale", rest_ends=rest), lim)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=clip_and_limits(wide=True), policy=st.sampled_from(["time-scale", "track"]),
       rest=st.booleans(), rate=st.sampled_from([250.0, 500.0, 1000.0]))
def test_never_a_broken_limit_silently(case, policy, rest, rate):
    """Any policy, any limits: the result is within every limit, or smoothing refuses with a
    one-line error (Community Ruckig plans without position limits: a `track` chase of a reference
    far beyond what the joint can do may not stop in time); never a file that breaks one."""
    from motionc.errors import MotioncError

    t, q, lim = case
    try:
        s = smooth(t, q, lim, rate, policy, rest_ends=rest)
    except MotioncError as exc:
        assert "limits" in str(exc)
        return
    assert_within_limits(s, lim)


def test_position_limit_glitch_is_gone():
    """A joint that rides its position limit with the reference's knots just inside the margin:
    the copied segments end on the reference's own state (H1-2 cmu_max_131_03 had a one-sample jerk
    of 45.9x the limit at the wrist pitch limit before)."""
    t = np.arange(0, 4, 1 / 120)
    lim = JointLimits(np.array([-0.4625]), np.array([0.4625]), np.array([9.0]), np.array([80.0]),
                      np.array([2000.0]))
    q = (0.4625 - 0.0015 + 0.003 * np.sin(2 * np.pi * 0.8 * t) - 0.2 * np.maximum(0, np.sin(0.5 * t)))[:, None]
    for policy in ("time-scale", "track"):
        assert_within_limits(smooth(t, q, lim, 500.0, policy), lim)


def test_joint_forces_within_effort_limits(ruina):
    """With the robot's dynamics and effort limits a fifth of Ruina's, time-scale slows down where
    the forces need it: every sample within the limits (inverse dynamics of the output), which the
    same clip without dynamics breaks."""
    from dataclasses import replace

    from motionc.robot.effort import robot_dynamics

    dyn = robot_dynamics(ruina)
    lim5 = replace(dyn.limits, lower=dyn.limits.lower / 5, upper=dyn.limits.upper / 5)
    dyn5 = replace(dyn, limits=lim5)
    t = np.arange(0, 3, 1 / 120)
    mid = (ruina.limits.lower + ruina.limits.upper) / 2
    q = mid + 0.6 * np.sin(2 * np.pi * 1.2 * t)[:, None] * np.linspace(0.3, 1, 14)[None]
    plain = smooth(t, q, ruina.limits, 500.0)
    tau = dyn.inverse(plain.q, plain.qd, plain.qdd)
    assert (np.abs(tau) / lim5.upper).max() > 1.2  # the clip needs the slow-down
    s = smooth(t, q, ruina.limits, 500.0, dynamics=dyn5)
    assert_within_limits(s, ruina.limits)
    tau = dyn.inverse(s.q, s.qd, s.qdd)
    assert np.allclose(tau, s.tau)
    assert (np.abs(tau) / lim5.upper).max() <= 1.0 and s.peak_torque_ratio <= 1.0
    assert s.time_added > plain.time_added


def test_rest_end_from_a_near_rest_state():
    """A hypothesis case where Community Ruckig failed to plan the rest end (near-rest state back to its
    own position): smoothing ends at rest within every limit."""
    import numpy as np

    from motionc.robot import JointLimits

    t = np.arange(8) / 30.0
    q = np.array([[-0.19179829, -0.18815185], [-0.19761086, -0.18869883], [-0.20072564, -0.1905295],
                  [-0.20208629, -0.1905295], [-0.20105721, -0.18792321], [-0.20137855, -0.18792321],
                  [-0.20137855, -0.18704444], [-0.19911987, -0.18680941]])
    lim = JointLimits(lower=np.array([-1.34653104, -0.68561608]), upper=np.array([0.27375234, 0.22974974]),
                      velocity=np.array([24.7715667, 27.55715616]), acceleration=np.array([311.18517237, 370.15834927]),
                      jerk=np.array([12225.0313901, 74155.75271957]))
    s = smooth(t, q, lim, 250.0, "time-scale", rest_ends=True)
    assert_within_limits(s, lim)
    assert np.allclose(s.qd[-1], 0, atol=1e-9) and np.allclose(s.qdd[-1], 0, atol=1e-6)


@st.composite
def mocap_like(draw):
    """A random mocap-like clip over Ruina's 14 driven joints (three sines per joint, 0.2-3 Hz, up to
    1.2x the joint's half range: pushed past the position limits, plus 2 mrad noise), random
    robot-like kinematic limits and random effort limits from 1.05x the clip's largest gravity force
    (timing can meet those) up to 20 N m more. Returns the seed and the generated arrays."""
    return draw(st.integers(0, 2**31 - 1)), draw(st.sampled_from([60.0, 120.0])), draw(st.integers(20, 150))


@pytest.fixture(scope="module")
def ruina_dynamics(ruina):
    from motionc.robot.effort import robot_dynamics

    return robot_dynamics(ruina)


def _mocap_case(ruina, dyn0, seed, fps, N):
    from dataclasses import replace

    rng = np.random.default_rng(seed)
    n = 14
    lo, hi = ruina.limits.lower, ruina.limits.upper
    lim = JointLimits(lo, hi, rng.uniform(2.0, 30.0, n), rng.uniform(20.0, 500.0, n), 10.0 ** rng.uniform(3.0, 5.0, n))
    t = np.arange(N) / fps
    f, ph, amp = rng.uniform(0.2, 3.0, (3, n)), rng.uniform(0, 2 * np.pi, (3, n)), rng.uniform(0, 1, (3, n))
    x = (amp * np.sin(2 * np.pi * f * t[:, None, None] + ph)).sum(1) / np.maximum(amp.sum(0), 1e-9)
    q = (lo + hi) / 2 + x * (hi - lo) / 2 * rng.uniform(0.3, 1.2) + rng.normal(0, 0.002, (N, n))
    e = np.abs(dyn0.gravity(np.clip(q, lo, hi))).max(axis=0) / 0.9 * 1.05 + rng.uniform(0.5, 20.0, n)
    return t, q, lim, replace(dyn0, limits=replace(dyn0.limits, lower=-e, upper=e)), e


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(case=mocap_like(), rest=st.booleans())
def test_limits_hold_with_dynamics_on_random_clips(ruina, ruina_dynamics, case, rest):
    """time-scale with Ruina's dynamics (Pinocchio RNEA, armature, damping) and random limits: every
    velocity, acceleration, jerk and position limit holds at every sample (finite differences of the
    samples), or smoothing refuses in one line; the forces it reports are the inverse dynamics of the
    samples, recomputed here, and their peak over the effort limits is the one it reports; the
    effort limits (above the clip's gravity, so a timing exists) hold at every sample too."""
    from motionc.errors import MotioncError

    t, q, lim, dyn, e = _mocap_case(ruina, ruina_dynamics, *case)
    try:
        s = smooth(t, q, lim, 500.0, "time-scale", rest_ends=rest, dynamics=dyn)
    except MotioncError as exc:
        assert "\n" not in str(exc) and ("limits" in str(exc) or "Ruckig" in str(exc))
        return
    assert_within_limits(s, lim)
    tau = ruina_dynamics.inverse(s.q, s.qd, s.qdd)
    assert np.allclose(tau, s.tau)
    assert s.peak_torque_ratio == pytest.approx((np.abs(tau) / e).max(), rel=1e-9)
    assert s.static_overload == 0 and s.peak_torque_ratio <= 1.0


def test_time_scale_slows_locally_and_minimally(ruina):
    """One fast burst (0.25 s at twice the velocity limit) in an otherwise slow clip: time-scale adds
    about what the burst needs (its duration once more), and the rest keeps the clip's own timing
    (issue 13: the whole clip was stretched, cmu_mb_01_01 by 41 s of 23)."""
    lim = ruina.limits
    t = np.arange(0, 6, 1 / 120)
    mid = (lim.lower + lim.upper) / 2
    v = np.where((t > 3.0) & (t < 3.25), 2.0 * lim.velocity[3], 0.2)  # elbow speed profile, rad/s
    q = np.tile(mid, (len(t), 1))
    q[:, 3] = mid[3] - 1.0 + np.concatenate([[0.0], np.cumsum(v[:-1] / 120)])
    s = smooth(t, q, lim, 500.0)
    assert_within_limits(s, lim)
    assert 0.2 < s.time_added < 0.6  # minimal: 0.25 s
    d = np.diff(s.knot_time)
    far = (t[:-1] < 2.5) | (t[:-1] > 3.75)
    assert np.allclose(d[far], 1 / 120)  # untouched away from the burst


def test_mocap_noise_is_not_slowed_for(ruina):
    """A slow motion with 1 mrad of frame noise (mocap-like) at 120 fps, well within the limits: the
    reference's jerk is the motion's, so nothing is slowed (per-frame local fits turned such noise
    into jerk far over the limits, and the clip was stretched for it)."""
    t = np.arange(0, 5, 1 / 120)
    mid = (ruina.limits.lower + ruina.limits.upper) / 2
    q = mid + 0.4 * np.sin(2 * np.pi * 0.7 * t)[:, None] * np.linspace(0.3, 1, 14)[None]
    q += np.random.default_rng(0).normal(0.0, 1e-3, q.shape)
    s = smooth(t, q, ruina.limits, 500.0)
    assert_within_limits(s, ruina.limits)
    assert abs(s.time_added) <= 2e-3 and s.ruckig_fraction == 0.0
