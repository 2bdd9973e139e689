"""Effort limits as a guarantee (issue 13): after the bounded search, a uniform slow-down by the exact
factor brings every sample within the effort limits, or, where gravity alone exceeds a limit, the
compile says so (summary, notes, file attributes) and validation fails force_limits. Also the fast
split of the inverse dynamics (`Dynamics.split`, one C pass) against Pinocchio's rnea."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from unittest import mock

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import motionc.smooth as smooth_mod
from motionc.robot import JointLimits
from motionc.robot.effort import robot_dynamics
from motionc.smooth import first_root, smooth

ROOT = Path(__file__).resolve().parent.parent
RTOL = 1e-6


@pytest.fixture(scope="module")
def ruina_dyn(ruina):
    return robot_dynamics(ruina)


def _kinematic_ok(s, lim):
    """Finite differences of the samples within the velocity, acceleration and jerk limits, and every
    sample inside the position limits (what a controller sees)."""
    dt = 1.0 / s.rate
    q = s.q
    v, a, j = (np.diff(q, n=k, axis=0) / dt**k for k in (1, 2, 3))
    assert np.all(np.abs(v) <= lim.velocity * (1 + RTOL)), (np.abs(v) / lim.velocity).max()
    assert np.all(np.abs(a) <= lim.acceleration * (1 + RTOL)), (np.abs(a) / lim.acceleration).max()
    assert np.all(np.abs(j) <= lim.jerk * (1 + RTOL)), (np.abs(j) / lim.jerk).max()
    assert np.all(q >= lim.lower) and np.all(q <= lim.upper)


def _case(ruina, dyn0, seed: int, N: int, gravity_share: float, extra: tuple[float, float]):
    """A mocap-like clip over Ruina's 14 joints (three sines per joint, past the position limits,
    2 mrad noise), random kinematic limits, and effort limits of `gravity_share` x the clip's largest
    gravity force per joint plus a random 'extra' N m."""
    rng = np.random.default_rng(seed)
    n = 14
    lo, hi = ruina.limits.lower, ruina.limits.upper
    lim = JointLimits(lo, hi, rng.uniform(2.0, 30.0, n), rng.uniform(20.0, 500.0, n), 10.0 ** rng.uniform(3.0, 5.0, n))
    t = np.arange(N) / 120.0
    f, ph, amp = rng.uniform(0.2, 3.0, (3, n)), rng.uniform(0, 2 * np.pi, (3, n)), rng.uniform(0, 1, (3, n))
    x = (amp * np.sin(2 * np.pi * f * t[:, None, None] + ph)).sum(1) / np.maximum(amp.sum(0), 1e-9)
    q = (lo + hi) / 2 + x * (hi - lo) / 2 * rng.uniform(0.3, 1.2) + rng.normal(0, 0.002, (N, n))
    e = np.abs(dyn0.gravity(np.clip(q, lo, hi))).max(axis=0) * gravity_share + rng.uniform(*extra, n)
    return t, q, lim, replace(dyn0, limits=replace(dyn0.limits, lower=-e, upper=e)), e


def test_split_is_pinocchios_rnea(ruina, ruina_dyn):
    """g + b x + c x^2 (one fused C pass, damping analytic) equals pin.rnea + damping at the scaled
    state (q, x qd, x^2 qdd) for random states and x, and g is pin.rnea(q, 0, 0): to 1e-9 of the
    force scale; the Pinocchio fallback splits the same."""
    rng = np.random.default_rng(11)
    m = ruina.model
    data = m.createData()
    Q = rng.uniform(ruina.limits.lower, ruina.limits.upper, (300, m.nq))
    Qd, Qdd = rng.uniform(-8, 8, (300, m.nv)), rng.uniform(-80, 80, (300, m.nv))
    assert ruina_dyn.with_gravity is not None  # the fused C path is the one under test
    g, b, c = ruina_dyn.split(Q, Qd, Qdd)
    slow = robot_dynamics(ruina, native=False)
    assert slow.with_gravity is None
    for x in (1.0, 0.37, 2.5):
        ref = np.array([pin.rnea(m, data, Q[i], x * Qd[i], x * x * Qdd[i]) for i in range(len(Q))]) + m.damping * x * Qd
        scale = np.abs(ref).max()
        assert scale > 1.0
        assert np.abs(g + b * x + c * x * x - ref).max() < 1e-9 * scale
        g2, b2, c2 = slow.split(Q, Qd, Qdd)
        assert np.abs(g2 + b2 * x + c2 * x * x - ref).max() < 1e-9 * scale
    gref = np.array([pin.rnea(m, data, Q[i], np.zeros(m.nv), np.zeros(m.nv)) for i in range(len(Q))])
    assert np.abs(g - gref).max() < 1e-9 * np.abs(gref).max()
    assert np.array_equal(b, Qd * m.damping)
    # without a known damping, b comes from the forces at half speed: the same split
    g3, b3, c3 = replace(ruina_dyn, damping=None, with_gravity=None).split(Q, Qd, Qdd)
    assert np.abs(b3 - b).max() < 1e-9 * scale and np.abs(c3 - c).max() < 1e-9 * scale


def test_first_root_is_the_exact_bound():
    """first_root: tau(x) = g + b x + c x^2 stays within [lower, upper] on (0, x] and touches a bound
    at x when x < 1 (random quadratics, both signs, linear and constant cases)."""
    rng = np.random.default_rng(5)
    g, b, c = rng.normal(0, 1, (3, 4000, 3))
    c[:, 0] = 0.0  # linear
    b[:100, 1] = c[:100, 1] = 0.0  # constant
    up, lo = np.array([1.5, 2.0, 1.0]), np.array([-1.5, -1.0, -2.0])
    g = np.clip(g, lo * 0.99, up * 0.99)
    x = first_root(g, b, c, up, lo)
    assert np.all((x > 0) & (x <= 1))
    grid = np.linspace(0, 1, 201)[:, None, None] * x[None]
    tau = g + b * grid + c * grid**2
    assert np.all(tau <= up + 1e-9) and np.all(tau >= lo - 1e-9)
    tx = g + b * x + c * x * x
    touch = np.minimum(np.abs(tx - up), np.abs(tx - lo))
    assert np.all(touch[x < 1] < 1e-9) and (x < 1).mean() > 0.3


def test_stretch_when_the_search_is_cut_short(ruina, ruina_dyn):
    """With the bounded search cut to one round, forces are left over the limits (checked: the same
    case without the stretch); the uniform slow-down then brings every sample within them, the
    kinematic and position limits still hold, /tau is the inverse dynamics of the samples, and the
    output lasts s times the unstretched one (t' = s t)."""
    t, q, lim, dyn, e = _case(ruina, ruina_dyn, 0, 120, 1.05, (0.5, 8.0))
    with mock.patch.object(smooth_mod, "ROUNDS_TAU", 1), mock.patch.object(smooth_mod, "STRETCH_ROUNDS", 0):
        cut = smooth(t, q, lim, 500.0, dynamics=dyn)
    assert cut.peak_torque_ratio > 1.0 and cut.time_stretch == 1.0 and cut.samples_force_over > 0
    with mock.patch.object(smooth_mod, "ROUNDS_TAU", 1):
        s = smooth(t, q, lim, 500.0, dynamics=dyn)
    assert s.time_stretch > 1.05
    _kinematic_ok(s, lim)
    tau = ruina_dyn.inverse(s.q, s.qd, s.qdd)
    assert np.allclose(tau, s.tau)
    assert s.peak_torque_ratio == pytest.approx((np.abs(tau) / e).max(), rel=1e-9)
    assert s.peak_torque_ratio <= 1.0 and s.samples_force_over == 0
    assert s.time[-1] == pytest.approx(s.time_stretch * cut.time[-1], abs=2.0 / s.rate + 1e-3 * s.time[-1])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), N=st.integers(20, 120), rounds=st.sampled_from([1, 2, 30]),
       rest=st.booleans())
