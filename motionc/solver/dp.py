"""The reachability pass's choice of a continuous branch (`global_ik`): what a candidate and a step
cost, dynamic programming over the candidates of a stretch, the candidates' order, jumps.

Costs, in units of one full-speed step (a joint moving at its velocity limit for one frame):
- a step: `travel_cost`, r^2 per joint up to the velocity limit, linear above, plus
  `VELOCITY_PENALTY` per unit over (the frames `spread_jumps` ramps it over miss their targets);
- level 1 (the wrist): `MISS_WEIGHT` per `tol` by which a candidate misses its target beyond the
  frame's best;
- the lower levels (`lower_errors`, the stack's own weighting: the elbows, and an orientation on a
  lower level in m via `orientation_weight`): `lower_cost`, quadratic up to `ELBOW_SCALE`, linear
  above, so that a far-off elbow never buys a jump (whose ramp misses the wrist) by its square.
Collision (`feasible_mask`): a candidate closer than a pair's d_safe is no candidate.
Arms apart (`per_arm`): a candidate is a whole configuration, so the branch one arm needs (around a
collision) can drag the other arm through a jump it did not need, whose ramp misses that wrist; each
arm's joints are chosen again with the others held, kept only where no frame's wrist ends farther off.
"""

from __future__ import annotations

import numpy as np

from motionc import layout, so3
from motionc.robot import SIDES

ELBOW_SCALE = 0.05  # m: in the DP, an elbow this far off its target costs as much as a full-speed step
# (the lower levels' error, `lower_errors`: an orientation on a lower level in m via orientation_weight)
VELOCITY_PENALTY = 100.0  # DP cost per unit of |dq| / (v_max dt) above 1: about what spreading that
# jump over one more frame costs (`spread_jumps`: a frame MISS_WEIGHT x 100 tol off its target)
MISS_WEIGHT = 1.0  # DP cost per reach_tol by which a candidate misses its frame's target beyond the best one
CLEARANCE_TOL = 1e-3  # m: a candidate this far inside a pair's d_safe still counts as clear (the
# HQP's dampers approach d_safe asymptotically; validation checks contact, d_safe below the surface)


