"""Passes over a tracked clip: wrist first (look-ahead easing of elbow targets), and the helpers the
reachability pass (`motionc.solver.global_ik`, with or without collision avoidance) shares.

Each pass takes a `Tracked` (targets, joint solution, achieved poses, errors) and returns a new one
plus a per-frame mask; steppers are passed in (`motionc.solver.backends`), so the passes never build
code themselves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from motionc.metrics import achieved_poses, tracking_errors
from motionc.retarget import RobotTargets, ease_elbow_targets
from motionc.robot import SIDES
from motionc.solver.backends import InterpretedStepper
from motionc.solver.tracking import IKSolution, solve_clip


@dataclass(frozen=True)
class Tracked:
    """A clip tracked against its targets (root frame)."""

    targets: RobotTargets
    solution: IKSolution
    achieved: dict  # metrics.achieved_poses of solution.q
    errors: dict  # metrics.tracking_errors against targets (m, rad), per side


@dataclass(frozen=True)
class WristFirstParams:
    """Thresholds of the wrist-first pass (`[retarget]` keys of the same names)."""

    abs_pos: float = 1e-4  # m, wrist_first_abs: run the pass when a wrist is tracked worse than this
    abs_rot: float = 1e-3  # rad, wrist_first_abs_rot
    tol_pos: float = 1e-4  # m, wrist_first_tol: worse than the wrist-only QP by more than this
    tol_rot: float = 1e-3  # rad, wrist_first_rot_tol
    lead: float = 0.2  # s, wrist_first_lead: ease from this long before a stretch (then 2x, 4x)


def track(st: InterpretedStepper, targets: RobotTargets, frame_time: float,
          progress: Callable[[int], None] | None = None, clearance=None) -> Tracked:
    """Track `targets` from a start pose (clear of the collision pairs, given their `clearance`,
    `tracking.start_pose`): solution, achieved poses and errors."""
    sol = solve_clip(st, targets.packed(), frame_time, progress, clearance)
    ach = achieved_poses(st, sol.q)
    return Tracked(targets, sol, ach, tracking_errors(ach, targets))


def wrist_errors(err: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per side (2, N): wrist position error (m) and orientation error (rad)."""
    return (np.stack([err[f"{s}_wrist_pos"] for s in SIDES]), np.stack([err[f"{s}_wrist_rot"] for s in SIDES]))


REJOIN_TOL = 1e-9  # rad: a trial this close to the current solution at a frame has rejoined it


def _until_rejoined(st: InterpretedStepper, q_from: np.ndarray, targets: RobotTargets, elbow: dict, trial: dict,
                    a: int, hi: int, Q: np.ndarray, frame_time: float, block: int):
    """Track frames a.. from `q_from` with the elbow targets `trial` on a..hi-1 and `elbow` after,
    only until the solution rejoins the current one `Q` (every joint within REJOIN_TOL), in blocks of
    `block` frames after hi: the cost of a trial is its window, not the rest of the clip.
    Returns (Q, failed, slack) of frames a..j-1, and j (the frame where it rejoined, or N)."""
    N = len(Q)
    parts, fails, slacks = [], [], []
    lo, stop, q = a, hi, q_from
    while True:
        el = {s: trial[s][lo - a:stop - a] if lo < hi else elbow[s][lo:stop] for s in SIDES}
        T = replace(frames(targets, slice(lo, stop)), elbow_tracked=el).packed()
        Qb = st.run(q, T, frame_time)
        fb, sb = st.last_failed.copy(), st.last_slack.copy()
        if lo >= hi:  # past the eased frames: has it rejoined?
            same = np.flatnonzero(np.abs(Qb - Q[lo:stop]).max(axis=1) <= REJOIN_TOL)
            if same.size:
                m = int(same[0])
                parts.append(Qb[:m]), fails.append(fb[:m]), slacks.append(sb[:m])
                return np.concatenate(parts), np.concatenate(fails), np.concatenate(slacks), lo + m
        parts.append(Qb), fails.append(fb), slacks.append(sb)
        if stop >= N:
            return np.concatenate(parts), np.concatenate(fails), np.concatenate(slacks), N
        lo, stop, q = stop, min(N, stop + block), Qb[-1]
        block *= 2  # a trial that takes long to rejoin costs O(its length), not O(length / block) calls


def frames(t: RobotTargets, sl: slice) -> RobotTargets:
    """The targets of frames `sl`."""
    def cut(d):
        return None if d is None else {s: v[sl] for s, v in d.items()}
    return RobotTargets(cut(t.wrist_pos), cut(t.wrist_rot), cut(t.elbow_pos), t.clamped[sl], t.rate_limited[sl],
                        t.bend_limited[sl], cut(t.elbow_tracked), cut(t.wrist_pos_mapped), cut(t.elbow_pos_mapped))


def clamp_to_reached(targets: RobotTargets, idx: np.ndarray, reached: dict) -> RobotTargets:
    """The targets with the wrist poses of frames `idx` replaced by the poses reached there
    (`reached`: achieved poses of those frames, in `idx` order) and those frames marked clamped."""
    wp = {s: targets.wrist_pos[s].copy() for s in SIDES}
    wr = {s: targets.wrist_rot[s].copy() for s in SIDES}
    for s in SIDES:
        wp[s][idx] = reached[f"{s}_wrist_pos"]
        wr[s][idx] = reached[f"{s}_wrist_rot"]
    clamped = targets.clamped.copy()
    clamped[idx] = True
    return replace(targets, wrist_pos=wp, wrist_rot=wr, clamped=clamped)


