"""HQP properties on random problems: strict priority and hard bounds."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from motionc.layout import pack as pack_targets
from motionc.robot import SIDES
from motionc.solver.hqp import HQP
from motionc.solver.options import SolverOptions
from motionc.solver.tasks import null_space_basis


@pytest.fixture(scope="module")
def solvers(ruina):
    one = dict(iterations=1, collision=False)  # the priority properties, without collision rows (test_collision)
    return {
        "qp": HQP(ruina, SolverOptions.from_robot(ruina, solver="qp", **one)),
        "qp-qrqp": HQP(ruina, SolverOptions.from_robot(ruina, solver="qp", qpsol="qrqp", **one)),
        "hqp-nullspace": HQP(ruina, SolverOptions.from_robot(ruina, solver="hqp-nullspace", **one)),
        "hqp-nullspace-qrqp": HQP(ruina, SolverOptions.from_robot(ruina, solver="hqp-nullspace", qpsol="qrqp", **one)),
        "hqp-original": HQP(ruina, SolverOptions.from_robot(ruina, solver="hqp-original", **one)),
        "hqp-original-qrqp": HQP(ruina, SolverOptions.from_robot(ruina, solver="hqp-original", qpsol="qrqp", **one)),
        "wqp": HQP(ruina, SolverOptions.from_robot(ruina, solver="wqp", **one)),
    }


def _problem(robot, solvers, seed: int, spread: float):
    """A random start configuration and targets from another random configuration nearby."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.limits.lower, robot.limits.upper
    q = rng.uniform(lo, hi)
    qt = np.clip(q + rng.normal(0, spread, q.size), lo, hi)
    fk = solvers["qp"].tasks.fk(qt)
    wp = {s: np.asarray(fk[i]).T for i, s in enumerate(SIDES)}
    wr = {s: np.asarray(fk[2 + i])[None] for i, s in enumerate(SIDES)}
    # elbows: deliberately off their reachable positions, so level 2 is never satisfied exactly
    ep = {s: np.asarray(fk[4 + i]).T + rng.normal(0, 0.05, (1, 3)) for i, s in enumerate(SIDES)}
    t = pack_targets(wp, wr, ep)[0]
    dt = float(rng.uniform(1 / 240, 1 / 30))
    return q, t, dt


def _level1_residual(h: HQP, q, t, dq) -> float:
    out = h.task_fun(q, t)
    J1, e1 = np.asarray(out[0]), np.asarray(out[1]).ravel()
    return float(np.linalg.norm(J1 @ dq - e1))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), spread=st.sampled_from([0.02, 0.2, 1.0]))
def test_level2_does_not_degrade_level1(ruina, solvers, seed, spread):
    """Level 1's task residual |J_w dq - e_w| after level 2 equals that of level 1 alone (same QP
    solver), within 1e-9."""
    q, t, dt = _problem(ruina, solvers, seed, spread)
    for suffix in ("", "-qrqp"):
        dq1 = np.asarray(solvers["qp" + suffix].step(q, t, dt, 1.0)[0]).ravel() - q
        r1 = _level1_residual(solvers["qp"], q, t, dq1)
        for name in ("hqp-nullspace", "hqp-original"):
            dq = np.asarray(solvers[name + suffix].step(q, t, dt, 1.0)[0]).ravel() - q
            r = _level1_residual(solvers["qp"], q, t, dq)
            assert r <= r1 + 1e-9, (name + suffix, r, r1)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), spread=st.sampled_from([0.02, 0.3, 2.0]),
       vscale=st.sampled_from([0.2, 1.0, 50.0]))
def test_bounds_never_violated(ruina, solvers, seed, spread, vscale):
    q, t, dt = _problem(ruina, solvers, seed, spread)
    lo, hi, v = ruina.limits.lower, ruina.limits.upper, ruina.limits.velocity
    for name, h in solvers.items():
        qn = np.asarray(h.step(q, t, dt, vscale)[0]).ravel()
        assert np.all(np.isfinite(qn)), name
        assert np.all(qn >= lo - 1e-12) and np.all(qn <= hi + 1e-12), name
        assert np.all(np.abs(qn - q) <= v * dt * vscale + 1e-12), name