def test_forces_never_over_silently(ruina, ruina_dyn, seed, N, rounds, rest):
    """Random clips and tight effort limits (1.05x the clip's gravity plus 0.5-8 N m), the bounded
    search cut to 1 or 2 rounds or left whole: every sample within the effort limits, and within the
    velocity, acceleration, jerk and position limits; or smoothing refuses in one line. The peak it
    reports is that of the inverse dynamics of the samples, recomputed here."""
    from motionc.errors import MotioncError

    t, q, lim, dyn, e = _case(ruina, ruina_dyn, seed, N, 1.05, (0.5, 8.0))
    try:
        with mock.patch.object(smooth_mod, "ROUNDS_TAU", rounds):
            s = smooth(t, q, lim, 500.0, rest_ends=rest, dynamics=dyn)
    except MotioncError as exc:
        assert "\n" not in str(exc) and ("limits" in str(exc) or "Ruckig" in str(exc))
        return
    _kinematic_ok(s, lim)
    tau = ruina_dyn.inverse(s.q, s.qd, s.qdd)
    ratio = (np.abs(tau) / e).max()
    assert s.peak_torque_ratio == pytest.approx(ratio, rel=1e-9)
    assert ratio <= 1.0 and s.samples_force_over == 0, (ratio, s.time_stretch)


