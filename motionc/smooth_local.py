"""Verification rounds local to what is still over a limit (issue 17: long clips in linear time).

`smooth.smooth` slows down, re-plans and re-checks in rounds until no velocity, acceleration, jerk,
position or effort limit is broken. Here, after the first round over the whole clip, a round
re-warps, re-follows (Ruckig) and re-verifies only windows around the segments whose reference or
plan changed: each window runs from the last knot before them where the follower was on the
reference to the first knot after them where the old and the new follower both are (the quintic
and the chase couple neighbours only through the follower's state there). Everything else is the
previous round's samples and verification, moved by whole samples: the warp rounds the time each
changed stretch adds up to whole control samples (`smooth._round_bumps`), so a knot after it keeps
its phase on the sample grid. The work per round is proportional to what is still wrong.

What the rounds change is local too: a joint still over its jerk limit plans with 0.5 % less jerk
in the segments where it is over (not in every segment), and a joint whose forces stay hot plans
gentler in the chases where they are (`acc_seg`, `jerk_seg`: per segment and joint).

The result is verified once more, sample by sample over the whole clip (`smooth._violations`); if
that check disagrees with the windows' (which it should not), `smooth.smooth` runs every round over
the whole clip instead (`full_rounds`).

Over 400 lines: the local rounds and the whole-clip ones they fall back to (and are checked
against) share the round's decisions (what is hot, what is forced, what plans gentler); apart, the
two copies could drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionc import smooth as sm
from motionc.numeric import unique


@dataclass
class Round:
    """What a round leaves for the next: the output (as `smooth.Samples` parts) and its verification."""

    t: np.ndarray  # (K+1,) knot times, s
    M: int  # samples on the reference's timeline
    idx: np.ndarray  # (k,) samples Ruckig planned (sorted)
    over: np.ndarray  # (k, 3, n) their q, qd, qdd
    extra: np.ndarray  # (E, 3, n) samples after the reference's end (coming to rest)
    planned: np.ndarray  # (K,) segments Ruckig planned
    onref: np.ndarray  # (K+1,) the follower on the reference's own state at the knot
    bad: np.ndarray  # (L,) samples over a velocity, acceleration or jerk limit
    tratio: np.ndarray | None  # (L,) largest force / effort limit of each sample (None: no dynamics)
    keep: dict | None = None  # a whole-clip verification's `keep` (`smooth._violations`)


def first_sample(x, dt: float) -> np.ndarray:
    """Index of the first sample (time i dt) at or after each time x: `searchsorted(arange(M) * dt, x)`."""
    x = np.asarray(x, dtype=float)
    i = np.maximum(np.floor(x / dt).astype(np.int64) - 1, 0)
    for _ in range(3):
        i = i + (i * dt < x)
    return i


LAG_TOL = 0.01  # rad: a Ruckig chase lagging its reference by more than this at a knot is slowed down
LAG_GROW = 1.3  # per round, the slow-down added to such a chase (from two segments before it to its end)


def lag_grow(S: sm.Samples, planned: np.ndarray, dt: float) -> np.ndarray | None:
    """Per segment (K,), the factor to grow the slow-down by where the follower lags its reference
    by more than LAG_TOL at a knot (the first sample at or after it; copied segments are the
    reference itself): LAG_GROW over each such chase of Ruckig-planned segments and the two before it
    (where a chase starts, the reference left the follower no room to catch up: slower, it has).
    None where no chase lags."""
    K = len(planned)
    ends = np.flatnonzero(planned) + 1  # knots Ruckig aimed for
    i = first_sample(S.Q.t[ends], dt)
    keep = i < S.M
    ends, i = ends[keep], i[keep]
    if not ends.size:
        return None
    lag = np.abs(S.at(i)[0] - S.Q.evaluate(i * dt, 0)).max(axis=1)
    late = set((ends[lag > LAG_TOL] - 1).tolist())
    if not late:
        return None
    grow = np.ones(K)
    for a, b in sm._runs(np.flatnonzero(planned)):
        if any(a <= k <= b for k in late):
            grow[max(0, a - 2):b + 1] = LAG_GROW
    return grow


def refollow(prev: Round, Q: sm.Quintic, ratio: np.ndarray, dirty: np.ndarray, dt: float, rate: float, lim,
             rest_ends: bool, margin: np.ndarray, force: np.ndarray, seg_scale: np.ndarray,
             acc_seg: np.ndarray | None, jerk_seg: np.ndarray | None, dyn):
    """The round after `prev` in which only the segments `dirty` (K,) changed (reference `Q`, its
    `ratio`s, or their plan's parameters): those windows re-followed and re-verified, the rest moved
    by whole samples. Returns (samples, round, each joint's largest |jerk| and position excursion in
    the windows), or None where the knots after a window do not keep their phase (a full round is
    needed then)."""
    K = len(Q.t) - 1
    t_old, t_new = prev.t, Q.t
    L_old = prev.M + len(prev.extra)
    on_old = np.flatnonzero(prev.onref)
    wins: list[list[int]] = []
    for s0, s1 in sm._runs(np.flatnonzero(dirty)):
        j = np.searchsorted(on_old, s0, side="right") - 1
        k0 = int(on_old[j]) if j >= 0 else 0
        j = np.searchsorted(on_old, s1 + 1, side="left")
        k1 = int(on_old[j]) if j < len(on_old) else K
        if wins and k0 <= wins[-1][1]:
            wins[-1][1] = max(wins[-1][1], k1)
        else:
            wins.append([k0, k1])

    def phase_ok(k):  # the knot keeps its phase on the sample grid
        return abs((t_new[k] - first_sample(t_new[k], dt) * dt) - (t_old[k] - first_sample(t_old[k], dt) * dt)) < 1e-9

    done = []  # (k0, k1, i0 old, i1 old, i0 new, i1 new, samples, planned, onref)
    w = 0
    while w < len(wins):
        k0, k1 = wins[w]
        i0n, i0o = int(first_sample(t_new[k0], dt)), int(first_sample(t_old[k0], dt))
        if k0 > 0 and not phase_ok(k0):
            return None
        grow = 8
        while True:
            if k1 < K:
                i1n, i1o = int(first_sample(t_new[k1], dt)), int(first_sample(t_old[k1], dt))
            else:
                i1n, i1o = int(np.floor(t_new[-1] * rate + 1e-9)) + 1, prev.M
            if i1n - i0n >= 2:
                Qw = sm.Quintic(t=t_new[k0:k1 + 1] - i0n * dt, c=Q.c[k0:k1])
                ts = np.arange(i1n - i0n) * dt
                Sw, pw, ow = sm._follow(Qw, ts, lim, rest_ends and k1 == K, margin, force[k0:k1], 1.0, 1.0,
                                        seg_scale[k0:k1], ratio[k0:k1],
                                        None if acc_seg is None else acc_seg[k0:k1],
                                        None if jerk_seg is None else jerk_seg[k0:k1])
                if k1 == K or ow[-1]:
                    break
            elif k1 == K:  # fewer than 2 samples from k0 to the clip's end: a whole-clip round
                return None
            # not back on the reference at k1: on to a later knot where the old follower was
            j = np.searchsorted(on_old, k1 + grow, side="left")
            k1 = int(on_old[j]) if j < len(on_old) else K
            grow *= 2
            while w + 1 < len(wins) and wins[w + 1][0] <= k1:
                k1 = max(k1, wins.pop(w + 1)[1])
        if k1 < K and not phase_ok(k1):
            return None
        done.append((k0, k1, i0o, i1o, i0n, i1n, Sw, pw, ow))
        w += 1
    # the new output: the old one between the windows (moved by whole samples), the windows' own
    last_to_end = bool(done) and done[-1][1] == K
    M_new = done[-1][5] if last_to_end else prev.M + (done[-1][5] - done[-1][3] if done else 0)
    if M_new != int(np.floor(t_new[-1] * rate + 1e-9)) + 1:
        return None
    extra = done[-1][6].extra if last_to_end else prev.extra
    L_new = M_new + len(extra)
    idx_p, over_p = [], []
    bad = np.zeros(L_new, dtype=bool)
    tratio = None if prev.tratio is None else np.zeros(L_new)
    planned, onref = prev.planned.copy(), prev.onref.copy()
    pos, shift = 0, 0

    def keep(a, b, shift):  # old samples a..b-1 (reference timeline and after), moved by `shift`
        lo, hi = np.searchsorted(prev.idx, (a, b))
        idx_p.append(prev.idx[lo:hi] + shift)
        over_p.append(prev.over[lo:hi])
        bad[a + shift:b + shift] = prev.bad[a:b]
        if tratio is not None:
            tratio[a + shift:b + shift] = prev.tratio[a:b]

    for k0, k1, i0o, i1o, i0n, _i1n, Sw, pw, ow in done:
        if i0n - i0o != shift:  # the samples between two windows moved by one whole number of samples
            return None
        keep(pos, i0o, shift)
        idx_p.append(Sw.idx + i0n)
        over_p.append(Sw.over)
        planned[k0:k1], onref[k0:k1 + 1] = pw, ow
        pos, shift = i1o, _i1n - i1o
    if not last_to_end:
        keep(pos, L_old, shift)
    n = Q.c.shape[2]
    S = sm.Samples(Q, dt, M_new, np.concatenate(idx_p) if idx_p else np.zeros(0, np.int64),
                   np.concatenate(over_p) if over_p else np.zeros((0, 3, n)), extra)
    jerk, pos_over = np.zeros(n), np.full(n, -np.inf)
    for _k0, k1, _i0o, _i1o, i0n, i1n, *_ in done:
        lo, hi = max(0, i0n - 3), (L_new if k1 == K else min(L_new, i1n + 3))
        b, r, j, o = sm._violations(S, dt, lim, dyn, lo, hi)
        bad[lo:hi] = b
        if tratio is not None:
            tratio[lo:hi] = r
        jerk, pos_over = np.maximum(jerk, j), np.maximum(pos_over, o)
    return S, Round(t_new, M_new, S.idx, S.over, extra, planned, onref, bad, tratio), jerk, pos_over


def _widen(margin: np.ndarray, pos_over: np.ndarray, lim) -> np.ndarray:
    """Joints that overshot a position limit: a wider margin (at most a fifth of the range)."""
    return np.minimum(np.where(pos_over > 1e-9, 4 * (margin + pos_over), margin), 0.2 * (lim.upper - lim.lower))


def hot_growth(S: sm.Samples, tratio: np.ndarray, n_ts: int, planned: np.ndarray, seg_of, sigma_tau: np.ndarray,
               seg_scale: np.ndarray, dynamics):
    """One round's slow-down for forces, shared by `local_rounds` and `full_rounds`: the samples (of the
    first `n_ts`) whose torque ratio `tratio` is over HOT_SHARE (half the room kept for the controller)
    and that slowing can help (`sm._fixable`: only joints whose gravity is within HOT_SHARE), their
    segments k (`seg_of`), each hot interval's need and its neighbours' grown by sqrt(r / TORQUE_SHARE)
    x 1.02 (the warp spreads them; for forces to at most STRETCH_MAX), and, since Ruckig's segments use
    the kinematic limits whatever the timing, the hot Ruckig-planned ones (pl = planned[k]; and the one
    before each, whose chase it continues) with limits scaled as a slow-down would (`sm._scale_planned`).
    Returns (hot, k, pl, sigma_tau, seg_scale); with no hot sample, (empty, None, None, unchanged)."""
    hot = np.flatnonzero(tratio > sm.HOT_SHARE)
    hot = hot[hot < n_ts]
    if hot.size:
        hot, r_hot = sm._fixable(S, hot, dynamics)
    if not hot.size:
        return hot, None, None, sigma_tau, seg_scale
    k = seg_of(hot)
    grow = np.ones(len(seg_scale))
    np.maximum.at(grow, k, np.sqrt(r_hot / sm.TORQUE_SHARE) * 1.02)
    grow = np.maximum(grow, np.maximum(np.roll(grow, 1), np.roll(grow, -1)))  # and neighbours
    sigma_tau = np.minimum(sigma_tau * grow, np.maximum(sigma_tau, sm.STRETCH_MAX))
    pl = planned[k]
    if pl.any():
        seg_scale = sm._scale_planned(seg_scale, k[pl], S, hot[pl], dynamics)
    return hot, k, pl, sigma_tau, seg_scale


def local_rounds(t_ik, q_k, v, a, sigma_tau, lim, window, h_ik, tdyn, tau0, ratio0, spare, Q, t, scale, dynamics,
                 rate, rest_ends) -> dict | None:
    """`full_rounds`' rounds, the first over the whole clip and the later ones over windows
    around what changed (`refollow`); the result verified once more over the whole clip. Returns
    the same dict, or None where that last check disagrees with the windows' (a full run is needed)."""
    dt = 1.0 / rate
    K = len(t) - 1
    n = len(lim.lower)
    ratio = ratio0
    force = np.zeros(K, dtype=bool)
    margin = np.full(n, sm.MARGIN)
    seg_scale = np.ones(K)  # per segment, Ruckig's limits as if slowed by 1 / x (forces over in its plan)
    acc_seg = jerk_seg = None  # (K, n) once a round lowers them: per segment and joint
    wstate: dict = {"filled": spare}  # the unwarped reference's coefficients: a build at slow-down 1
    pool: list = []  # coefficient arrays (K, 6, n) no round holds any more: refilled in place (a fresh one of
    # a long clip costs its page faults)
    prev, dirty = None, None
    repairs, best, best_round, best_whole, whole, best_keep = 0, None, 0, True, True, None
    S = planned = tratio = bad = pos_over = None
    for _round in range(sm.ROUNDS_TAU if dynamics is not None else 5):
        if dynamics is not None and _round - best_round > sm.STALL_ROUNDS:
            break
        if scale:
            if Q is not None and Q.c is not spare and (best is None or best[1].Q.c is not Q.c):
                pool.append(Q.c)  # the previous round's coefficients, unless the best round holds them
            Q = S = res = None  # the previous round's reference and samples go before the next are built
            buf = spare if spare is not None else (pool.pop() if pool else None)
            t, Q, sigma_tau, ratio, segs = sm._warp(t_ik, q_k, v, a, sigma_tau, lim, window, h_ik, tdyn, tau0, None,
                                                    ratio0, buf, state=wstate,
                                                    round_dt=dt if prev is not None else None)
            spare = buf = None
            if dirty is not None:
                dirty[segs] = True
        res = None
        if prev is not None:
            res = refollow(prev, Q, ratio, dirty, dt, rate, lim, rest_ends, margin, force, seg_scale, acc_seg,
                           jerk_seg, dynamics)
            if res is not None:
                S, cur, jerk_peak, pos_over = res
                if np.any(pos_over > 1e-9):
                    margin, res = _widen(margin, pos_over, lim), None
        if res is None:  # over the whole clip
            M = int(np.floor(t[-1] * rate + 1e-9)) + 1
            ts = np.arange(M) * dt
            for _ in range(4):
                S, planned, onref = sm._follow(Q, ts, lim, rest_ends, margin, force, 1.0, 1.0, seg_scale, ratio,
                                               acc_seg, jerk_seg)
                kept: dict = {}
                bad, tratio, jerk_peak, pos_over = sm._violations(S, dt, lim, dynamics, keep=kept)
                if np.all(pos_over <= 1e-9):
                    break
                margin = _widen(margin, pos_over, lim)
            cur = Round(t, M, S.idx, S.over, S.extra, planned, onref, bad, tratio, kept)
        prev, whole = cur, res is None  # (whole: this round's verification was over the whole clip)
        planned, bad, tratio = cur.planned, cur.bad, cur.tratio
        pos_ok = float(pos_over.max()) <= 1e-9
        if tratio is not None and pos_ok and not bad.any() and (best is None or tratio.max() < best[0]):
            if best is not None and best[1].Q.c is not Q.c:
                pool.append(best[1].Q.c)  # the earlier best's coefficients are free now
            best = (float(tratio.max()), S, planned, t, tratio,
                    (margin.copy(), force.copy(), np.ones(n), np.ones(n), seg_scale.copy(),
                     None if acc_seg is None else acc_seg.copy(), None if jerk_seg is None else jerk_seg.copy()))
            best_round, best_whole, best_keep = _round, whole, cur.keep
        n_ts = cur.M

        def seg_of(i, t=t):  # the segment of samples i (only those asked for: no per-sample array)
            return np.clip(np.searchsorted(t, i * dt, side="right") - 1, 0, K - 1)

        force_old, scale_old = force.copy(), seg_scale.copy()
        dirty = np.zeros(K, dtype=bool)
        fix_t = np.zeros(K, dtype=bool)
        if scale and tratio is not None:
            hot, k, pl, sigma_tau, seg_scale = hot_growth(S, tratio, n_ts, planned, seg_of, sigma_tau, seg_scale,
                                                          dynamics)
            if hot.size:
                if pl.any() and best is not None and best_round != _round:
                    # no lower peak this round: the joints over their limits there plan gentler in that
                    # chase (the segment and the one before it), not everywhere
                    tau_hot = dynamics.inverse(*S.at(hot[pl]))
                    b = np.where(tau_hot >= 0, dynamics.limits.upper, -dynamics.limits.lower)
                    hj = np.abs(tau_hot) > sm.HOT_SHARE * b
                    mask = np.zeros((K, n), dtype=bool)
                    for kk in (k[pl], np.maximum(k[pl] - 1, 0)):
                        np.logical_or.at(mask, kk, hj)
                    acc_seg = np.ones((K, n)) if acc_seg is None else acc_seg
                    acc_seg[mask] *= 0.8
                    dirty |= mask.any(axis=1)
                fix_t[k] = True
        if scale and not bad.any():  # a chase that lags its reference: slower there, so it catches up
            lg = lag_grow(S, planned, dt)
            if lg is not None:
                sigma_tau = np.minimum(sigma_tau * lg, np.maximum(sigma_tau, sm.STRETCH_MAX))
                fix_t |= lg > 1.0
        if bad.any():
            idx = np.flatnonzero(bad)
            over_any = False
            if len(S) >= 4:  # the joints over their jerk limit there plan with 0.5 % less in those segments
                st = np.minimum(idx, len(S) - 4)
                q4 = [S.at(st + o)[0] for o in range(4)]
                oj = np.abs(q4[3] - 3 * q4[2] + 3 * q4[1] - q4[0]) / dt**3 > lim.jerk * (1 + 1e-9)
                over_any = bool(oj.any())
                if over_any:
                    if np.any(oj.any(axis=1) & (st + 3 >= n_ts)):
                        return None  # over in the rest at the end (planned with the whole clip's limits)
                    mask = np.zeros((K, n), dtype=bool)
                    for o in range(4):
                        np.logical_or.at(mask, seg_of(st + o), oj)
                    jerk_seg = np.ones((K, n)) if jerk_seg is None else jerk_seg
                    jerk_seg[mask] *= 0.995
                    dirty |= mask.any(axis=1)
            idx = unique(np.clip(np.concatenate([idx + o for o in range(-1, 4)]), 0, len(S) - 1))
            ks = seg_of(idx[idx < n_ts])
            newly = ~force[ks]
            if not newly.any() and not fix_t.any() and not over_any:
                break
            force[ks] = True
        if not bad.any() and not fix_t.any():
            break
        dirty |= (force != force_old) | (seg_scale != scale_old)
        repairs += 1
    # the result (the last round, or the best one as `smooth.smooth` picks it) checked over the whole clip
    use_best = best is not None and (bad.any() or tratio.max() > best[0] or (tdyn is not None and best[0] > 1.0))
    if use_best:
        _, S, planned, t, tratio, _cfg = best
        bad = np.zeros(len(S), dtype=bool)
    if (best_whole if use_best else whole):  # verified over the whole clip in its own round
        return {"S": S, "planned": planned, "t": t, "tratio": tratio, "bad": bad,
                "pos_over": np.zeros(1) if use_best else pos_over, "repairs": repairs, "best": best,
                "keep": best_keep if use_best else cur.keep}
    kept = {}
    fb, ft, _, fo = sm._violations(S, dt, lim, dynamics, keep=kept)
    if not np.array_equal(fb, bad) or (use_best and float(fo.max()) > 1e-9):
        return None
    if ft is not None and abs(float(ft.max()) - float(tratio.max())) > 1e-9:
        return None
    if use_best:
        best = (best[0], S, planned, t, ft, best[5])
    return {"S": S, "planned": planned, "t": t, "tratio": ft, "bad": fb, "pos_over": fo, "repairs": repairs,
            "best": best, "keep": kept}