def test_level2_improves_the_elbow(ruina, solvers):
    """Priority is not a no-op: on the same problems level 2 lowers the elbow error on average."""
    worse = 0
    gains = []
    for seed in range(40):
        q, t, dt = _problem(ruina, solvers, seed, 0.05)
        fk = solvers["qp"].tasks.fk
        e = []
        for name in ("qp", "hqp-nullspace"):
            qn = np.asarray(solvers[name].step(q, t, dt, 1.0)[0]).ravel()
            out = fk(qn)
            e.append(sum(np.linalg.norm(np.asarray(out[4 + i]).ravel() - t[24 + 3 * i:27 + 3 * i]) for i in range(2)))
        gains.append(e[0] - e[1])
        worse += e[1] > e[0] + 1e-6
    assert np.mean(gains) > 0
    assert worse <= 4


def test_null_space_basis_is_exact():
    rng = np.random.default_rng(0)
    A = ca.SX.sym("A", 12, 14)
    f = ca.Function("N", [A], [null_space_basis(A)])
    for _ in range(20):
        a = rng.normal(size=(12, 14))
        N = np.asarray(f(a))
        assert N.shape == (14, 2)
        assert np.abs(a @ N).max() < 1e-12
        assert np.abs(N.T @ N - np.eye(2)).max() < 1e-12
    # rank-deficient input: still inside the null space
    a = rng.normal(size=(12, 14))
    a[5] = a[4]
    N = np.asarray(f(a))
    assert np.abs(a @ N).max() < 1e-12


THREE = (("wrist_position",), ("wrist_orientation",), ("elbow_position",))


@pytest.fixture(scope="module")
def three_levels(ruina):
    """[wrist position] > [wrist orientation] > [elbow], and the same hierarchy cut after level 2."""
    one = dict(iterations=1, collision=False)  # the priority properties, without collision rows (test_collision)
    out = {"qp": HQP(ruina, SolverOptions.from_robot(ruina, solver="qp", levels=THREE, **one))}
    for name in ("hqp-nullspace", "hqp-original"):
        for n in (2, 3):
            out[name, n] = HQP(ruina, SolverOptions.from_robot(ruina, solver=name, levels=THREE[:n], **one))
    return out


def _residuals(h: HQP, q, t, dq) -> list[float]:
    """|J_l dq - e_l| per level l of h."""
    out = h.task_fun(q, t)
    return [float(np.linalg.norm(np.asarray(out[2 * i]) @ dq - np.asarray(out[2 * i + 1]).ravel()))
            for i in range(len(h.levels))]


def test_three_levels_are_built_as_configured(three_levels):
    h = three_levels["hqp-nullspace", 3]
    assert [int(J.shape[0]) for J, _ in h.levels] == [6, 6, 6]  # 3 rows per arm each
    assert len(three_levels["qp"].levels) == 1 and int(three_levels["qp"].levels[0][0].shape[0]) == 6
    assert h.form.sizes == [8, 2]  # per arm: 7 joints - 3 (position) = 4, then - 3 (orientation) = 1


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), spread=st.sampled_from([0.02, 0.2, 1.0]))
@example(seed=11187, spread=0.02)
def test_three_levels_keep_a_strict_priority(ruina, solvers, three_levels, seed, spread):
    """Level 1's residual is no worse than the level-1-only QP's, and levels 1 and 2 are unchanged by
    level 3, within 1e-9, for both strict formulations."""
    q, t, dt = _problem(ruina, solvers, seed, spread)
    h3 = three_levels["hqp-nullspace", 3]

    def step(h):
        return np.asarray(h.step(q, t, dt, 1.0)[0]).ravel() - q

    r1 = _residuals(h3, q, t, step(three_levels["qp"]))[0]
    for name in ("hqp-nullspace", "hqp-original"):
        r_2 = _residuals(h3, q, t, step(three_levels[name, 2]))
        r_3 = _residuals(h3, q, t, step(three_levels[name, 3]))
        # no lower level costs level 1 anything against the level-1-only QP (which, solved alone with its
        # redundancy damped by 1e-6, can itself be a few 1e-6 less accurate: hypothesis found seed 11187),
        # and level 3 leaves levels 1 and 2 as the 2-level hierarchy has them
        assert r_2[0] <= r1 + 1e-9 and r_3[0] <= r1 + 1e-9, (name, r1, r_2[0], r_3[0])
        assert abs(r_3[0] - r_2[0]) <= 1e-9, (name, r_2[0], r_3[0])
        assert abs(r_3[1] - r_2[1]) <= 1e-9, (name, r_2[1], r_3[1])


