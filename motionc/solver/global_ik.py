"""Tracking that never gets stuck: global IK where the wrists lag, a continuous branch, re-tracking.

The velocity-level HQP follows one branch of the arm's IK solutions and can run into a joint limit
where another branch would reach the target. Offline we can afford more (METHOD.md's tracker sees
one frame; this pass sees the clip):
1. lagging frames: a wrist farther than `tol` from its target after tracking (with avoidance, also
   frames closer than a pair's d_safe: the tracker's collision slack of last resort), and frames
   around a step beyond the velocity limits in the solution given (`jump_frames`: a splice);
2. candidates: the tracked configuration itself, and a multi-start static IK (no velocity limits,
   position limits hard) from the tracked configuration, its neighbours' configurations, the
   calibration pose and seeded random configurations inside the limits (`starts`);
3. continuous candidates: from the tracked configuration before (after) a stretch and the best
   candidates of its first (last) frame, static IK frame after frame forwards (backwards),
   warm-started from the previous result (`sweeps`); and the tracker itself, within the velocity
   limits, from the best candidates of the first (last) frame (`tracked_runs`; at the clip's ends
   with more random starts): a branch the tracker did not start on, followed without jumps;
   "best" is `dp.ranking`: reaching the wrist, then the lower levels' error;
4. a branch: dynamic programming over each stretch of lagging frames, between the tracked
   configurations before and after it (`dp.branch`: joint travel in units of the velocity limit
   per frame, the wrist's miss beyond the frame's best candidate, the lower levels' error; a step
   beyond the velocity limits costs `dp.VELOCITY_PENALTY` per unit over, so the branch misses a
   target rather than jump far to reach it); a jump it keeps is spread over the frames around it
   (`dp.spread_jumps`): those frames miss their targets, and are reported unreachable;
5. the tracker runs again from the branch's last frame up to the next stretch; kept where it lags
   no more than the previous solution there and its lower levels are no farther off.
`repair_lower` runs this twice: as above, and with the frames whose lower levels (the elbows, and a
lower-level orientation) are more than `LOWER_TOL` off searched too (the tracker
keeps its own branch even where another reaches the wrists as well and the elbows far better; H1-2
cmu_iclone_006_15: 170 -> 38 mm); the second is kept only where the wrists end no farther from their
targets over the clip (strict priority) and the elbows nearer.
With collision avoidance (`clearance`: the same capsules and minimum distances the HQP's rows keep),
a candidate closer than a pair's d_safe (by more than `CLEARANCE_TOL`) is no candidate: the branch
runs through collision-free configurations only (a frame with none keeps its clearest one), and
re-tracking is kept only where it touches the robot itself in no more frames than before.
Frames whose best candidate still misses the target are ones no configuration inside the limits we
found reaches: `unreachable` (compile_clip clamps those targets to the pose reached: the nearest
collision-free pose found); of those, `blocked` ones have a candidate that reaches the target but
touches the robot itself (unreachable because of collision, not because of the limits).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from motionc.metrics import achieved_poses, tracking_errors
from motionc.robot import SIDES
from motionc.solver.dp import (
    CLEARANCE_TOL,
    branch,
    feasible_mask,
    has_jump,
    jump_frames,
    lower_cost,
    lower_errors,
    ranking,
    side_errors,
)
from motionc.solver.passes import Tracked, clamp_to_reached
from motionc.solver.ramps import GlobalRepair, arms_apart, ramps
from motionc.solver.tracking import IKSolution

STARTS = 6  # configurations per lagging frame (tracked, its two neighbours, calibration, 2 random)
ITERATIONS = 12  # static-IK iterations per start
SWEEP_SEEDS = 3  # sweeps start from this many of the best candidates of a stretch's first/last frame
SWEEP_ITERATIONS = 6  # static-IK iterations per frame of a sweep (warm-started from the previous frame)
ROUNDS = 4  # repair passes (tracking again can lag somewhere new; the last pass does not track again)
END_STARTS = 24  # more random starts for the first and last frame of a stretch (`tracked_runs`)
LOWER_TOL = 0.05  # m: frames whose lower levels are this far off (`lower_errors`) are searched too (once)
SAME_START = 1e-6  # rad: sweep starts this close on every joint are one start (the static IK converges
# to about this: 12 iterations leave up to ~1e-6 rad of motion)
MERGE_STAGES = 3  # `candidates` checks for starts that met after each third of its iterations
CONVERGED = 1e-9  # rad: a sweep's frame whose last static-IK step moved no joint by more than this is
# converged: the sweep goes on to the next frame (its remaining steps would move it by about as little;
# SAME_START is 1000x). Not a proof of a fixed point (a QP's active set can switch a step later), so the
# multi-start (`candidates`) runs every start all ITERATIONS: stopping there too (10 % fewer steps,
# candidates within 8e-10 rad on Ruina) flipped RB-Y1's wrist-only QP compile of cmu_iclone_006_15
# to another branch (elbow 143.0 -> 117.7 mm)


def wrist_errors(stepper, Q: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(N,) the larger of the two wrists' position errors (m) of configurations Q (N, n) to targets T (N, 30)."""
    return side_errors(stepper, Q, T).max(axis=0)


