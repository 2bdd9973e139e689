"""Verification rounds local to what changed (motionc/smooth_local.py, issue 17) against the same
work over the whole clip: a windowed re-follow gives the samples a whole-clip follow gives, a
re-warp moves the knots after a changed stretch by whole samples, and smoothing with local rounds
keeps every limit and never needs its whole-clip fallback."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import motionc.smooth as sm
import motionc.smooth_local as smooth_local
from motionc.robot import JointLimits
from motionc.smooth_local import Round, first_sample, refollow

RATE = 500.0
DT = 1.0 / RATE


@pytest.fixture(scope="module")
def dyn(ruina):
    from motionc.robot.effort import robot_dynamics

    return robot_dynamics(ruina)


def _clip(ruina, seed: int, N: int = 480, fps: float = 120.0):
    """A clip over Ruina's 14 joints (three slow sines each, 2 mrad noise, two fast bursts at 1.5 s
    and 2.8 s) and 0.3x Ruina's kinematic limits: the reference breaks them in places, Ruckig
    chases, and the follower is back on the reference in between."""
    rng = np.random.default_rng(seed)
    n = 14
    L = ruina.limits
    lo, hi = L.lower, L.upper
    lim = JointLimits(lo, hi, 0.3 * L.velocity, 0.3 * L.acceleration, 0.3 * L.jerk)
    t = np.arange(N) / fps
    f, ph, amp = rng.uniform(0.1, 0.6, (3, n)), rng.uniform(0, 2 * np.pi, (3, n)), rng.uniform(0, 1, (3, n))
    x = (amp * np.sin(2 * np.pi * f * t[:, None, None] + ph)).sum(1) / np.maximum(amp.sum(0), 1e-9)
    q = (lo + hi) / 2 + x * (hi - lo) / 4 + rng.normal(0, 0.002, (N, n))
    for tb in (1.5, 2.8):
        q += np.exp(-((t - tb) / 0.05) ** 2)[:, None] * 0.3 * rng.uniform(0.5, 1, n)
    qk, v, a = sm.spline_knots(t, q, 0.1, False)
    return t, np.clip(qk, lo, hi), v, a, lim


def _whole(Q, lim, margin, force, seg_scale, acc_seg, dyn):
    M = int(np.floor(Q.t[-1] * RATE + 1e-9)) + 1
    ratio = sm._segment_ratio(Q, lim)
    S, planned, onref = sm._follow(Q, np.arange(M) * DT, lim, False, margin, force, 1.0, 1.0, seg_scale, ratio,
                                   acc_seg, None)
    bad, tratio, _, _ = sm._violations(S, DT, lim, dyn)
    return S, Round(Q.t, M, S.idx, S.over, S.extra, planned, onref, bad, tratio), ratio


def _assert_same(S1, r1, S2, r2):
    assert len(S1) == len(S2) and r1.M == r2.M
    np.testing.assert_array_equal(r1.planned, r2.planned)
    np.testing.assert_array_equal(r1.onref, r2.onref)
    np.testing.assert_array_equal(r1.bad, r2.bad)
    for x, y in zip(S1.rows(0, len(S1)), S2.rows(0, len(S2)), strict=True):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(r1.tratio, r2.tratio, rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_windowed_refollow_is_the_whole_clip_follow(ruina, dyn, seed):
    """Segments forced to Ruckig and segments planned gentler (per joint) in two places: re-following
    only the windows around them gives, sample for sample, what following the whole clip gives."""
    t, qk, v, a, lim = _clip(ruina, seed)
    Q = sm.quintic(t, qk, v, a)
    K, n = len(t) - 1, qk.shape[1]
    margin, force, seg_scale = np.full(n, 0.002), np.zeros(K, bool), np.ones(K)
    S0, r0, ratio = _whole(Q, lim, margin, force, seg_scale, None, dyn)
    assert r0.planned.any() and r0.onref.any()  # the case exercises Ruckig and the reference
    force2, acc_seg = force.copy(), np.ones((K, n))
    force2[60:64] = True  # on the reference there
    acc_seg[300:303, 2] = 0.5  # in a chase
    dirty = (force2 != force) | np.any(acc_seg < 1, axis=1)
    S1, r1, _ = _whole(Q, lim, margin, force2, seg_scale, acc_seg, dyn)
    S2, r2, _, _ = refollow(r0, Q, ratio, dirty, DT, RATE, lim, False, margin, force2, seg_scale, acc_seg, None, dyn)
    _assert_same(S1, r1, S2, r2)
    assert not np.array_equal(r1.planned, r0.planned) or len(S1.idx) != len(S0.idx)  # it did change something


def test_rewarp_moves_later_knots_by_whole_samples(ruina, dyn):
    """A slow-down grown on a few segments: the warp rounds the time the changed stretch adds up to
    whole samples, so every knot after it keeps its phase on the sample grid and the windowed
    re-follow equals a whole-clip follow of the new reference; the knots before it do not move."""
    t, qk, v, a, lim = _clip(ruina, 5, N=600)
    K, n = len(t) - 1, qk.shape[1]
    state: dict = {}
    need = np.ones(K)
    need[50:60] = 1.3
    args = (t, qk, v, a)
    t1, Q1, need1, ratio1, _ = sm._warp(*args, need, lim, 0.1, 1 / 120, state=state)
    Q1 = sm.Quintic(t=Q1.t.copy(), c=Q1.c.copy())
    margin, force, seg_scale = np.full(n, 0.002), np.zeros(K, bool), np.ones(K)
    M = int(np.floor(t1[-1] * RATE + 1e-9)) + 1
    S0, p0, o0 = sm._follow(Q1, np.arange(M) * DT, lim, False, margin, force, 1.0, 1.0, seg_scale, ratio1)
    b0, r0, _, _ = sm._violations(S0, DT, lim, dyn)
    prev = Round(t1, M, S0.idx, S0.over, S0.extra, p0, o0, b0, r0)
    need2 = need1.copy()
    need2[300:305] *= 1.2
    t2, Q2, _, ratio2, segs = sm._warp(*args, need2, lim, 0.1, 1 / 120, state=state, round_dt=DT)
    assert segs.size and segs.min() > 200 and segs.max() < 400  # only around the change
    before, after = np.arange(K + 1) < segs.min(), np.arange(K + 1) > segs.max() + 1
    np.testing.assert_array_equal(t2[before], t1[before])
    shift = (t2[after] - t1[after]) / DT
    assert np.allclose(shift, np.round(shift), atol=1e-6) and 1 <= np.round(shift[0]) <= 1 + np.ceil(
        (t2[after][0] - t1[after][0]) / DT)
    dirty = np.zeros(K, bool)
    dirty[segs] = True
    S2, r2, _, _ = refollow(prev, Q2, ratio2, dirty, DT, RATE, lim, False, margin, force, seg_scale, None, None, dyn)
    M2 = int(np.floor(t2[-1] * RATE + 1e-9)) + 1
    S1, p1, o1 = sm._follow(Q2, np.arange(M2) * DT, lim, False, margin, force, 1.0, 1.0, seg_scale, ratio2)
    b1, tr1, _, _ = sm._violations(S1, DT, lim, dyn)
    _assert_same(S1, Round(t2, M2, S1.idx, S1.over, S1.extra, p1, o1, b1, tr1), S2, r2)


def test_first_sample_is_searchsorted():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(0, 50, 2000), np.arange(0, 2000) * DT])
    ts = np.arange(int(60 * RATE)) * DT
    np.testing.assert_array_equal(first_sample(x, DT), np.searchsorted(ts, x))


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), rest=st.booleans())
def test_local_rounds_keep_every_limit_without_the_fallback(ruina, dyn, monkeypatch, seed, rest):
    """time-scale with Ruina's dynamics on random clips whose forces and kinematics need several
    rounds: with local rounds every velocity, acceleration, jerk and position limit holds at every
    sample (recomputed here from the samples), the forces reported are the samples' inverse
    dynamics, the kept /tau and peak ratios are those of the samples, and the whole-clip check at
    the end never disagrees with the windows' (the fallback to whole-clip rounds is not taken)."""
    from motionc.errors import MotioncError

    def no_fallback(*a, **k):
        raise AssertionError("local rounds fell back to whole-clip rounds")

    monkeypatch.setattr(smooth_local, "full_rounds", no_fallback)
    t, q, v, a, lim = _clip(ruina, seed, N=360)
    e = np.abs(dyn.gravity(q)).max(axis=0) / 0.9 * 1.05 + np.random.default_rng(seed).uniform(0.5, 20.0, 14)
    d = replace(dyn, limits=replace(dyn.limits, lower=-e, upper=e))
    try:
        s = sm.smooth(t, q, lim, RATE, "time-scale", rest_ends=rest, dynamics=d)
    except MotioncError as exc:
        assert "\n" not in str(exc) and ("limits" in str(exc) or "Ruckig" in str(exc))
        return
    vv, aa, jj = sm.fd_derivatives(s.q, DT)
    for x, lk in ((vv, lim.velocity), (aa, lim.acceleration), (jj, lim.jerk)):
        assert np.all(np.abs(x) <= lk * (1 + 1e-6))
    assert np.all(s.q >= lim.lower) and np.all(s.q <= lim.upper)
    tau = dyn.inverse(s.q, s.qd, s.qdd)
    assert s.peak_torque_ratio == pytest.approx((np.abs(tau) / e).max(), rel=1e-9)
    if s.kept is not None:
        np.testing.assert_array_equal(s.kept["tau"], tau.astype(np.float32))
        assert tuple(s.kept["peaks"]) == sm.peak_ratios(s.q, DT, lim)