def test_level3_improves_the_elbow(ruina, solvers, three_levels):
    """The third level is not a no-op: it lowers the elbow error against level 2's solution on average."""
    gains = []
    for seed in range(30):
        q, t, dt = _problem(ruina, solvers, seed, 0.05)
        h2, h3 = three_levels["hqp-nullspace", 2], three_levels["hqp-nullspace", 3]
        e = [_residuals(h3, q, t, np.asarray(h.step(q, t, dt, 1.0)[0]).ravel() - q)[2] for h in (h2, h3)]
        gains.append(e[0] - e[1])
    assert np.mean(gains) > 0 and np.mean(np.array(gains) < -1e-6) <= 0.1


def test_levels_config_is_checked(ruina):
    from motionc.errors import MotioncError
    from motionc.solver.options import DEFAULT_LEVELS

    assert SolverOptions().levels == DEFAULT_LEVELS
    assert SolverOptions(levels=[list(lv) for lv in THREE]).levels == THREE
    for bad, why in (([["wrist_position", "wrist_pos"]], "unknown task 'wrist_pos'"),
                     ([["wrist_position"], ["wrist_position"]], "more than one level"),
                     ([["elbow_position"], ["wrist_position"]], "level 1 must hold a wrist task"),
                     ([], "non-empty"), ("wrist_position", "non-empty"), ([[]], "level 1")):
        with pytest.raises(ValueError, match=why):
            SolverOptions(levels=bad)
    import tomllib

    from motionc.robot.config import parse_config

    data = tomllib.loads(ruina.config_file.read_text())  # levels are checked where the config is parsed
    data["solver"]["levels"] = [["wrist_position", "wrist_orientatoin"]]
    with pytest.raises(MotioncError, match=r"'solver.levels' is wrong: unknown task 'wrist_orientatoin'") as e:
        parse_config(data, ruina.config_file)
    assert str(ruina.config_file) in str(e.value)


def test_feasible_step_keeps_a_lower_level_despite_solver_tolerance():
    """A base a solver's tolerance beyond a bound (level 1's dq from daqp), and a change that moves
    that joint by a rounding error, must not zero the whole change (it did: alpha < 0 -> 0)."""
    from motionc.solver.hqp import feasible_step

    lb, ub = ca.DM([-1.0, -1.0]), ca.DM([0.0, 1.0])
    base, delta = ca.DM([1e-13, 0.0]), ca.DM([1e-14, 0.5])
    out = np.asarray(feasible_step(base, delta, lb, ub)).ravel()
    assert out[1] == pytest.approx(0.5)
    # a real overshoot of the change is still shrunk, never distorted
    out = np.asarray(feasible_step(ca.DM([0.0, 0.0]), ca.DM([0.5, 2.0]), lb, ub)).ravel()
    assert out == pytest.approx([0.0, 0.0]) or out[1] == pytest.approx(4 * out[0])
    assert np.all(out <= np.asarray(ub).ravel() + 1e-9)


