"""Global IK where the tracked wrist lags (motionc.solver.global_ik) and the mapped-target datasets."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motionc import layout
from motionc.compiler import compile_clip, to_trajectory
from motionc.export.trajectory import read_trajectory, write_trajectory
from motionc.metrics import FAR_FROM_MAPPED, achieved_poses
from motionc.solver.backends import stepper
from motionc.solver.dp import spread_jumps
from motionc.solver.global_ik import branch, feasible_mask, repair, stretches, wrist_errors
from motionc.solver.options import SolverOptions
from tests.recompute import recompute

ROOT = Path(__file__).resolve().parent.parent


def test_stretches():
    m = np.array([0, 1, 1, 0, 0, 1, 0, 1], dtype=bool)
    assert stretches(m) == [(1, 3), (5, 6), (7, 8)]
    assert stretches(np.zeros(3, dtype=bool)) == []


def test_branch_prefers_the_continuous_path():
    """Two branches per frame (q near +1 and near -1, 4x the velocity limit per frame apart); frame
    2's -1 branch reaches slightly better, but within tol: the path stays on the branch it starts
    next to. A 1 cm miss at one frame is not worth two jumps of 4x the velocity limit (each to be
    ramped over 4 frames, `spread_jumps`); a 1 m miss is."""
    M = 4
    C = np.stack([np.stack([np.full(2, 1.0 + 0.01 * m), np.full(2, -1.0)]) for m in range(M)])  # (M, 2, 2)
    E = np.zeros((M, 2))
    E[2, 0] = 1e-4
    step = np.full(2, 0.5)
    idx = branch(C, E, np.array([1.0, 1.0]), None, step, tol=1e-3)
    assert idx.tolist() == [0, 0, 0, 0]
    E[2, 0] = 0.01  # the +1 branch misses frame 2's target by 1 cm: not worth jumping there and back
    idx = branch(C, E, np.array([1.0, 1.0]), None, step, tol=1e-3)
    assert idx.tolist() == [0, 0, 0, 0]
    E[2, 0] = 1.0  # by 1 m: it is
    idx = branch(C, E, np.array([1.0, 1.0]), None, step, tol=1e-3)
    assert idx[2] == 1
    idx = branch(C, np.zeros((M, 2)), np.array([-1.0, -1.0]), np.array([1.0, 1.0]), step, tol=1e-3)
    assert idx[0] == 1 and np.count_nonzero(np.diff(idx)) <= 1  # from the -1 side towards +1, one switch
    # branches within the velocity limit of each other: a 1 cm miss is enough to switch
    C2 = C.copy()
    C2[:, 1] = np.full(2, 0.8)
    E[2, 0] = 0.01
    assert branch(C2, E, np.array([1.0, 1.0]), None, step, tol=1e-3)[2] == 1


def test_branch_only_through_feasible_candidates():
    """`feasible` (the collision check): a candidate closer than d_safe is never chosen, even when
    it is the only one that reaches the target; a frame with no feasible candidate keeps its clearest."""
    M = 3
    C = np.stack([np.stack([np.full(2, 0.0), np.full(2, 0.1)]) for _ in range(M)])
    E = np.zeros((M, 2))
    E[:, 1] = 0.05  # the second candidate misses by 5 cm
    feas = np.ones((M, 2), dtype=bool)
    feas[1, 0] = False  # ... but the first one collides at frame 1
    idx = branch(C, E, np.zeros(2), None, np.full(2, 1.0), tol=1e-3, feasible=feas)
    assert idx[1] == 1
    assert feasible_mask(np.array([[-0.01, -0.002]])).tolist() == [[False, True]]
    assert feasible_mask(np.array([[-0.0005, 0.02]])).tolist() == [[True, True]]


def test_spread_jumps_keeps_the_velocity_limits():
    """A jump of 5x the velocity limit becomes a linear ramp over the frames around it: every step
    within the limit, the frames away from it untouched, the ramped ones marked."""
    N = 20
    Q = np.zeros((N, 2))
    Q[10:] = [5.0, -2.0]
    step = np.array([1.0, 1.0])
    Q2, ramped = spread_jumps(Q, step)
    assert np.all(np.abs(np.diff(Q2, axis=0)) <= step + 1e-9)
    assert ramped.sum() == 4 and ramped[8:12].all()
    assert np.array_equal(Q2[~ramped], Q[~ramped])
    Q3, r3 = spread_jumps(Q2, step)  # nothing left to spread
    assert not r3.any() and np.array_equal(Q3, Q2)


def test_spread_jumps_per_group_leaves_the_other_arm_on_its_path():
    """With joint groups (the arms), a jump of one group is ramped in that group's joints only: the
    other group's joints, moving within their limits, keep their path, every step stays within the
    limits, and a jump in each group is ramped in each (own windows)."""
    N = 30
    t = np.arange(N, dtype=float)
    Q = np.stack([np.where(t >= 10, 5.0, 0.0), np.where(t >= 10, -2.0, 0.0), 0.5 * np.sin(t / 4),
                  np.where(t >= 20, 3.0, 0.0)], axis=1)
    step = np.ones(4)
    groups = [np.array([0, 1]), np.array([2, 3])]
    Q2, ramped = spread_jumps(Q, step, groups)
    assert np.all(np.abs(np.diff(Q2, axis=0)) <= step + 1e-9)
    assert np.array_equal(Q2[:, :2], spread_jumps(Q[:, :2], step[:2])[0])  # group 1 as on its own
    assert np.array_equal(Q2[:, 2:], spread_jumps(Q[:, 2:], step[2:])[0])
    assert np.array_equal(Q2[:18, 2], Q[:18, 2]) and np.array_equal(Q2[:, 2][~ramped], Q[:, 2][~ramped])
    assert ramped[8:12].all() and ramped[19:21].all() and not ramped[13:18].any()
    Q_all, r_all = spread_jumps(Q, step)  # all joints together: joint 2 ramped around frame 10 too
    assert not np.array_equal(Q_all[8:12, 2], Q[8:12, 2])


@pytest.fixture(scope="module")
def st(ruina):
    # the global pass runs without collision avoidance (with it, the local pass: compiler.Compiler)
    return stepper(ruina, SolverOptions.from_robot(ruina, collision=False), "compiled")


def test_repair_reaches_reachable_targets(ruina, st):
    """Targets from FK of a smooth path inside the limits are reachable by construction; a
    'tracked' solution stuck at the calibration pose lags everywhere: the repair reaches them all,
    on a path whose steps stay small."""
    rng = np.random.default_rng(3)
    lo, hi = ruina.limits.lower, ruina.limits.upper
    N = 40
    a, b = lo + 0.2 * (hi - lo), lo + 0.8 * (hi - lo)
    q0, q1 = rng.uniform(a, b), rng.uniform(a, b)
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, N))[:, None]
    Q_true = q0 + s * (q1 - q0)
    ach = achieved_poses(st, Q_true)
    T = layout.pack({k: ach[f"{k}_wrist_pos"] for k in ("left", "right")},
                    {k: ach[f"{k}_wrist_rot"] for k in ("left", "right")},
                    {k: ach[f"{k}_elbow_pos"] for k in ("left", "right")})
    stuck = np.tile(ruina.q_calibration, (N, 1))
    assert wrist_errors(st, stuck, T).min() > 0.01
    g = repair(st, T, stuck, ruina.q_calibration, 1 / 30, 1e-3)
    e = wrist_errors(st, g.q, T)
    assert e.max() < 1e-3, e.max()
    assert g.repaired.all() and not g.unreachable.any()
    assert np.all(g.q >= lo - 1e-9) and np.all(g.q <= hi + 1e-9)
    assert np.abs(np.diff(g.q, axis=0)).max() < 0.5  # one branch, no flips between frames


def test_mapped_targets_in_the_file(ruina, tmp_path):
    """/targets/*_pos_mapped hold eq. (2) before clamps: equal to the tracked targets wherever no
    clamp acted; /ik/errors/*_mapped and the summary agree with Pinocchio's recomputation."""
    c = compile_clip(ROOT / "mocap" / "cross_chest.bvh", ruina, SolverOptions.from_robot(ruina))
    p = write_trajectory(tmp_path / "e.h5", to_trajectory(c))
    t = read_trajectory(p)
    free = ~t["targets/clamped"]
    assert free.any()
    for s in ("left", "right"):
        for k in ("wrist_pos", "elbow_pos"):
            assert t[f"targets/{s}_{k}_mapped"].shape == t[f"targets/{s}_{k}"].shape
        np.testing.assert_allclose(t[f"targets/{s}_wrist_pos_mapped"][free], t[f"targets/{s}_wrist_pos"][free],
                                   atol=1e-12)
    r = recompute(p)
    w = np.concatenate([r[f"{s}_wrist_pos_mapped"] for s in ("left", "right")])
    for s in ("left", "right"):
        np.testing.assert_allclose(t[f"ik/errors/{s}_wrist_pos_mapped"], r[f"{s}_wrist_pos_mapped"], atol=1e-7)
    assert t.summary["wrist_pos_err_mapped_max"] == pytest.approx(w.max(), abs=1e-7)
    far = np.maximum(r["left_wrist_pos_mapped"], r["right_wrist_pos_mapped"]) > FAR_FROM_MAPPED
    assert t.summary["frames_far_from_mapped"] == int(far.sum())
    # the tracked error is the solver's: the mapped distance is never smaller where a clamp acted
    assert t.summary["wrist_pos_err_mapped_mean"] >= t.summary["wrist_pos_err_mean"]
    out = subprocess.run([sys.executable, "-m", "motionc.cli", "inspect", str(p)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "to the tracked target (solver accuracy)" in out.stdout
    line = next(x for x in out.stdout.splitlines() if "to the mapped target" in x)
    assert f"max {1e3 * t.summary['wrist_pos_err_mapped_max']:.2f} mm" in line


class _Counting:
    """A stepper that counts the starts `run_last` iterates and the runs `run` makes."""

    def __init__(self, st):
        self.st, self.starts, self.runs = st, 0, 0

    def __getattr__(self, k):
        return getattr(self.st, k)

    def run_last(self, Q0, T, dt, vscale):
        self.starts += len(Q0)
        return self.st.run_last(Q0, T, dt, vscale)

    def run(self, *a, **k):
        self.runs += 1
        return self.st.run(*a, **k)


def test_candidates_merge_starts_that_meet_without_changing_the_result(ruina, st):
    """Seeds of a frame that reach one IK solution are iterated once from where they meet: the
    candidates equal the unmerged multi-start's (every start iterated to the end) to the static IK's
    accuracy, with fewer starts iterated; starts that do not meet are all kept."""
    from motionc.solver.global_ik import ITERATIONS, SAME_START, candidates

    rng = np.random.default_rng(7)
    lo, hi = ruina.limits.lower, ruina.limits.upper
    M, K = 8, 5
    Qt = rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo), (M, ruina.nq))
    ach = achieved_poses(st, Qt)
    T = layout.pack({s: ach[f"{s}_wrist_pos"] for s in ("left", "right")},
                    {s: ach[f"{s}_wrist_rot"] for s in ("left", "right")},
                    {s: ach[f"{s}_elbow_pos"] for s in ("left", "right")})
    seeds = np.empty((M, K, ruina.nq))
    seeds[:, 0] = Qt + 0.05  # near the solution
    seeds[:, 1] = Qt + 0.05 + 1e-9  # the same start, to the IK's accuracy: merged after the first stage
    seeds[:, 2] = Qt - 0.05  # converges to the same solution from the other side
    seeds[:, 3:] = rng.uniform(lo, hi, (M, K - 3, ruina.nq))
    ref, e_ref = candidates(st, T, seeds, stages=1)
    c = _Counting(st)
    got, e = candidates(c, T, seeds)
    assert c.starts < M * K * 3  # three stages, some starts left out of the later ones
    assert np.abs(got - ref).max() < 100 * SAME_START, np.abs(got - ref).max()
    assert np.abs(e - e_ref).max() < 1e-6
    assert e[:, 0].max() < 1e-3 and ITERATIONS >= 3  # the multi-start reaches these reachable targets
    assert np.abs(got[:, 3:] - got[:, :1]).max() > 1e-3  # random starts found other solutions: kept


def test_sweeps_run_once_per_distinct_start(ruina, st):
    """Equal sweep starts (to SAME_START) share one run; the result equals running each."""
    from motionc.solver.global_ik import SAME_START, _distinct_runs

    T = np.repeat(layout.pack(*[{s: v[f"{s}_{k}"] for s in ("left", "right")} for v in
                                [achieved_poses(st, ruina.q_calibration[None] + 0.1)]
                                for k in ("wrist_pos", "wrist_rot", "elbow_pos")]), 6, axis=0)
    q = ruina.q_calibration
    starts = [q, q + 0.3 * SAME_START, q + 0.2, q + 0.2]
    c = _Counting(st)
    out = _distinct_runs(lambda x: c.run(x, T, 1.0, 1e6), starts)
    assert c.runs == 2 and out.shape == (6, 4, ruina.nq)
    for j, x in enumerate(starts):
        assert np.abs(out[:, j] - st.run(x, T, 1.0, 1e6)).max() < 100 * SAME_START


def _pack(ach: dict, elbow: dict | None = None) -> np.ndarray:
    sides = ("left", "right")
    return layout.pack({s: ach[f"{s}_wrist_pos"] for s in sides}, {s: ach[f"{s}_wrist_rot"] for s in sides},
                       elbow or {s: ach[f"{s}_elbow_pos"] for s in sides})


def test_lower_errors_weigh_the_levels_below_the_first_as_the_stack(ruina, st):
    """`lower_errors`: on the paper's levels, the root sum of squares of the two elbows' distances
    (metrics' own); with `[wrist position] > [wrist orientation, elbow]`, the orientations join in
    metres via orientation_weight; nothing below a single level."""
    from types import SimpleNamespace

    from motionc.metrics import tracking_errors
    from motionc.retarget import RobotTargets
    from motionc.solver.dp import lower_errors

    rng = np.random.default_rng(11)
    lo, hi = ruina.limits.lower, ruina.limits.upper
    Q = rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo), (6, ruina.nq))
    T = _pack(achieved_poses(st, rng.uniform(lo, hi, (6, ruina.nq))))
    u = layout.unpack(T)
    tg = RobotTargets(*[{s: u[f"{s}_{k}"] for s in ("left", "right")} for k in ("wrist_pos", "wrist_rot", "elbow_pos")],
                      np.zeros(6, dtype=bool), np.zeros(6, dtype=bool), np.zeros(6, dtype=bool))
    e = tracking_errors(achieved_poses(st, Q), tg)
    assert st.opts.levels[1:] == (("elbow_position",),)
    assert np.allclose(lower_errors(st, Q, T), np.hypot(e["left_elbow_pos"], e["right_elbow_pos"]))
    w = st.opts.orientation_weight
    split = SimpleNamespace(opts=dataclasses.replace(st.opts, levels=(("wrist_position",),
                                                                      ("wrist_orientation", "elbow_position"))),
                            poses=st.poses)
    want = np.sqrt(sum(e[f"{s}_elbow_pos"] ** 2 + (w * e[f"{s}_wrist_rot"]) ** 2 for s in ("left", "right")))
    assert np.allclose(lower_errors(split, Q, T), want)
    one = SimpleNamespace(opts=dataclasses.replace(st.opts, levels=st.opts.levels[:1]), poses=st.poses)
    assert not lower_errors(one, Q, T).any()


def test_ranking_and_lower_cost():
    """Among the candidates within tol of the best wrist, the lower levels decide; the others follow
    by wrist error. The lower levels' DP cost is quadratic up to ELBOW_SCALE and linear above."""
    from motionc.solver.dp import ELBOW_SCALE, lower_cost, ranking

    E = np.array([0.0005, 0.0, 0.02, 0.0008, 0.01])
    L = np.array([0.30, 0.20, 0.00, 0.05, 0.01])
    assert ranking(E).tolist() == [1, 0, 3, 4, 2]
    assert ranking(E, L, 1e-3).tolist() == [3, 1, 0, 4, 2]
    x = np.array([0.0, 0.5, 1.0, 2.0, 10.0]) * ELBOW_SCALE
    assert np.allclose(lower_cost(x), [0.0, 0.25, 1.0, 3.0, 19.0])


def test_jump_frames_cover_a_jump_by_its_size():
    from motionc.solver.dp import jump_frames

    Q = np.zeros((20, 2))
    Q[10:, 0] = 2.5  # 2.5x the limit between frames 9 and 10: frames 7..12
    assert np.flatnonzero(jump_frames(Q, np.ones(2))).tolist() == [7, 8, 9, 10, 11, 12]
    assert not jump_frames(np.cumsum(np.full((20, 2), 0.9), axis=0), np.ones(2)).any()


def test_tracked_runs_keep_the_velocity_limits(ruina, st):
    """`tracked_runs`: the tracker from the stretch ends' best candidates, forwards and backwards:
    every step within the velocity limits, the first (last) frame from a start that reaches it."""
    from motionc.solver.global_ik import candidates, tracked_runs

    rng = np.random.default_rng(5)
    lo, hi = ruina.limits.lower, ruina.limits.upper
    N, dt = 30, 1 / 30
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, N))[:, None]
    q0, q1 = rng.uniform(lo + 0.3 * (hi - lo), hi - 0.3 * (hi - lo), (2, ruina.nq))
    T = _pack(achieved_poses(st, q0 + s * (q1 - q0)))
    seeds = np.repeat(rng.uniform(lo, hi, (1, 4, ruina.nq)), N, axis=0)
    C, E = candidates(st, T, seeds)
    R = tracked_runs(st, T, C, E, dt, 1e-3, seeds=2, rng=np.random.default_rng(0))
    assert R.shape == (N, 4, ruina.nq)
    step = ruina.limits.velocity * dt
    assert np.all(np.abs(np.diff(R, axis=0)) <= step * (1 + 1e-6))
    assert wrist_errors(st, R[:1, 0], T[:1]).max() < 5e-3 and wrist_errors(st, R[-1:, 2], T[-1:]).max() < 5e-3


def test_repair_lower_finds_the_elbows_branch_keeping_the_wrists(ruina, st):
    """A solution that reaches every wrist target with its elbows on another branch (tracked
    against elbow targets pushed 15 cm away): the wrist-only repair leaves it (no wrist lags);
    `repair_lower` searches those frames and ends with the elbows far nearer, the wrists no worse."""
    from motionc.solver.global_ik import lower_errors, repair_lower
    from motionc.solver.tracking import start_pose

    rng = np.random.default_rng(3)
    lo, hi = ruina.limits.lower, ruina.limits.upper
    N, dt = 40, 1 / 30
    a, b = lo + 0.3 * (hi - lo), hi - 0.3 * (hi - lo)
    q0, q1 = rng.uniform(a, b), rng.uniform(a, b)
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, N))[:, None]
    ach = achieved_poses(st, q0 + s * (q1 - q0))
    T = _pack(ach)
    away = {k: ach[f"{k}_elbow_pos"] + np.array([0.0, 0.0, 0.15]) for k in ("left", "right")}
    q_bad, _ = start_pose(st, _pack(ach, away)[0])
    Q_bad = st.run(q_bad, _pack(ach, away), dt)
    e0, l0 = wrist_errors(st, Q_bad, T), lower_errors(st, Q_bad, T)
    assert e0.max() < 1e-3 and l0.mean() > 0.1, (e0.max(), l0.mean())
    plain = repair(st, T, Q_bad, q_bad, dt, 1e-3)
    assert not plain.repaired.any()
    g = repair_lower(st, T, Q_bad, q_bad, dt, 1e-3)
    assert wrist_errors(st, g.q, T).sum() <= e0.sum() + 1e-3
    assert lower_errors(st, g.q, T).mean() < 0.3 * l0.mean(), (lower_errors(st, g.q, T).mean(), l0.mean())
    assert np.all(np.abs(np.diff(g.q, axis=0)) <= ruina.limits.velocity * dt * (1 + 1e-6))


def test_sweeps_in_lockstep_run_once_from_where_they_meet(ruina, st):
    """`stepper.sweep`: equal starts (to SAME_START) share one sweep, and sweeps that meet are swept
    once from there (fewer steps than sweeping each start on its own); every start's result equals
    its own sweep to the static IK's accuracy; a start that never meets the others is swept on its
    own; without merging and early stop it is the plain frame loop, bit for bit."""
    from motionc.solver.global_ik import CONVERGED, SAME_START

    rng = np.random.default_rng(3)
    Qt = ruina.q_calibration[None] + np.linspace(0.0, 0.3, 8)[:, None] * rng.uniform(0.5, 1.0, ruina.nq)
    ach = achieved_poses(st, Qt)
    T = layout.pack(*[{s: ach[f"{s}_{k}"] for s in ("left", "right")} for k in ("wrist_pos", "wrist_rot", "elbow_pos")])
    q = ruina.q_calibration
    far = rng.uniform(ruina.limits.lower, ruina.limits.upper)
    starts = np.array([q, q + 0.3 * SAME_START, q + 0.05, far])
    out = st.sweep(starts, T, 6, 1.0, 1e6, CONVERGED, SAME_START)
    merged = st.last_sweep_steps
    assert out.shape == (8, 4, ruina.nq)
    alone, steps = [], []
    for x in starts:
        alone.append(st.sweep(x[None], T, 6, 1.0, 1e6, CONVERGED, -1.0)[:, 0])
        steps.append(st.last_sweep_steps)
    assert merged < sum(steps)  # the first three share (most of) one sweep
    assert merged >= steps[0] + steps[3]  # the far start never met them: swept on its own
    for j in range(4):
        assert np.abs(out[:, j] - alone[j]).max() < 100 * SAME_START
    np.testing.assert_array_equal(out[:, 0], out[:, 1])  # equal starts: one sweep
    plain = st.run(q, np.repeat(T, 6, axis=0), 1.0, 1e6)[5::6]
    np.testing.assert_array_equal(st.sweep(q[None], T, 6, 1.0, 1e6, -1.0, -1.0)[:, 0], plain)
