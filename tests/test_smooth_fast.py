"""The fast paths of smoothing (issue 17) against their references: the vectorised smoothing spline
against scipy's `make_smoothing_spline`, the C quintic coefficients against numpy's, and the
kinematic ratios of a subset of segments against those of the whole reference."""

from __future__ import annotations

import numpy as np
import pytest

import motionc.smooth as smooth


@pytest.mark.parametrize("N,lam", [(5, 1e-3), (60, 7.7e-6), (3000, 7.7e-6), (800, 0.3)])
def test_smoothing_spline_is_scipys(N, lam):
    """Value, first and second derivative at the knots (non-uniform, 4 columns) equal to scipy's
    smoothing spline with the same lam, to 1e-8 of their scale."""
    from scipy.interpolate import make_smoothing_spline

    rng = np.random.default_rng(N)
    x = np.cumsum(rng.uniform(0.005, 0.012, N))
    y = np.cumsum(rng.normal(size=(N, 4)) * 0.05, axis=0)
    sp = make_smoothing_spline(x, y, lam=lam)
    got = smooth.smoothing_spline(x, y, lam)
    for k, g in enumerate(got):
        ref = sp(x, k)
        assert np.abs(g - ref).max() <= 1e-8 * np.abs(ref).max(), k
    assert np.abs(got[2][[0, -1]]).max() == 0.0  # natural: no curvature at the ends


def _random_quintic(seed: int, K: int, n: int):
    """(rng, knot times (K + 1,) s with 5-30 ms steps, a random walk of n joints at them (rad), its
    knot velocities and accelerations, the quintic through them), built with the C evaluator when
    there is one; skips the test without a C compiler (smoothing then runs in numpy)."""
    if smooth._c_quintic() is None:
        pytest.skip("no C compiler: smoothing runs in numpy")
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.005, 0.03, K))])
    q = np.cumsum(rng.normal(size=(K + 1, n)), axis=0) * 0.01
    v, a = smooth.knot_derivatives(t, q, False)
    return rng, t, q, v, a, smooth.quintic(t, q, v, a)


def test_quintic_in_c_equals_numpy(monkeypatch, ruina):
    """The C evaluator and segment ratios give numpy's values (sorted and unsorted sample times,
    before the first and after the last knot)."""
    rng, t, q, v, a, Q = _random_quintic(3, 300, ruina.nq)
    ts = np.concatenate([np.linspace(-0.1, t[-1] + 0.1, 5000), rng.uniform(0, t[-1], 500)])
    c_out = Q.evaluate_orders(ts, (0, 1, 2))
    c_ratio = smooth._segment_ratio(Q, ruina.limits)
    monkeypatch.setattr(smooth, "_c_quintic", lambda: None)
    np_out = Q.evaluate_orders(ts, (0, 1, 2))
    for x, y in zip(c_out, np_out, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-11, atol=1e-9)
    np.testing.assert_allclose(c_ratio, smooth._segment_ratio(Q, ruina.limits), rtol=1e-9)
    assert np.all(c_ratio > 0)


def test_c_quintic_coefficients_and_subset_ratios(ruina, monkeypatch):
    """The C coefficients equal numpy's; `_segment_ratio` of a subset of segments equals those
    segments' ratios over the whole reference (C and numpy)."""
    rng, t, q, v, a, Qc = _random_quintic(4, 400, ruina.nq)
    segs = np.sort(rng.choice(400, 57, replace=False))
    full_c = smooth._segment_ratio(Qc, ruina.limits)
    assert np.array_equal(smooth._segment_ratio(Qc, ruina.limits, segs=segs), full_c[segs])
    monkeypatch.setattr(smooth, "_c_quintic", lambda: None)
    Qn = smooth.quintic(t, q, v, a)
    np.testing.assert_allclose(Qc.c, Qn.c, rtol=1e-12, atol=1e-12 * np.abs(Qn.c).max())
    full_n = smooth._segment_ratio(Qn, ruina.limits)
    np.testing.assert_allclose(full_n, full_c, rtol=1e-9)
    np.testing.assert_allclose(smooth._segment_ratio(Qn, ruina.limits, segs=segs), full_n[segs], rtol=1e-12)