def wrist_first(st: InterpretedStepper, wrist_only: Callable[[], InterpretedStepper], tr: Tracked,
                frame_time: float, orientation_weight: float,
                p: WristFirstParams = WristFirstParams()) -> tuple[Tracked, np.ndarray]:
    """Strict priority across frames. The elbow level lives in the wrist level's null space at every
    frame, but it can lead an arm where, some frames later, joint position and velocity limits cost
    wrist accuracy that the wrist-only solver keeps. This tool sees the whole clip, so it looks ahead:
    when a wrist is tracked worse than `p.abs_pos` m / `p.abs_rot` rad somewhere, it runs the wrist-only
    QP (`wrist_only()`, called only then) from the same start; around each stretch of frames where
    ours tracks a wrist worse than that (by `p.tol_pos` m or `p.tol_rot` rad), it eases that side's
    elbow target towards the wrist-only solution's elbow, from `p.lead` s before (then twice, four
    times that), and keeps the easing only if the wrist error (position m + `orientation_weight` m/rad
    x orientation) from there to the end drops.
    Returns the tracked clip and the (N,) eased mask; errors stay against the retargeted elbow
    (`targets.elbow_pos`), the eased ones are `targets.elbow_tracked`."""
    targets, sol, err = tr.targets, tr.solution, tr.errors
    N = len(sol.q)
    eased = np.zeros(N, dtype=bool)
    ep, er = wrist_errors(err)
    if ep.max() <= p.abs_pos and er.max() <= p.abs_rot:
        return tr, eased
    qp = wrist_only()
    Q_qp = qp.run(sol.q_start, targets.packed(), frame_time)
    ach_qp = achieved_poses(qp, Q_qp)
    ep_qp, er_qp = wrist_errors(tracking_errors(ach_qp, targets))
    w_rot = orientation_weight
    worse = (ep > ep_qp + p.tol_pos) | (er > er_qp + p.tol_rot)  # (2, N)
    any_worse = worse.any(axis=0)
    elbow = {s: targets.tracked_elbow[s].copy() for s in SIDES}
    Q = sol.q.copy()
    failed, slack = sol.failed.copy(), sol.slack.copy()
    lead = max(1, int(round(p.lead / frame_time)))
    k = 0
    while k < N:
        bad = np.flatnonzero(any_worse[k:])
        if not bad.size:
            break
        k0 = k + int(bad[0])
        # the stretch: flagged frames closer than the lead to one another
        k1 = k0
        while k1 + 1 < N and any_worse[k1 + 1:min(N, k1 + 1 + lead)].any():
            k1 += 1 + int(np.argmax(any_worse[k1 + 1:min(N, k1 + 1 + lead)]))
        for r in range(3):
            L = lead * 2**r
            # the easing changes frames a..hi-1 only (lead L and cosine ramps of L around the stretch)
            a, hi = max(0, k0 - 2 * L), min(N, k1 + 3 + L)
            mask = worse[:, a:hi].copy()
            mask[:, :k0 - a] = False
            mask[:, k1 + 1 - a:] = False
            trial, changed_any = {}, np.zeros(hi - a, dtype=bool)
            for i, s in enumerate(SIDES):
                trial[s], changed = ease_elbow_targets(elbow[s][a:hi], ach_qp[f"{s}_elbow_pos"][a:hi], mask[i], L, L)
                changed_any |= changed
            q_from = Q[a - 1] if a else sol.q_start
            Qn, fn, sn, j = _until_rejoined(st, q_from, targets, elbow, trial, a, hi, Q, frame_time,
                                            block=max(32, lead))
            ep_n, er_n = wrist_errors(tracking_errors(achieved_poses(st, Qn), frames(targets, slice(a, j))))
            # frames from j on are the current solution's (the trial rejoined it there): compare a..j-1
            base_cost = float(np.sum(ep[:, a:j] + w_rot * er[:, a:j]))
            cost = float(np.sum(ep_n + w_rot * er_n))
            if cost < base_cost - 1e-12:
                for s in SIDES:
                    elbow[s][a:hi] = trial[s]
                Q[a:j], failed[a:j], slack[a:j] = Qn, fn, sn
                ep[:, a:j], er[:, a:j] = ep_n, er_n
                eased[a:hi] |= changed_any
                worse[:, a:j] = (ep[:, a:j] > ep_qp[:, a:j] + p.tol_pos) | (er[:, a:j] > er_qp[:, a:j] + p.tol_rot)
                any_worse[a:j] = worse[:, a:j].any(axis=0)
                break
        k = k1 + 1
    if not eased.any():
        return tr, eased
    targets = replace(targets, elbow_tracked=elbow)
    sol = IKSolution(Q, sol.q_start, sol.start_error, failed, slack)
    ach = achieved_poses(st, Q)
    return Tracked(targets, sol, ach, tracking_errors(ach, targets)), eased