def full_rounds(t_ik, q_k, v, a, sigma_tau, lim, window, h_ik, tdyn, tau0, ratio0, spare, Q, t, scale, dynamics,
                 rate, rest_ends) -> dict:
    """The verification rounds, each over the whole clip (re-warp, re-follow, re-verify everything;
    a joint over its jerk limit, or whose forces stay hot, plans gentler everywhere): the reference
    `local_rounds` is checked against, and its fallback. Returns the last round's
    samples, planned segments, knot times, force ratios, breaches and position excursions, the
    number of repairs and the best round (`best`: lowest force peak within every kinematic limit)."""
    dt = 1.0 / rate
    K = len(t) - 1
    ratio = ratio0
    force = np.zeros(K, dtype=bool)
    margin = np.full(len(lim.lower), sm.MARGIN)
    # Ruckig's states at a target are exact to ~1e-8 rad, which the third finite difference at 2 ms
    # amplifies to ~1e-3 of a 2000 rad/s^3 limit: a joint still over its jerk limit plans with 0.5% less
    jerk_share = np.ones(len(lim.lower))
    acc_share = np.ones(len(lim.lower))  # lowered for joints whose forces stay hot (Ruckig's segments)
    seg_scale = np.ones(K)  # per segment, Ruckig's limits as if slowed by 1 / x (forces over in its plan)
    repairs = 0
    best = None  # the round with the lowest force peak among those within every kinematic limit
    best_round = 0
    # with dynamics, up to sm.ROUNDS_TAU rounds while the force peak still improves (cmu clips: <= 4;
    # random clips whose forces Ruckig's segments raise: up to ~20; 12 rounds left 5 of 40 over a limit)
    for _round in range(sm.ROUNDS_TAU if dynamics is not None else 5):
        if dynamics is not None and _round - best_round > sm.STALL_ROUNDS:
            break
        if scale:
            Q = S = None  # the previous round's reference and samples go before the next are built
            t, Q, sigma_tau, ratio, _ = sm._warp(t_ik, q_k, v, a, sigma_tau, lim, window, h_ik, tdyn, tau0, None,
                                                 ratio0, spare)
            spare = None  # later rounds' references get their own (an earlier round's may be kept as the best)
        M = int(np.floor(t[-1] * rate + 1e-9)) + 1
        ts = np.arange(M) * dt
        for _ in range(4):  # (the verification's pass over the samples also gives their position excursions)
            S, planned, _ = sm._follow(Q, ts, lim, rest_ends, margin, force, jerk_share, acc_share, seg_scale, ratio)
            bad, tratio, jerk_peak, pos_over = sm._violations(S, dt, lim, dynamics)
            if np.all(pos_over <= 1e-9):
                break
            # joints that overshot: a wider margin (at most a fifth of the range)
            margin = np.minimum(np.where(pos_over > 1e-9, 4 * (margin + pos_over), margin),
                                0.2 * (lim.upper - lim.lower))
        pos_ok = float(pos_over.max()) <= 1e-9
        if tratio is not None and pos_ok and not bad.any() and (best is None or tratio.max() < best[0]):
            best = (float(tratio.max()), S, planned, t, tratio,
                    (margin.copy(), force.copy(), jerk_share.copy(), acc_share.copy(), seg_scale.copy(), None, None))
            best_round = _round
        n_ts = len(ts)

        def seg_of(i, t=t):  # the segment of samples i (only those asked for: no per-sample array)
            return np.clip(np.searchsorted(t, i * dt, side="right") - 1, 0, K - 1)

        fix_t = np.zeros(K, dtype=bool)
        if scale and tratio is not None:
            hot, k, pl, sigma_tau, seg_scale = hot_growth(S, tratio, n_ts, planned, seg_of, sigma_tau, seg_scale,
                                                          dynamics)
            if hot.size:
                if pl.any() and best is not None and best_round != _round:
                    # no lower peak this round (the breach moved to another chase): the joints over their
                    # limits there plan gentler everywhere
                    tau_hot = dynamics.inverse(*S.at(hot[pl]))
                    b = np.where(tau_hot >= 0, dynamics.limits.upper, -dynamics.limits.lower)
                    hot_j = np.any(np.abs(tau_hot) > sm.HOT_SHARE * b, axis=0)
                    acc_share = np.where(hot_j, acc_share * 0.8, acc_share)
                fix_t[k] = True
        if scale and not bad.any():  # a chase that lags its reference: slower there (as `local_rounds`)
            lg = lag_grow(S, planned, dt)
            if lg is not None:
                sigma_tau = np.minimum(sigma_tau * lg, np.maximum(sigma_tau, sm.STRETCH_MAX))
                fix_t |= lg > 1.0
        if bad.any():
            over_j = jerk_peak > lim.jerk * (1 + 1e-9)
            if len(S) >= 4:
                jerk_share = np.where(over_j, jerk_share * 0.995, jerk_share)
            idx = np.flatnonzero(bad)
            idx = unique(np.clip(np.concatenate([idx + o for o in range(-1, 4)]), 0, len(S) - 1))
            ks = seg_of(idx[idx < n_ts])
            newly = ~force[ks]
            if not newly.any() and not fix_t.any() and not (len(S) >= 4 and over_j.any()):
                break
            force[ks] = True
        if not bad.any() and not fix_t.any():
            break
        repairs += 1
    return {"S": S, "planned": planned, "t": t, "tratio": tratio, "bad": bad, "pos_over": pos_over,
            "repairs": repairs, "best": best}
