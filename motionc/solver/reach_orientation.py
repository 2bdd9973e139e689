"""Wrist orientation targets projected into what the arm reaches at the wrist position (issue 18).

With the wrist pose on one level (the paper's [wrist pose] > [elbow]), an orientation target the
arm cannot reach at that wrist position costs the position: the level trades metres for radians
(`orientation_weight`), and every multi-start candidate of the reachability pass trades the same
way, so the frame ends "unreachable" far from a position some configuration inside the limits does
reach (RB-Y1, cmu_iclone_006_15: 36 % of the frames over 50 mm from the mapped wrist, every mapped
wrist inside the sampled reachable volume). This pass, run after the first tracking:
1. frames the reachability pass (`global_ik`) left unreachable: a side's wrist farther than `tol`
   (m) from its position target;
2. the reachable orientation: the clip tracked once more with the wrist position first and the
   orientation below it, with the elbow (`position_first`; hqp-nullspace, the same
   collision rows), from the same start, and repaired as the compile's (`global_ik.repair_lower`,
   position errors: the branch search where this tracker lags too) - a continuous motion inside the
   limits whose orientation is the nearest found with the wrist on its position target;
3. where that tracking reaches the position (within `tol`) on a lagging side, the orientation
   target is replaced by the one it reached, blended in and out along the geodesic over `RAMP`
   frames (no step in the targets), and the frame counted as projected (`project`);
4. the reachability pass again on those targets, from the position-first configurations where
   the targets changed (or, a second try, on the projected frames only); the result whose wrists
   end nearest their position targets is kept, if nearer than after the first pass (distances
   summed over the clip, `position_miss`; `reproject`). Steps 2-4 run twice: with the
   position-first tracker alone and with it repaired globally (step 2); the nearest of the four is kept.
Without unreachable frames nothing runs; compiles with the single-QP solvers (qp, wqp: the paper's
baselines) never run it (`Compiler.position_first`). The orientation the operator's hand asked for (eq. 4)
is what the targets were before; `/ik/status` flags projected frames as repaired (2).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from motionc import so3
from motionc.metrics import achieved_poses, tracking_errors
from motionc.retarget import RobotTargets
from motionc.robot import SIDES
from motionc.solver import global_ik
from motionc.solver.backends import InterpretedStepper
from motionc.solver.passes import Tracked

RAMP = 10  # frames over which a projected orientation is blended in and out


def position_first(levels: tuple[tuple[str, ...], ...]) -> tuple[tuple[str, ...], ...] | None:
    """The levels with the wrist position alone first and the wrist orientation second, merged with
    the tasks of the level after the pose (the elbow), the others after them in their order; None when
    level 1 does not hold both (nothing to project). The elbow shares the orientation's level: a
    strict orientation level below the position spends the arm's whole redundancy on orientations the
    wrist cannot reach and then loses the position frames later (issue 18, RB-Y1 cmu_iclone_006_15:
    wrist 19.8 mm against 0.5 mm merged, once `hqp.feasible_step` stopped discarding lower levels)."""
    if not {"wrist_position", "wrist_orientation"} <= set(levels[0]):
        return None
    rest = tuple(r for r in (tuple(t for t in lv if t not in ("wrist_position", "wrist_orientation"))
                             for lv in levels) if r)
    return (("wrist_position",), ("wrist_orientation", *rest[0]), *rest[1:]) if rest else \
        (("wrist_position",), ("wrist_orientation",))


def blend_weights(mask: np.ndarray, ramp: int) -> np.ndarray:
    """(N,) 1 on the frames of `mask` (N,), falling to 0 over `ramp` frames either side (cosine)."""
    N = len(mask)
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return np.zeros(N)
    j = np.arange(N)
    k = np.searchsorted(idx, j)  # frames to the nearest masked frame: the one at or after j, or before
    d = np.minimum(np.abs(idx[np.minimum(k, idx.size - 1)] - j), np.abs(j - idx[np.maximum(k - 1, 0)]))
    return np.where(d == 0, 1.0, np.where(d < ramp, 0.5 * (1.0 + np.cos(np.pi * d / max(ramp, 1))), 0.0))


def slerp_towards(Ra: np.ndarray, Rb: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) a fraction w (N,) of the geodesic from Ra to Rb (N, 3, 3)."""
    return Ra @ so3.exp(w[:, None] * so3.log(np.swapaxes(Ra, -1, -2) @ Rb))


