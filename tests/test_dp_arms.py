"""The reachability pass's branch with the arms apart (`dp.per_arm`) and ramps placed where they cost
the wrists least (`dp.spread_jumps(miss=...)`): the issue 18 case where one arm's detour around a
collision dragged the other arm through a jump whose ramp missed that wrist (Ruina cmu_max_131_03)."""

from __future__ import annotations

import numpy as np

from motionc.solver.dp import branch, has_jump, per_arm, spread_jumps

STEP = np.array([0.1, 0.1])  # rad per frame, both joints
ARMS = [np.array([0]), np.array([1])]  # one joint per arm
BLOCKED = range(4, 7)  # frames where arm 0's tracked branch collides


def _two_branches(M: int = 10):
    """Per frame two whole configurations (arm 0's joint, arm 1's joint): the tracked one (0, 0), and
    one with both arms on another branch (1, 1), whose lower levels are a little worse (0.1 per arm).
    Every candidate reaches both wrists; arm 0's tracked branch collides on the BLOCKED frames."""
    C = np.zeros((M, 2, 2))
    C[:, 1] = 1.0
    E = np.zeros((M, 2))
    return C, E, _feasible(C), 0.1 * C.sum(axis=2)


def _feasible(Ci):
    """(M, K): arm 0's joint clear of the (made-up) collision on the BLOCKED frames."""
    free = ~np.isin(np.arange(len(Ci)), list(BLOCKED))[:, None]
    return free | (Ci[:, :, 0] >= 0.5)


def _costs(feasible=_feasible):
    def costs(i, Ci):  # arm i's wrist error (all reach), its lower levels, the combination's feasibility
        return np.zeros(Ci.shape[:2]), 0.1 * Ci.sum(axis=2), feasible(Ci)
    return costs


def _dp():
    C, E, feas, node = _two_branches()
    q0 = np.zeros(2)
    return C, q0, C[np.arange(len(C)), branch(C, E, q0, q0, STEP, 1e-3, node, feas)]


def test_whole_configurations_drag_the_other_arm_through_a_jump():
    """The failure per_arm fixes: over whole configurations the only feasible candidate on the
    blocked frames has arm 1 on its other branch too, so arm 1 jumps there and back although its
    own branch was never blocked (a jump of 10 velocity limits each way: ramped, off its wrist)."""
    C, q0, P = _dp()
    assert np.all(P[4:7] == 1.0) and not P[:4].any() and not P[7:].any()
    assert has_jump(P[:, [1]], STEP[[1]], q0[[1]], q0[[1]])


def test_per_arm_keeps_the_other_arm_on_its_branch():
    """Each arm chosen again with the other held: arm 0 still leaves its blocked branch, arm 1 stays
    on its own (no jump); the feasibility is that of the combined configurations."""
    C, q0, P = _dp()
    seen = []

    def accept(new, old):
        seen.append((new.copy(), old.copy()))
        return True

    out = per_arm(C, P, ARMS, _costs(), q0, q0, STEP, 1e-3, accept)
    assert np.all(out[4:7, 0] == 1.0)  # arm 0 around the collision
    assert np.all(out[:, 1] == 0.0)  # arm 1 never left its branch
    assert not has_jump(out[:, [1]], STEP[[1]], q0[[1]], q0[[1]])
    assert len(seen) == 1  # arm 0's path was P's own: only arm 1's change was put to `accept`


def test_per_arm_keeps_the_branch_where_accept_refuses():
    """`accept` (the strict priority: no frame's wrist farther off) has the last word: refused, the
    DP's branch stays as it was."""
    C, q0, P = _dp()
    out = per_arm(C, P, ARMS, _costs(), q0, q0, STEP, 1e-3, lambda new, old: False)
    assert np.array_equal(out, P)


def test_per_arm_respects_pairs_between_the_arms():
    """A pair between the arms (feasible only where both joints agree, a made-up coupling): holding
    one arm, the other cannot leave the shared branch, so nothing changes."""
    C, q0, P = _dp()
    out = per_arm(C, P, ARMS, _costs(lambda Ci: _feasible(Ci) & (Ci[:, :, 0] == Ci[:, :, 1])), q0, q0, STEP,
                  1e-3, lambda new, old: True)
    assert np.array_equal(out, P)


def test_spread_jumps_places_the_ramp_where_it_misses_least():
    """A jump of 4 velocity limits at frame 10: the grown ramp spans frames 8-11; with `miss`
    charging frames before 10 (say the wrist's target is only reachable from the old branch there),
    the ramp of the same width moves after the jump; every step within the limits either way; a
    `miss` that charges nothing keeps the grown ramp (the tie goes to it), and without `miss` the
    ramp is the grown one."""
    N = 20
    Q = np.zeros((N, 1))
    Q[10:] = 0.4
    step = np.array([0.1])
    grown, r0 = spread_jumps(Q, step)
    assert r0[8:11].all() and r0.sum() == 3

    def miss(X, lo):  # frames before 10 cost 1 per 0.1 rad away from the old branch
        f = lo + np.arange(X.shape[1])
        return np.sum(np.abs(X[:, :, 0]) * (f < 10), axis=1)

    moved, r1 = spread_jumps(Q, step, miss=miss)
    assert np.all(np.abs(np.diff(moved, axis=0)) <= step + 1e-9)
    assert r1.sum() == r0.sum() and not r1[:10].any() and r1[10:13].all()
    assert np.array_equal(moved[:10], Q[:10])
    same, r2 = spread_jumps(Q, step, miss=lambda X, lo: np.zeros(len(X)))
    assert np.array_equal(same, grown) and np.array_equal(r2, r0)