def test_later_rounds_reverify_only_what_is_still_wrong(ruina, dyn, monkeypatch):
    """A 3 s stretch whose forces need several rounds, then 30 s of holding still: after the first
    check over the whole clip, each round re-verifies a few hundred samples around the stretch (not
    the 18k of the clip), and the result is checked over the whole clip once more at the end."""
    calls = []
    real = sm._violations

    def counted(S, dt, lim, d, lo=0, hi=None, keep=None):
        out = real(S, dt, lim, d, lo, hi, keep)
        calls.append((len(out[0]), len(S)))
        return out

    monkeypatch.setattr(sm, "_violations", counted)
    t, q, _, _, lim = _clip(ruina, 0, N=360)
    q = np.concatenate([q, np.repeat(q[-1:], 3600, axis=0)])
    t = np.arange(len(q)) / 120.0
    e = np.abs(dyn.gravity(q)).max(axis=0) / 0.9 * 1.05 + np.random.default_rng(0).uniform(0.5, 20.0, 14)
    s = sm.smooth(t, q, lim, RATE, dynamics=replace(dyn, limits=replace(dyn.limits, lower=-e, upper=e)))
    assert s.repairs >= 3 and len(calls) >= 4  # (a round with nothing changed verifies nothing)
    assert calls[0][0] == calls[0][1] and calls[-1][0] == calls[-1][1] == len(s.samples)  # whole, first and last
    assert all(n < 0.05 * L for n, L in calls[1:-1])  # the rounds between: windows only
    vv, aa, jj = sm.fd_derivatives(s.q, DT)
    for x, lk in ((vv, lim.velocity), (aa, lim.acceleration), (jj, lim.jerk)):
        assert np.all(np.abs(x) <= lk * (1 + 1e-6))
    assert np.all(np.abs(dyn.inverse(s.q, s.qd, s.qdd)) <= e * (1 + 1e-9))
