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
    else:
        assert s.time_added >= 0.0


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