def test_spread_jumps_miss_sees_the_whole_configuration_per_group():
    """With groups, `miss` gets whole configurations (the other group's joints as they are)."""
    N = 20
    Q = np.zeros((N, 2))
    Q[10:, 0] = 0.4
    Q[:, 1] = 7.0
    got = []

    def miss(X, lo):
        got.append(X[:, :, 1].copy())
        return np.zeros(len(X))

    spread_jumps(Q, np.array([0.1, 0.1]), ARMS, miss)
    assert got and all(np.all(g == 7.0) for g in got)


def test_arms_apart_on_ruina_keeps_the_arm_that_needed_no_jump(ruina):
    """With Ruina's real kinematics: a stretch whose branch (as the DP might give it) has both arms
    on other IK branches of the same wrist poses, reached through jumps of 3.5 velocity limits there
    and back. `arms_apart` puts each arm back where that reaches its wrist as well without the jump
    (here both: nothing needed the other branches), kept because with the jumps ramped the old
    branch missed the wrists on the ramps and the new one misses no frame more."""
    from motionc import layout
    from motionc.metrics import achieved_poses
    from motionc.solver.backends import stepper
    from motionc.solver.global_ik import candidates
    from motionc.solver.options import SolverOptions
    from motionc.solver.ramps import arms_apart

    st = stepper(ruina, SolverOptions.from_robot(ruina, collision=False), "compiled")
    lo, hi = ruina.limits.lower, ruina.limits.upper
    q0 = lo + 0.5 * (hi - lo)
    ach = achieved_poses(st, q0[None])
    T1 = layout.pack(*[{s: ach[f"{s}_{k}"] for s in ("left", "right")}
                       for k in ("wrist_pos", "wrist_rot", "elbow_pos")])
    C1, _ = candidates(st, T1, np.random.default_rng(0).uniform(lo, hi, (1, 24, ruina.nq)), 40)
    e1 = side_errors_(st, C1[0], np.repeat(T1, 24, axis=0))
    ra = ruina.arm_indices("right")
    far = (e1.max(axis=0) < 1e-6) & (np.abs(C1[0][:, ra] - q0[ra]).max(axis=1) > 1.0)
    assert far.any()  # another branch of the right arm reaching both wrists' poses
    q_alt = C1[0][int(np.argmax(far))]
    N, a, b, dt = 30, 10, 16, 1 / 30
    step_max = ruina.limits.velocity * dt
    assert np.abs(q_alt - q0).max() / step_max[np.argmax(np.abs(q_alt - q0))] > 2  # a jump, ramped
    T = np.repeat(T1, N, axis=0)
    Q = np.tile(q0, (N, 1))
    C = np.stack([np.tile(q0, (b - a, 1)), np.tile(q_alt, (b - a, 1))], axis=1)  # (M, 2, n)
    P = C[:, 1]
    out = arms_apart(st, Q, T, a, b, C, P, Q[a - 1], Q[b], step_max, 1e-3)
    np.testing.assert_array_equal(out[:, ra], np.tile(q0[ra], (b - a, 1)))
    groups = [ruina.arm_indices(s) for s in ("left", "right")]
    old, new = Q.copy(), Q.copy()
    old[a:b], new[a:b] = P, out
    e_old = side_errors_(st, spread_jumps(old, step_max, groups)[0], T)
    e_new = side_errors_(st, spread_jumps(new, step_max, groups)[0], T)
    assert e_old.max() > 0.01 and e_new.max() < 1e-6  # the ramps missed the wrists by over 1 cm


def side_errors_(st, Q, T):
    from motionc.solver.dp import side_errors
    return side_errors(st, Q, T)


def test_branch_with_copies_picks_as_without_them():
    """Copies of a frame's candidates (merged starts leave them) change no choice: the DP over
    candidates with copies returns the first copy's index, the same choice as over the distinct
    candidates alone, also where costs tie."""
    rng = np.random.default_rng(5)
    for _ in range(40):
        M, n = int(rng.integers(2, 30)), 3
        base = rng.normal(size=(M, 4, n)).round(1)  # rounded: some ties
        E = np.abs(rng.normal(size=(M, 4))).round(3) * 1e-3
        node = rng.random((M, 4)).round(1)
        order = [0, 1, 0, 2, 1, 3, 3]  # candidate k of C is base[order[k]]
        first = {o: order.index(o) for o in set(order)}
        C, Ec, nc = base[:, order], E[:, order], node[:, order]
        qb = rng.normal(size=n)
        step = np.full(n, 0.5)
        got = branch(C, Ec, qb, None, step, 1e-3, nc)
        want = branch(base, E, qb, None, step, 1e-3, node)
        assert [first[o] for o in want] == got.tolist()