def side_errors(stepper, Q: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(len(SIDES), N) each wrist's position error (m) of configurations Q (N, n) to targets T (N, 30)."""
    out = stepper.poses(Q)
    return np.stack([np.linalg.norm(np.asarray(out[layout.FK_OUTPUTS.index(f"{s}_wrist_pos")]).T
                                    - T[:, layout.SLICES[f"{s}_wrist_pos"]], axis=1) for s in SIDES])


def lower_errors(stepper, Q: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(N,) m: the error of the levels below the first (`stepper.opts.levels[1:]`) of configurations Q
    (N, n) to targets T (N, 30), weighted as the stack weighs its rows (an orientation in m via
    `orientation_weight`): the root sum of squares over those levels' tasks and both sides. It is
    what the HQP's lower levels minimise once level 1 is met (`[elbow]`: the elbows' distances;
    `[wrist orientation, elbow]`: orientation and elbow together)."""
    tasks = {t for lv in stepper.opts.levels[1:] for t in lv}
    out = {k: np.asarray(v) for k, v in zip(layout.FK_OUTPUTS, stepper.poses(Q), strict=True)}
    N = len(Q)
    e2 = np.zeros(N)
    for s in SIDES:
        if "wrist_position" in tasks:
            e2 += np.sum((out[f"{s}_wrist_pos"].T - T[:, layout.SLICES[f"{s}_wrist_pos"]]) ** 2, axis=1)
        if "elbow_position" in tasks:
            e2 += np.sum((out[f"{s}_elbow_pos"].T - T[:, layout.SLICES[f"{s}_elbow_pos"]]) ** 2, axis=1)
        if "wrist_orientation" in tasks:
            R = out[f"{s}_wrist_rot"].reshape(3, N, 3).transpose(1, 0, 2)
            Rt = layout.unpack(T)[f"{s}_wrist_rot"]
            e2 += (stepper.opts.orientation_weight * so3.angle_between(R, Rt)) ** 2
    return np.sqrt(e2)


def travel_cost(r: np.ndarray) -> np.ndarray:
    """(..., n) joint steps in units of the velocity limit per frame (|dq| / (v_max dt)) -> (...):
    r^2 per joint up to 1, linear above (a jump's cost grows with the frames it takes, not their
    square), plus `VELOCITY_PENALTY` per unit of the largest r above 1 (a jump costs about the
    frames `spread_jumps` ramps it over, each missing its target)."""
    travel = np.where(r <= 1.0, r**2, 2.0 * r - 1.0)
    return np.sum(travel, axis=-1) + VELOCITY_PENALTY * np.maximum(r.max(axis=-1) - 1.0, 0.0)


def lower_cost(L: np.ndarray) -> np.ndarray:
    """The DP's cost of lower-level errors L (m, `lower_errors`): (L / ELBOW_SCALE)^2 up to
    ELBOW_SCALE, linear above (as `travel_cost`: a far-off elbow must not buy a jump, whose ramp
    misses the wrist, by the square of its distance)."""
    x = L / ELBOW_SCALE
    return np.where(x <= 1.0, x**2, 2.0 * x - 1.0)


def branch(C: np.ndarray, E: np.ndarray, q_before: np.ndarray | None, q_after: np.ndarray | None,
           step_max: np.ndarray, tol: float, node_cost: np.ndarray | None = None,
           feasible: np.ndarray | None = None) -> np.ndarray:
    """Dynamic programming over candidates C (M, K, n) with wrist errors E (M, K): the path from
    q_before to q_after (either may be None) of least joint travel (`travel_cost`) plus, per
    frame, `MISS_WEIGHT` per `tol` by which a candidate misses the target by more than the frame's
    best does (plus `tol`), plus `node_cost`
    (M, K) per candidate if given (the lower levels' error, `lower_cost`: they still count among
    wrist solutions); `feasible` (M, K) bool, if given, restricts the choice to those candidates
    (each frame needs one). Returns indices (M,)."""
    M, K, _ = C.shape
    ok = np.ones((M, K), dtype=bool) if feasible is None else feasible
    E = np.where(ok, E, np.inf)
    miss = MISS_WEIGHT * np.maximum(E - E.min(axis=1, keepdims=True) - tol, 0.0) / tol
    miss = np.where(ok, miss, 0.0)
    big = 1e12

    def cost(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # (..., n) x (..., n) -> (...)
        return travel_cost(np.abs(a - b) / step_max)

    nc = miss + (0.0 if node_cost is None else node_cost)
    col = _distinct(C, np.broadcast_to(nc, (M, K)), ok)  # each frame's distinct candidates (merged
    if col is not None:  # starts leave copies); the same choice, first copies first (see `_distinct`)
        rows = np.arange(M)[:, None]
        C, nc, ok, K = C[rows, col], np.broadcast_to(nc, (M, K))[rows, col], ok[rows, col], col.shape[1]
    J = np.where(ok[0], nc[0] + (0.0 if q_before is None else cost(C[0], q_before)), big)
    back = np.zeros((M, K), dtype=int)
    for m in range(1, M):
        if (m - 1) % TRAVEL_CHUNK == 0:  # the travel costs of the next frames' transitions, at once
            moves = _transition_costs(C, m, min(M, m + TRAVEL_CHUNK), cost)
        step = moves[(m - 1) % TRAVEL_CHUNK] + J[None, :]  # (K now, K before)
        back[m] = np.argmin(step, axis=1)
        J = np.where(ok[m], nc[m] + step[np.arange(K), back[m]], big)
    if q_after is not None:
        J = J + cost(C[-1], q_after)
    idx = np.empty(M, dtype=int)
    idx[-1] = int(np.argmin(J))
    for m in range(M - 1, 0, -1):
        idx[m - 1] = back[m, idx[m]]
    return idx if col is None else col[np.arange(M), idx]


def _distinct(C: np.ndarray, nc: np.ndarray, ok: np.ndarray) -> np.ndarray | None:
    """(M, U) per frame the indices of candidates C (M, K, n) equal to no earlier one of their frame
    (configuration, node cost nc and feasibility ok, bit for bit), in order, then that frame's copies
    (U: the most distinct ones of a frame); None when no frame has a copy. A copy costs what its
    first does in every transition, so the DP over these columns picks, on every tie, the first
    (lowest-index) candidate as over all K: the same indices, at (U / K)^2 of the transitions."""
    M, K, _ = C.shape
    dup = np.zeros((M, K), dtype=bool)
    for m0 in range(0, M, TRAVEL_CHUNK):
        c, v, f = C[m0:m0 + TRAVEL_CHUNK], nc[m0:m0 + TRAVEL_CHUNK], ok[m0:m0 + TRAVEL_CHUNK]
        same = np.all(c[:, :, None, :] == c[:, None, :, :], axis=3) & (v[:, :, None] == v[:, None, :]) & \
            (f[:, :, None] == f[:, None, :])  # (chunk, K, K)
        dup[m0:m0 + TRAVEL_CHUNK] = np.any(np.tril(same, -1), axis=2)  # equal to an earlier candidate
    U = int(K - dup.sum(axis=1).min())
    if U == K:
        return None
    return np.argsort(dup, axis=1, kind="stable")[:, :U]


TRAVEL_CHUNK = 256  # frames whose transition costs `branch` computes in one array ((chunk, K, K, n) values)


def _transition_costs(C: np.ndarray, m0: int, m1: int, cost) -> np.ndarray:
    """(m1 - m0, K, K) `cost` of every move from a candidate of frame m - 1 to one of frame m, m0 <= m < m1
    ([.., now, before]: the same values as frame by frame)."""
    return cost(C[m0:m1][:, :, None, :], C[m0 - 1:m1 - 1][:, None, :, :])


def ranking(E: np.ndarray, lower: np.ndarray | None = None, tol: float = 0.0) -> np.ndarray:
    """Candidates of one frame, best first: by wrist error E (K,) (m); with `lower` (K,) (m,
    `lower_errors`), those within `tol` of the best wrist error first, by their lower levels' error
    (the strict priority: among configurations that reach the wrist, the one nearest the elbow)."""
    if lower is None:
        return np.argsort(E)
    near = E <= E.min() + tol
    return np.lexsort((np.where(near, lower, E), ~near))


def has_jump(P: np.ndarray, step_max: np.ndarray, q_before: np.ndarray | None = None,
             q_after: np.ndarray | None = None) -> bool:
    """Does path P (M, n), joined to q_before / q_after where given, step beyond the velocity limits?"""
    X = np.concatenate([x for x in (None if q_before is None else q_before[None], P,
                                    None if q_after is None else q_after[None]) if x is not None])
    return bool(np.any(np.abs(np.diff(X, axis=0)) > step_max * (1 + 1e-9)))


def per_arm(C: np.ndarray, P: np.ndarray, groups: list[np.ndarray], costs, q_before: np.ndarray | None,
            q_after: np.ndarray | None, step_max: np.ndarray, tol: float, accept) -> np.ndarray:
    """The branch P (M, n) of candidates C (M, K, n) chosen again one arm at a time: for arm i (joint
    indices `groups[i]`), the candidates with every other joint held on P and arm i's from each of
    C (arm i's wrist error, node cost and feasibility from `costs(i, Ci (M, K, n)) -> (E, node, feasible)`),
    `branch` over arm i's joints alone (the held joints' travel is the same whatever arm i does; a jump
    of arm i is ramped in arm i's joints only, `spread_jumps`); P's own arm is one of the choices. Each
    arm's new path is kept where `accept(new, P)` (the strict priority: no frame's wrist farther off).
    Returns the path (M, n)."""
    M, K, _ = C.shape
    rows = np.arange(M)
    for i, g in enumerate(groups):
        Ci = np.repeat(P[:, None], K, axis=1)
        Ci[:, :, g] = C[:, :, g]
        E, node, feas = costs(i, Ci)
        pick = branch(Ci[:, :, g], E, None if q_before is None else q_before[g],
                      None if q_after is None else q_after[g], step_max[g], tol, node, feas)
        new = Ci[rows, pick]
        if np.any(new != P) and accept(new, P):
            P = new
    return P


def spread_jumps(Q: np.ndarray, step_max: np.ndarray, groups: list[np.ndarray] | None = None,
                 miss=None, tie: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Steps of Q (N, n) beyond the velocity limits (|dq| > step_max, rad per frame) replaced by a
    linear joint-space ramp over as many frames around the step as keep every step within the
    limits (the window grows on alternate sides; clipped at the clip's ends). `groups`: index arrays
    of joints ramped on their own (each arm: a jump of one arm leaves the other on its path); None:
    all joints together. `miss(X (S, w, n), lo) -> (S,)`, if given, is what frames lo..lo+w-1 set to
    X[i] cost (the wrists' errors, m): of the windows of the grown one's width over the step that
    keep the limits, the ramp takes the one that costs least; the grown one unless another costs
    `tie` (m) less, else of those within `tie` of the least the one nearest the grown (no ramp moved
    by rounding: a ramp shifted over a uniform stretch costs the same).
    Returns the new solution and the (N,) mask of frames on a ramp."""
    if groups is not None:
        Q, ramped = Q.copy(), np.zeros(len(Q), dtype=bool)
        free = np.ones(Q.shape[1], dtype=bool)  # the other joints (np.setdiff1d's result; it imports numpy.ma)
        free[np.concatenate(groups).astype(np.int64) if groups else []] = False
        rest = np.flatnonzero(free)
        for j in [g for g in (*groups, rest) if len(g)]:
            def sub(X, lo, j=j):  # the group's ramp frames in the whole configuration (the rest as now)
                F = np.repeat(Q[None, lo:lo + X.shape[1]], len(X), axis=0)
                F[:, :, j] = X
                return miss(F, lo)
            Q[:, j], rj = spread_jumps(Q[:, j], step_max[j], miss=None if miss is None else sub, tie=tie)
            ramped |= rj
        return Q, ramped
    Q = Q.copy()
    N = len(Q)
    ramped = np.zeros(N, dtype=bool)

    def over(a: int, b: int) -> bool:  # does a ramp from Q[a] to Q[b] (b - a steps) exceed the limits?
        return bool(np.any(np.abs(Q[b] - Q[a]) > (b - a) * step_max * (1 + 1e-9)))

    # the steps over the limits, all at once (a ramp changes only frames before its end b, and the scan
    # goes on after b: the steps still ahead keep their verdict)
    ahead = np.flatnonzero(np.any(np.abs(np.diff(Q, axis=0)) > 1 * step_max * (1 + 1e-9), axis=1)) + 1
    k = 1
    for k0 in ahead.tolist():
        if k0 < k or not over(k0 - 1, k0):
            continue
        k = k0
        a, b, left = k - 1, k, True
        while over(a, b) and (a > 0 or b < N - 1):
            if (left and a > 0) or b == N - 1:
                a -= 1
            else:
                b += 1
            left = not left
        w = np.linspace(0.0, 1.0, b - a + 1)[1:-1, None]
        if miss is not None and b - a > 1:  # the same width shifted over the step (k - 1, k)
            starts = [a] + [s for s in range(max(0, k - (b - a)), k) if s != a and s + b - a <= N - 1
                            and not over(s, s + b - a)]
            lo, hi = min(starts) + 1, max(starts) + b - a  # every frame some window ramps: compared as a whole
            X = np.repeat(Q[None, lo:hi], len(starts), axis=0)
            for i, s in enumerate(starts):
                X[i, s + 1 - lo:s + b - a - lo] = (1 - w) * Q[s] + w * Q[s + b - a]
            c = miss(X, lo)
            near = np.flatnonzero(c <= c.min() + tie)  # within `tie` of the least: the one nearest the grown
            s = a if c[0] <= c.min() + tie else starts[int(near[np.argmin(np.abs(np.array(starts)[near] - a))])]
            a, b = s, s + b - a
        Q[a + 1:b] = (1 - w) * Q[a] + w * Q[b]
        ramped[a + 1:b] = True
        k = b + 1
    return Q, ramped


def jump_frames(Q: np.ndarray, step_max: np.ndarray) -> np.ndarray:
    """(N,) the frames of Q (N, n) within k frames of a step of k velocity limits (|dq| / step_max,
    rounded up) or more beyond them: where a continuous path can replace the jump."""
    r = (np.abs(np.diff(Q, axis=0)) / step_max).max(axis=1) if len(Q) > 1 else np.zeros(0)
    out = np.zeros(len(Q), dtype=bool)
    for k in np.flatnonzero(r > 1.0 + 1e-9):
        w = int(np.ceil(r[k]))
        out[max(k + 1 - w, 0):k + 1 + w] = True
    return out


def feasible_mask(clr: np.ndarray) -> np.ndarray:
    """(M, K) clearances (m) -> the candidates that count: clear within CLEARANCE_TOL, or, in a frame
    with none, its clearest."""
    ok = clr >= -CLEARANCE_TOL
    return ok | (~ok.any(axis=1, keepdims=True) & (clr >= clr.max(axis=1, keepdims=True)))