def test_gravity_over_a_limit_is_flagged_not_hidden(ruina, ruina_dyn):
    """An effort limit below the clip's gravity force on one joint: no timing can help; smoothing
    still keeps every kinematic limit, does not stretch the clip for nothing, and counts the samples
    over (and those whose gravity alone exceeds the limit) instead of claiming the limits hold."""
    t, q, lim, dyn, e = _case(ruina, ruina_dyn, 3, 90, 1.3, (1.0, 5.0))
    g = np.abs(ruina_dyn.gravity(np.clip(q, lim.lower, lim.upper))).max(axis=0)
    j = int(np.argmax(g))  # the joint gravity loads most
    e = e.copy()
    e[j] = 0.5 * g[j]
    dyn = replace(dyn, limits=replace(dyn.limits, lower=-e, upper=e))
    s = smooth(t, q, lim, 500.0, dynamics=dyn)
    _kinematic_ok(s, lim)
    tau = ruina_dyn.inverse(s.q, s.qd, s.qdd)
    ratio = np.abs(tau) / e
    assert s.peak_torque_ratio == pytest.approx(ratio.max(), rel=1e-9) and s.peak_torque_ratio > 1.0
    assert s.samples_gravity_over > 0 and s.samples_force_over >= s.samples_gravity_over
    assert s.samples_force_over == int((ratio > 1.0).any(axis=1).sum())
    gs = np.abs(ruina_dyn.gravity(s.q)) / e
    assert s.samples_gravity_over == int(((ratio > 1.0) & (gs > 1.0)).any(axis=1).sum())
    assert s.time_stretch == 1.0
    tr = smooth(t, q, lim, 500.0, "track", dynamics=dyn)  # real time: reported, counted the same way
    ratio = np.abs(ruina_dyn.inverse(tr.q, tr.qd, tr.qdd)) / e
    assert tr.peak_torque_ratio > 1.0 and tr.samples_force_over == int((ratio > 1.0).any(axis=1).sum())
    assert 0 < tr.samples_gravity_over <= tr.samples_force_over


