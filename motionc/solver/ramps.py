"""Jumps the reachability pass's branch keeps, and the arms apart (`global_ik`): the repair's
result (`GlobalRepair`), its jumps ramped (`ramps`, each ramp where it costs the wrists least:
`ramp_miss`), and each arm's branch chosen again with the other held where the branch jumps
(`arms_apart`: an arm's detour around a collision must not drag the other arm through a jump whose
ramp misses that wrist; issue 18, Ruina cmu_max_131_03)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionc.robot import SIDES
from motionc.solver.dp import (
    CLEARANCE_TOL,
    feasible_mask,
    lower_cost,
    lower_errors,
    per_arm,
    side_errors,
    spread_jumps,
)

TOUCH = 1e3  # m: a ramp frame touching the robot costs more than any wrist error (`ramp_miss`)


@dataclass(frozen=True)
class GlobalRepair:
    q: np.ndarray  # (N, n) rad, joint solution after repair
    repaired: np.ndarray  # (N,) bool, frames solved globally
    unreachable: np.ndarray  # (N,) bool, repaired frames whose best candidate still misses the wrist target
    rounds: int
    blocked: np.ndarray | None = None  # (N,) bool, unreachable frames a colliding candidate reaches
    raw: tuple | None = None  # (q, repaired, unreachable, blocked) before the jumps were ramped (`ramps`)


def ramp_miss(stepper, T: np.ndarray, clearance=None):
    """`dp.spread_jumps`'s `miss` for trials X (S, w, n) of frames lo..: with `clearance`, the frames
    touching the robot itself first (TOUCH per frame), then both wrists' position errors (m) to
    targets T (N, 30), summed."""
    def miss(X: np.ndarray, lo: int) -> np.ndarray:
        S, w, n = X.shape
        flat = X.reshape(-1, n)
        e = side_errors(stepper, flat, np.tile(T[lo:lo + w], (S, 1))).sum(axis=0)
        if clearance is not None:
            e = e + TOUCH * (clearance(flat) < -CLEARANCE_TOL)
        return e.reshape(S, w).sum(axis=1)
    return miss


def ramps(stepper, T: np.ndarray, raw: tuple, rounds: int, frame_time: float, tol: float, clearance=None,
          place: bool = True) -> GlobalRepair:
    """The repair `raw` = (Q (N, n) inside the limits, repaired, unreachable, blocked masks) with its
    jumps ramped (`spread_jumps`, each arm on its own); with `place`, each ramp where it costs the
    wrists least (`ramp_miss`; moved only for a gain over `tol`, m summed), else the grown one. Ramp
    frames that miss their targets are unreachable."""
    Q, repaired, unreachable, blocked = (x.copy() for x in raw)
    r = stepper.robot
    step_max = r.limits.velocity * frame_time * stepper.opts.velocity_scale  # the tracker's bounds, as the repair's
    Q, ramped = spread_jumps(Q, step_max, [r.arm_indices(s) for s in SIDES],
                             ramp_miss(stepper, T, clearance) if place else None, tol)
    if ramped.any():  # ramp frames miss their targets
        repaired |= ramped
        unreachable |= ramped & (side_errors(stepper, Q, T).max(axis=0) > tol)
    return GlobalRepair(Q, repaired, unreachable, rounds, blocked & unreachable, raw)


def arms_apart(stepper, Q: np.ndarray, T: np.ndarray, a: int, b: int, C: np.ndarray, P: np.ndarray,
               q_before, q_after, step_max: np.ndarray, tol: float, clearance=None) -> np.ndarray:
    """`dp.per_arm` on the branch P (M, n) that `branch` chose for frames a..b-1 of Q (N, n) (targets T
    (N, 30)) among candidates C (M, K, n): each arm's own wrist error, the lower levels and the
    collision pairs of the combined configurations. An arm's new path is kept only where, with the
    jumps ramped (`spread_jumps`, frames around the stretch included), no frame's wrist (either side)
    ends more than `tol` farther from its target than with P, and no more frames touch the robot."""
    r = stepper.robot
    groups = [r.arm_indices(s) for s in SIDES]
    M, K, n = C.shape
    TK = np.repeat(T[a:b], K, axis=0)

    def costs(i, Ci):
        X = Ci.reshape(-1, n)
        feas = None if clearance is None else feasible_mask(clearance(X).reshape(M, K))
        return (side_errors(stepper, X, TK)[i].reshape(M, K), lower_cost(lower_errors(stepper, X, TK).reshape(M, K)),
                feas)

    def pad(Pn):  # frames either side a ramp of the stretch's jumps may reach (about its jump's ratio)
        X = np.concatenate(([q_before[None]] if q_before is not None else []) + [Pn] +
                           ([q_after[None]] if q_after is not None else []))
        return int(np.ceil((np.abs(np.diff(X, axis=0)) / step_max).max(initial=0.0))) + 2

    def accept(new, old):
        w = max(pad(new), pad(old))
        lo, hi = max(0, a - w), min(len(Q), b + w)
        e, touch = [], []
        for Pn in (new, old):  # frames lo..hi-1 with the stretch's jumps ramped
            W = Q[lo:hi].copy()
            W[a - lo:b - lo] = Pn
            W = spread_jumps(np.clip(W, r.limits.lower, r.limits.upper), step_max, groups,
                             ramp_miss(stepper, T[lo:hi], clearance), tol)[0]
            e.append(side_errors(stepper, W, T[lo:hi]))
            touch.append(0 if clearance is None else int(np.sum(clearance(W) < -CLEARANCE_TOL)))
        return not np.any(e[0] > e[1] + tol) and touch[0] <= touch[1]

    return per_arm(C, P, groups, costs, q_before, q_after, step_max, tol, accept)