def _at_limits(robot, solvers, seed: int):
    """`_problem` with a few joints put exactly on a position limit (where level 1's QP ends on them)."""
    q, t, dt = _problem(robot, solvers, seed, 0.3)
    rng = np.random.default_rng(seed + 1)
    lo, hi = robot.limits.lower, robot.limits.upper
    k = rng.choice(q.size, 4, replace=False)
    q[k] = np.where(rng.random(4) < 0.5, lo[k], hi[k])
    return q, t, dt


def _level2_vs_reference(ruina, solvers, singular: bool) -> list[float]:
    """Level 2 of [wrist position] > [wrist orientation] (hqp-nullspace, daqp) against the optimum of
    the same QP as a different solver (qpOASES, on the full dq, level 1's result as equality
    constraints) finds it, on problems with joints on their limits: relative excess of level 2's
    objective, for the problems whose level-1 arm Jacobians are (`singular`) or are not rank-deficient
    (an elbow stretched on its limit)."""
    one = dict(iterations=1, collision=False, posture=False)
    h = HQP(ruina, SolverOptions.from_robot(ruina, solver="hqp-nullspace", levels=THREE[:2], **one))
    h1 = HQP(ruina, SolverOptions.from_robot(ruina, solver="hqp-nullspace", levels=THREE[:1], **one))
    lam, x = h.opts.damping, ca.SX.sym("x", h.n)
    worse = []
    for seed in range(40):
        q, t, dt = _at_limits(ruina, solvers, seed)
        out = [np.asarray(v) for v in h.task_fun(q, t)]
        J1, J2, e2, r = out[0], out[2], out[3].ravel(), out[-1].ravel()
        sv = min(np.linalg.svd(J1[3 * i:3 * i + 3], compute_uv=False)[-1] for i in range(2))
        if (sv < 1e-9) != singular:
            continue
        v = ruina.limits.velocity * dt
        lb = np.minimum(np.maximum(ruina.limits.lower - q, -v), 0)
        ub = np.maximum(np.minimum(ruina.limits.upper - q, v), 0)
        d1 = np.asarray(h1.step(q, t, dt, 1.0)[0]).ravel() - q  # level 1 alone: the same QP as h's level 1
        qp2 = ca.qpsol("r2", "qpoases", {"x": x, "f": ca.sumsqr(ca.mtimes(J2, x) - e2) + lam * ca.sumsqr(x - r),
                                         "g": ca.mtimes(J1, x)}, {"printLevel": "none"})
        d2 = np.asarray(qp2(lbx=lb, ubx=ub, lbg=J1 @ d1, ubg=J1 @ d1)["x"]).ravel()
        dq = np.asarray(h.step(q, t, dt, 1.0)[0]).ravel() - q

        f = [float(np.sum((J2 @ d - e2) ** 2) + lam * np.sum((d - r) ** 2)) for d in (dq, d2)]
        worse.append((f[0] - f[1]) / (f[1] + 1e-12))
    assert len(worse) >= 5  # enough problems of the kind
    return worse


def test_level2_reaches_its_optimum_at_joint_limits(ruina, solvers):
    """Within 0.1 % of the reference (`_level2_vs_reference`), full-rank level 1. Before issue 18's
    fix, `feasible_step` discarded level 2 whenever level 1's dq sat 1e-13 beyond a bound."""
    worse = _level2_vs_reference(ruina, solvers, singular=False)
    assert max(worse) <= 1e-3, worse


@pytest.mark.xfail(strict=True, reason="known defect (issue 18): the Householder null-space basis of a "
                   "rank-deficient level (a stretched elbow) drops a direction the lower levels could use")
def test_level2_reaches_its_optimum_at_singular_level1(ruina, solvers):
    worse = _level2_vs_reference(ruina, solvers, singular=True)
    assert max(worse) <= 1e-3, worse