def project(st_pos: InterpretedStepper, targets: RobotTargets, q_start: np.ndarray, achieved: dict,
            frame_time: float, tol: float, ramp: int = RAMP, global_: bool = True, clearance=None,
            tracked: np.ndarray | None = None) -> tuple[RobotTargets, np.ndarray, np.ndarray, np.ndarray]:
    """Steps 1-3 of the module docstring. `st_pos`: a stepper whose levels are `position_first` of
    the compile's; `achieved`: the poses the compile reached against `targets` (metrics.achieved_poses).
    `global_`: the position-first tracking repaired by `global_ik.repair_lower` (its wrist errors are
    position errors; `clearance` as there) before its orientations are taken: the tracker alone follows
    one branch and can miss positions another reaches (simple_humanoid cmu_iclone_006_15: 75 frames).
    `tracked`: the position-first tracking from `q_start` where the caller already has it (N, n).
    Returns the targets, the (N,) mask of frames whose orientation target was projected, the (N, n)
    configurations of the position-first tracking and the (N,) mask of frames whose targets changed."""
    N = len(targets.clamped)
    lag = {s: np.linalg.norm(achieved[f"{s}_wrist_pos"] - targets.wrist_pos[s], axis=1) > tol for s in SIDES}
    projected = np.zeros(N, dtype=bool)
    changed = np.zeros(N, dtype=bool)
    if not any(m.any() for m in lag.values()):
        return targets, projected, None, changed
    T = targets.packed()
    Qp = st_pos.run(q_start, T, frame_time) if tracked is None else tracked
    if global_:  # the position-first tracker can stick on a branch as the compile's did: repaired globally
        Qp = global_ik.repair_lower(st_pos, T, Qp, q_start, frame_time, tol, clearance=clearance).q
    reach = achieved_poses(st_pos, Qp)
    wr = {s: targets.wrist_rot[s].copy() for s in SIDES}
    for s in SIDES:
        use = lag[s] & (np.linalg.norm(reach[f"{s}_wrist_pos"] - targets.wrist_pos[s], axis=1) <= tol)
        if not use.any():
            continue
        w = blend_weights(use, ramp)
        k = w > 0
        wr[s][k] = slerp_towards(targets.wrist_rot[s][k], reach[f"{s}_wrist_rot"][k], w[k])
        projected |= use
        changed |= k
    return replace(targets, wrist_rot=wr), projected, Qp, changed


def position_miss(st: InterpretedStepper, Q: np.ndarray, targets: RobotTargets) -> float:
    """Both wrists' distances (m) from their position targets, summed over the frames of Q (N, n)."""
    ach = achieved_poses(st, Q)
    return float(sum(np.linalg.norm(ach[f"{s}_wrist_pos"] - targets.wrist_pos[s], axis=1).sum() for s in SIDES))


def reproject(st: InterpretedStepper, st_pos: InterpretedStepper, before: Tracked, after: Tracked,
              rep: global_ik.GlobalRepair, frame_time: float, tol: float, elbow_for=None, clearance=None
              ) -> tuple[Tracked, global_ik.GlobalRepair, np.ndarray]:
    """Steps 1-4 of the module docstring: `before` / `after` the compile's reachability pass (`rep`,
    its repair) with stepper `st`; `elbow_for`, `clearance` as for `global_ik.reachability`. Returns
    the clip, the repair and the (N,) mask of projected frames (all False where nothing was kept)."""
    none = np.zeros(len(rep.q), dtype=bool)
    if not rep.unreachable.any():
        return after, rep, none
    ach = achieved_poses(st, rep.q)
    best = (position_miss(st, rep.q, before.targets), after, rep, none)
    tracked = None
    for global_ in (False, True):  # the position-first tracker alone, and repaired globally: either can end nearer
        targets, projected, Qp, changed = project(st_pos, before.targets, before.solution.q_start, ach, frame_time,
                                                  tol, global_=global_, clearance=clearance, tracked=tracked)
        if global_ and tracked is not None and np.array_equal(Qp, tracked):
            continue  # the repair changed nothing: the same candidates as the tracker's, already tried
        tracked = Qp
        if not projected.any():
            continue
        for start in (changed, projected):  # two starts: the position-first configurations on every frame whose
            Q = rep.q.copy()                # targets changed, or on the projected frames only
            Q[start] = Qp[start]
            ach2 = achieved_poses(st, Q)
            mid = Tracked(targets, replace(before.solution, q=Q), ach2, tracking_errors(ach2, targets))
            tr2, rep2 = global_ik.reachability(st, mid, frame_time, tol, elbow_for, clearance)
            miss = position_miss(st, rep2.q, before.targets)
            if miss < best[0]:
                best = (miss, tr2, replace(rep2, repaired=rep.repaired | rep2.repaired), projected)
    return best[1], best[2], best[3]