def test_compile_and_validate_say_when_gravity_exceeds_a_limit(tmp_path, ruina):
    """A robot config whose shoulder effort limit is below the arm's weight: the compile writes the
    file, its summary and attributes say force_limits_met = false with the gravity samples counted,
    a note says no timing can help, and `motionc validate` fails force_limits."""
    import json
    import shutil
    import subprocess
    import sys

    import h5py

    d = tmp_path / "weak"
    shutil.copytree(ROOT / "motionc" / "robot" / "bundled" / "ruina", d)
    toml = d / "robot.toml"
    toml.write_text(toml.read_text().replace("[limits.default]", "[limits.left_shoulder_pitch]\neffort = 0.5\n\n"
                                             "[limits.default]", 1))
    out = tmp_path / "c.h5"
    env = {**__import__("os").environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(ROOT / "mocap" / "box_lift.bvh"),
                        "--robot", str(toml), "-o", str(out)], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    with h5py.File(out) as f:
        attrs = dict(f.attrs)
        summary = json.loads(attrs["summary"]) if "summary" in attrs else None
        n = len(f["q"])
    assert n > 0
    assert not bool(attrs["force_limits_met"]) and int(attrs["samples_gravity_over_effort_limit"]) > 0
    notes = attrs["notes"] if not isinstance(attrs["notes"], bytes) else attrs["notes"].decode()
    assert "gravity alone exceeds the limit" in str(notes) and "cannot execute" in str(notes)
    if summary is not None:
        assert summary["force_limits_met"] is False
    v = subprocess.run([sys.executable, "-m", "motionc.cli", "validate", str(out), "--no-video", "-o",
                        str(tmp_path / "rep")], capture_output=True, text=True, env=env)
    assert v.returncode != 0
    assert "force_limits" in v.stdout + v.stderr
    line = next(ln for ln in (v.stdout + v.stderr).splitlines() if "force_limits" in ln)
    assert "FAIL" in line, line


def test_planning_limits_leave_room_for_dry_friction():
    """Friction over 5 % of a limit lowers it to (limit - friction) / 0.95 for the timing; less
    friction (Ruina's 0.1 N m of 12 N m) leaves the limit as it is; never below zero."""
    from motionc.robot.effort import EffortLimits, planning_limits

    lim = EffortLimits(np.array([-1.0, -np.inf, -0.05, -12.0]), np.array([2.0, np.inf, 0.05, 12.0]),
                       [["a"], ["b"], ["c"], ["d"]])
    p = planning_limits(lim, np.array([0.1, 0.1, 0.1, 0.1]))
    np.testing.assert_allclose(p.lower, [-0.9 / 0.95, -np.inf, 0.0, -12.0])
    np.testing.assert_allclose(p.upper, [2.0, np.inf, 0.0, 12.0])
    assert p.sources[0] == ["a", "less friction"] and p.sources[3] == ["d"]
    assert planning_limits(lim, np.zeros(4)) is lim


@pytest.mark.slow
def test_tight_wrist_limits_with_friction_pass_validation(tmp_path):
    """Wrist effort limits of 0.65 N m on Ruina, whose joints have 0.1 N m of dry friction (15 % of
    the limit, more than the 10 % the timing keeps in reserve): the compile slows the clip until
    MuJoCo's required force (inverse dynamics plus the friction) is within the limits, so validation
    passes force_limits (it failed at 1.06 while the compile said 0.92)."""
    import shutil
    import subprocess
    import sys

    d = tmp_path / "tight"
    shutil.copytree(ROOT / "motionc" / "robot" / "bundled" / "ruina", d)
    toml = d / "robot.toml"
    text = toml.read_text()
    for s in ("left", "right"):
        for j in ("yaw", "pitch", "roll"):
            head = f"[limits.{s}_wrist_{j}]\n"
            assert head in text
            text = text.replace(head, head + "effort = 0.65\n", 1)
    toml.write_text(text)
    out = tmp_path / "c.h5"
    env = {**__import__("os").environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(ROOT / "mocap" / "box_lift.bvh"),
                        "--robot", str(toml), "-o", str(out), "--validate", "--no-video"],
                       capture_output=True, text=True, env=env)
    line = next(ln for ln in r.stdout.splitlines() if "force_limits" in ln)
    assert "PASS" in line, r.stdout + r.stderr
    assert r.returncode == 0, r.stdout + r.stderr