def stretches(mask: np.ndarray) -> list[tuple[int, int]]:
    """[(a, b)) runs of True in a boolean mask."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def candidates(stepper, T: np.ndarray, seeds: np.ndarray, iterations: int = ITERATIONS,
               stages: int = MERGE_STAGES) -> tuple[np.ndarray, np.ndarray]:
    """Static IK of M frames (M, 30) from K seeds each (M, K, n) -> configurations (M, K, n), wrist errors (M, K).
    In `stages` equal parts of the iterations: before each, a start within SAME_START of an earlier
    start of its frame follows that one (seeds of a frame often converge to one solution, and at a
    clip's ends a neighbour's seed is the frame's own)."""
    M, K, n = seeds.shape
    Q = seeds.copy()
    alive = np.ones((M, K), dtype=bool)  # starts still iterated; the others copy `follow`
    follow = np.tile(np.arange(K), (M, 1))
    cuts = np.linspace(0, iterations, stages + 1).round().astype(int)
    for i0, i1 in zip(cuts[:-1], cuts[1:], strict=True):
        if i1 == i0:
            continue
        near = np.abs(Q[:, :, None, :] - Q[:, None, :, :]).max(axis=3) <= SAME_START  # (M, K, K)
        for kj in range(1, K):  # in start order, over all frames at once: the first earlier start still
            lead = alive[:, :kj] & near[:, kj, :kj]  # iterated that kj met
            met = alive[:, kj] & lead.any(axis=1)
            alive[met, kj], follow[met, kj] = False, lead[met].argmax(axis=1)
        m, k = np.nonzero(alive)
        Tm = np.ascontiguousarray(np.repeat(T[m][:, None, :], i1 - i0, axis=1))
        Q[m, k] = stepper.run_last(np.ascontiguousarray(Q[m, k]), Tm, 1.0, 1e6)
    rows = np.arange(M)[:, None]
    while np.any(follow[rows, follow] != follow):  # a leader that met an earlier start later: its root
        follow = follow[rows, follow]
    Q = Q[rows, follow]  # every start takes its root's result (a root stayed alive to the end)
    e = wrist_errors(stepper, Q.reshape(M * K, n), np.repeat(T, K, axis=0))
    return Q, e.reshape(M, K)


def sweeps(stepper, T: np.ndarray, C: np.ndarray, E: np.ndarray, q_before: np.ndarray | None = None,
           q_after: np.ndarray | None = None, seeds: int = SWEEP_SEEDS,
           iterations: int = SWEEP_ITERATIONS, lower: np.ndarray | None = None,
           tol: float = 0.0, converged: float = CONVERGED) -> tuple[np.ndarray, np.ndarray]:
    """Continuous candidates for a stretch of M frames: from the tracked configuration before it
    (the tracker's own branch, now without velocity limits) and from each of the `seeds` best
    candidates of its first frame (`ranking`, with `lower` (M, K) and `tol` if given), static IK
    frame after frame, each warm-started from the previous frame's result (a frame's iterations stop
    once converged: `converged` rad, `CONVERGED`); the same backwards from the configuration after it
    and the last frame's best. Sweeps that meet (within SAME_START, every joint, before a frame) are
    swept once from there: the best candidates of a frame are often one IK solution reached from
    several seeds, and sweeps from distinct starts mostly meet within a frame or two
    (`stepper.sweep`, all of them in lockstep in one call).
    Returns the candidates (M, K + 2 (seeds + 1), n) (multi-start, forward, backward) and their
    wrist errors."""
    M, K0, n = C.shape
    K = min(seeds, K0)
    Tf, Tb = np.ascontiguousarray(T), np.ascontiguousarray(T[::-1])
    first = ranking(E[0], None if lower is None else lower[0], tol)
    last = ranking(E[-1], None if lower is None else lower[-1], tol)
    fw_from = [q_before if q_before is not None else C[0, first[0]]] + list(C[0, first[:K]])
    bw_from = [q_after if q_after is not None else C[-1, last[0]]] + list(C[-1, last[:K]])
    fw = stepper.sweep(np.array(fw_from), Tf, iterations, 1.0, 1e6, converged, SAME_START)
    bw = stepper.sweep(np.array(bw_from), Tb, iterations, 1.0, 1e6, converged, SAME_START)[::-1]
    K += 1
    out = np.concatenate([fw, bw], axis=1)
    e = wrist_errors(stepper, out.reshape(-1, n), np.repeat(T, 2 * K, axis=0)).reshape(M, 2 * K)
    return np.concatenate([C, out], axis=1), np.concatenate([E, e], axis=1)


def tracked_runs(stepper, T: np.ndarray, C: np.ndarray, E: np.ndarray, frame_time: float, tol: float,
                 seeds: int = SWEEP_SEEDS, rng: np.random.Generator | None = None,
                 end_starts: int = END_STARTS, free: tuple[bool, bool] = (True, True)) -> np.ndarray:
    """Continuous candidates within the velocity limits for a stretch of M frames (targets T (M, 30)):
    the tracker itself (`stepper.run`, frame time `frame_time` s) from each of the `seeds` best
    (`ranking` by wrist error, then lower levels' error) of the first frame's candidates C (M, K, n)
    (wrist errors E (M, K)) and, where that end is `free` (first, last: no configuration before or
    after the stretch to join, the clip's start or end), `end_starts` more random starts there
    (`rng`, inside the limits); and backwards (the targets in reverse) from the last frame's. The static sweeps, without
    velocity limits, wander off a branch the tracker did not start on; the tracker follows it and
    the DP can too, without jumps. Returns (M, 2 seeds', n) (seeds' = min(seeds, candidates))."""
    M, K, n = C.shape
    r = stepper.robot
    ends = []
    for m, f in ((0, free[0]), (M - 1, free[1])):
        Cm, Em = C[m], E[m]
        if rng is not None and end_starts and f:
            s0 = rng.uniform(r.limits.lower, r.limits.upper, (1, end_starts, n))
            Cx, Ex = candidates(stepper, T[[m]], s0, 2 * ITERATIONS)
            Cm, Em = np.concatenate([Cm, Cx[0]]), np.concatenate([Em, Ex[0]])
        Lm = lower_errors(stepper, Cm, np.repeat(T[[m]], len(Cm), axis=0))
        ends.append(list(Cm[ranking(Em, Lm, tol)[:seeds]]))
    Tf, Tb = np.ascontiguousarray(T), np.ascontiguousarray(T[::-1])
    fw = _distinct_runs(lambda q: stepper.run(q, Tf, frame_time), ends[0])
    bw = _distinct_runs(lambda q: stepper.run(q, Tb, frame_time)[::-1], ends[1])
    return np.concatenate([fw, bw], axis=1)


def _distinct_runs(run, starts: list[np.ndarray], tol: float = SAME_START) -> np.ndarray:
    """`run(q) -> (M, n)` from each start -> (M, len(starts), n), run once per distinct start: a start
    within `tol` (rad, every joint) of an earlier one takes that one's run. The best candidates of a
    frame are often one IK solution reached from several seeds (equal to the static IK's accuracy),
    and without a configuration before or after the stretch the sweep's first start is one of them."""
    reps: list[int] = []  # per start, the index of the start whose run it takes
    for j, q in enumerate(starts):
        reps.append(next((i for i in sorted(set(reps)) if np.abs(starts[i] - q).max() <= tol), j))
    runs = {i: run(starts[i]) for i in sorted(set(reps))}
    return np.stack([runs[i] for i in reps], axis=1)


def repair(stepper, T: np.ndarray, Q: np.ndarray, q_start: np.ndarray, frame_time: float, tol: float,
           starts: int = STARTS, rounds: int = ROUNDS, seed: int = 0, sweep_seeds: int = SWEEP_SEEDS,
           clearance=None, lower_tol: float | None = None, first: dict | None = None,
           place: bool = True) -> GlobalRepair:
    """Steps 1-5 of the module docstring on a tracked clip: targets T (N, 30), solution Q (N, n)
    from q_start. Up to `rounds` passes (re-tracking can lag somewhere new). `repaired` marks every
    frame solved globally (its tracked configuration kept where no candidate did better).
    `clearance(Q (M, n)) -> (M,)` m (`robot.collision.clearance_function`): with it, only
    collision-free candidates are chosen. `lower_tol` (m): frames whose lower levels are farther
    off (`lower_errors`) are searched too. `first`: a dict that gets (or, given a repair of the same
    Q, T and start, lends) the first round's multi-start candidates per frame (`repair_lower`
    computes them once for both of its repairs). `place`: ramps placed where they miss least (`ramps`)."""
    r = stepper.robot
    lo, hi = r.limits.lower, r.limits.upper
    step_max = r.limits.velocity * frame_time * stepper.opts.velocity_scale  # the tracker's bounds
    rng = np.random.default_rng(seed)
    N, n = Q.shape
    Q = Q.copy()
    repaired = np.zeros(N, dtype=bool)
    unreachable = np.zeros(N, dtype=bool)
    blocked = np.zeros(N, dtype=bool)
    searched = np.zeros(N, dtype=bool)  # frames searched for their lower levels (once)
    wanted = np.zeros(N, dtype=bool)  # frames searched because a wrist lagged (or touched)
    Q0 = Q.copy()
    done = 0
    for done in range(1, rounds + 1):  # noqa: B007 (reported)
        err = wrist_errors(stepper, Q, T)
        lag = (err > tol) & ~unreachable  # newly lagging frames only: re-tracking can lag somewhere new
        if clearance is not None:  # and frames where the tracker needed its collision slack (touching)
            lag |= clearance(Q) < -CLEARANCE_TOL
        if done == 1:  # and frames around a step beyond the velocity limits in the solution given (a
            lag |= jump_frames(Q, step_max)  # splice of two), which `spread_jumps` would ramp off target
        low = np.zeros(N, dtype=bool)
        if lower_tol is not None:
            low = (lower_errors(stepper, Q, T) > lower_tol) & ~searched  # lower levels far off: another branch
        low &= ~lag
        searched |= low  # may reach the wrist as well and them better (the tracker kept its own)
        wanted |= lag
        lag |= low
        if not lag.any():
            done -= 1
            break
        idx = np.flatnonzero(lag)
        M = idx.size
        have = np.zeros(M, dtype=bool) if done > 1 or first is None or "idx" not in first else \
            np.isin(idx, first["idx"])
        new = idx[~have]
        seeds = np.empty((new.size, starts, n))
        seeds[:, 0] = Q[new]
        seeds[:, 1] = np.where((new > 0)[:, None], Q[np.maximum(new - 1, 0)], q_start)
        seeds[:, 2] = Q[np.minimum(new + 1, N - 1)]
        seeds[:, 3] = r.q_calibration
        seeds[:, 4:] = rng.uniform(lo, hi, (new.size, starts - 4, n))
        C, E = np.empty((M, starts, n)), np.empty((M, starts))
        C[~have], E[~have] = candidates(stepper, T[new], seeds)
        if have.any():  # the first round's candidates of another repair of the same clip
            at = np.searchsorted(first["idx"], idx[have])
            C[have], E[have] = first["C"][at], first["E"][at]
        elif done == 1 and first is not None:
            first.update(idx=idx, C=C, E=E)
        L = lower_errors(stepper, C.reshape(-1, n), np.repeat(T[idx], starts, axis=0)).reshape(M, starts)
        pos = {k: i for i, k in enumerate(idx.tolist())}
        for a, b in stretches(lag):
            sel = [pos[k] for k in range(a, b)]
            q_before = Q[a - 1] if a else None
            q_after = Q[b] if b < N else None
            Cs, Es = sweeps(stepper, T[a:b], C[sel], E[sel], q_before, q_after, seeds=sweep_seeds,
                            lower=L[sel], tol=tol)
            Ct = tracked_runs(stepper, T[a:b], C[sel], E[sel], frame_time, tol, sweep_seeds, rng,
                              free=(q_before is None, q_after is None))
            Et = wrist_errors(stepper, Ct.reshape(-1, n), np.repeat(T[a:b], Ct.shape[1], axis=0)).reshape(b - a, -1)
            # the tracked solution itself: kept where no candidate reaches the target better
            Cs, Es = np.concatenate([Q[a:b, None], Cs, Ct], axis=1), np.concatenate([err[a:b, None], Es, Et], axis=1)
            Ks = Cs.shape[1]
            Ls = lower_errors(stepper, Cs.reshape(-1, n), np.repeat(T[a:b], Ks, axis=0)).reshape(b - a, Ks)
            feas = None if clearance is None else feasible_mask(clearance(Cs.reshape(-1, n)).reshape(b - a, Ks))
            pick = branch(Cs, Es, q_before, q_after, step_max, tol, lower_cost(Ls), feas)
            P = Cs[np.arange(b - a), pick]
            if has_jump(P, step_max, q_before, q_after):  # a ramp: does one arm drag the other through it?
                P = arms_apart(stepper, Q, T, a, b, Cs, P, q_before, q_after, step_max, tol, clearance)
            Q[a:b] = P
            unreachable[a:b] = (Es[np.arange(b - a), pick] if np.array_equal(P, Cs[np.arange(b - a), pick])
                                else wrist_errors(stepper, P, T[a:b])) > tol
            if feas is not None:
                blocked[a:b] = unreachable[a:b] & (np.where(feas, np.inf, Es).min(axis=1) <= tol)
            repaired[a:b] = True
            # track again from the branch's end up to the next lagging stretch (or the clip's end); not
            # in the last round, whose re-tracking could lag where no round is left to repair it
            nxt = np.flatnonzero(lag[b:])
            c = b + int(nxt[0]) if nxt.size else N
            if c > b and done < rounds:  # kept only where it lags no more and tracks the elbows no worse
                Qn = stepper.run(Q[b - 1], T[b:c], frame_time)
                lags_new = np.sum(wrist_errors(stepper, Qn, T[b:c]) > tol)
                lags_old = np.sum(wrist_errors(stepper, Q[b:c], T[b:c]) > tol)
                clear = clearance is None or \
                    np.sum(clearance(Qn) < -CLEARANCE_TOL) <= np.sum(clearance(Q[b:c]) < -CLEARANCE_TOL)
                if lags_new <= lags_old and clear and \
                        lower_errors(stepper, Qn, T[b:c]).mean() <= lower_errors(stepper, Q[b:c], T[b:c]).mean():
                    Q[b:c] = Qn
    repaired &= wanted | np.any(Q != Q0, axis=1)  # a frame searched for its lower levels only: where changed
    return ramps(stepper, T, (np.clip(Q, lo, hi), repaired, unreachable, blocked), done, frame_time, tol,
                 clearance, place)


def repair_lower(stepper, T: np.ndarray, Q: np.ndarray, q_start: np.ndarray, frame_time: float, tol: float,
                 clearance=None, lower_tol: float = LOWER_TOL) -> GlobalRepair:
    """`repair` of the lagging wrists; and, where the stack has lower levels the solver keeps (not
    qp) and some frame's are more than `lower_tol` (m, `lower_errors`) off, `repair` with those
    frames searched too (the tracker follows one branch; another may reach the wrists as well and
    the elbows far better). The second is kept where its wrists are no farther from T (summed over
    the clip, within one `tol`), it touches the robot itself in no more frames and its lower levels
    are nearer (mean): the strict priority, over the whole clip. Both share the first round's
    candidates of the frames both search. The two are compared with their jumps ramped over the
    grown windows; the one kept then has its ramps placed where they miss least (`ramps`)."""
    first: dict = {}
    rep = repair(stepper, T, Q, q_start, frame_time, tol, clearance=clearance, first=first, place=False)
    if stepper.opts.solver != "qp" and len(stepper.opts.levels) > 1 and \
            np.any(lower_errors(stepper, Q, T) > lower_tol):
        low = repair(stepper, T, Q, q_start, frame_time, tol, clearance=clearance, lower_tol=lower_tol, first=first,
                     place=False)
        touch = (lambda X: 0) if clearance is None else (lambda X: int(np.sum(clearance(X) < -CLEARANCE_TOL)))
        if wrist_errors(stepper, low.q, T).sum() <= wrist_errors(stepper, rep.q, T).sum() + tol and \
                touch(low.q) <= touch(rep.q) and \
                lower_errors(stepper, low.q, T).mean() < lower_errors(stepper, rep.q, T).mean():
            rep = low
    out = ramps(stepper, T, rep.raw, rep.rounds, frame_time, tol, clearance)  # the choice's ramps placed
    return replace(out, raw=None)  # (N, n) less to hold for the rest of the compile


def reachability(st, tr: Tracked, frame_time: float, tol: float,
                 elbow_for=None, clearance=None) -> tuple[Tracked, GlobalRepair]:
    """The reachability pass of a compile: `repair` where a wrist lags by more than `tol` (m); where
    even that cannot reach the wrist targets, no configuration inside the limits we found does, and
    those targets are replaced by the nearest pose reached (clamped), and, given `elbow_for(side,
    elbow (M, 3), wrist (M, 3)) -> elbow (M, 3)` (retargeting's swivel projection), their elbow
    targets are put where the robot's elbow can be with the wrist there. `clearance`: see `repair`.
    Returns the clip and the repair (its masks: unreachable, solved globally, blocked by collision)."""
    targets, sol = tr.targets, tr.solution
    rep = repair_lower(st, targets.packed(), sol.q, sol.q_start, frame_time, tol, clearance=clearance)
    if not rep.repaired.any():
        return tr, rep
    ach = achieved_poses(st, rep.q)
    if rep.unreachable.any():
        idx = np.flatnonzero(rep.unreachable)
        targets = clamp_to_reached(targets, idx, {k: v[idx] for k, v in ach.items()})
        if elbow_for is not None:
            ep = {s: targets.elbow_pos[s].copy() for s in SIDES}
            for s in SIDES:
                ep[s][idx] = elbow_for(s, ep[s][idx], targets.wrist_pos[s][idx])
            targets = replace(targets, elbow_pos=ep)
    sol = IKSolution(rep.q, sol.q_start, sol.start_error, sol.failed & ~rep.repaired, sol.slack)
    return Tracked(targets, sol, ach, tracking_errors(ach, targets)), rep
