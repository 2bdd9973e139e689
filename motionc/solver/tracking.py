"""Run the per-frame HQP over a whole clip: start-pose search, then the frame loop.

The frame loop never runs in Python: the interpreted backend chains frames with `mapaccum` (one
call per 512-frame chunk, for the progress bar), the compiled backend loops in C (one call per clip).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from motionc import layout
from motionc.robot import SIDES
from motionc.solver.backends import InterpretedStepper

START_CANDIDATES = 12
START_ITERATIONS = 40
START_TOLERANCE = 0.005  # m
START_CLEARANCE_TOL = 1e-3  # m: a start this far inside a collision pair's d_safe still counts as clear
# (global_ik.CLEARANCE_TOL, the same for the reachability pass's candidates)


@dataclass(frozen=True)
class IKSolution:
    q: np.ndarray  # (N, n) rad, joint positions after each frame
    q_start: np.ndarray  # (n,) the configuration the clip starts from
    start_error: float  # m, summed wrist position error of the start pose on frame 0
    failed: np.ndarray  # (N,) bool, the step failed (QP setup or a non-finite result): configuration held
    slack: np.ndarray  # (N,) m, the largest collision-constraint slack used in the frame (0: none)


def start_pose(stepper: InterpretedStepper, t0: np.ndarray, seed: int = 0,
               clearance=None) -> tuple[np.ndarray, float]:
    """A start configuration for frame 0's targets: multi-start (calibration pose plus seeded random
    configurations), each converged without velocity limits; of those within 5 mm of the lowest
    summed wrist error, the one nearest the calibration pose (normalised by joint range) wins: a
    start in an odd branch (joints at their limits) makes the whole clip track badly.
    `clearance(Q (K, n)) -> (K,)` m (`robot.collision.clearance_function`), if given: only starts
    clear of the collision pairs (within START_CLEARANCE_TOL) are chosen, when there are any (a start
    touching the robot itself makes the tracker start on its slack, and the reachability pass then
    replaces those frames by collision-free candidates far from the targets). Each arm picking its
    own start (the arms' joints are disjoint) was measured and left out: docs/benchmarks.md, "The
    HQP's wrist no worse than the wrist-only QP's"."""
    r = stepper.robot
    rng = np.random.default_rng(seed)
    lo, hi = r.limits.lower, r.limits.upper
    cands = np.vstack([r.q_calibration, rng.uniform(lo, hi, (START_CANDIDATES - 1, r.nq))])
    Q = _converge(stepper, cands, t0)
    err = _side_errors(stepper, Q, t0).sum(axis=0)  # (K,) m
    if clearance is not None:
        clear = clearance(Q) >= -START_CLEARANCE_TOL
        if clear.any():  # none clear: chosen as without clearance
            err = np.where(clear, err, np.inf)
    dev = np.sum(((Q - r.q_calibration) / (hi - lo)) ** 2, axis=1)
    best = int(np.argmin(np.where(err <= err.min() + START_TOLERANCE, dev, np.inf)))
    return Q[best], float(err[best])


def _converge(stepper: InterpretedStepper, Q0: np.ndarray, t0: np.ndarray) -> np.ndarray:
    """Configurations (K, n) after START_ITERATIONS steps towards frame targets t0 (30,) without velocity limits."""
    T = np.broadcast_to(t0, (len(Q0), START_ITERATIONS, t0.size))
    return stepper.run_last(np.ascontiguousarray(Q0), np.ascontiguousarray(T), 1.0, 1e6)


def _side_errors(stepper: InterpretedStepper, Q: np.ndarray, t0: np.ndarray) -> np.ndarray:
    """(2, K) wrist position errors (m) of configurations Q (K, n) to frame targets t0 (30,), per side (SIDES)."""
    out = stepper.poses(Q)
    return np.stack([np.linalg.norm(np.asarray(out[layout.FK_OUTPUTS.index(f"{s}_wrist_pos")]).T
                                    - t0[layout.SLICES[f"{s}_wrist_pos"]], axis=1) for s in SIDES])


def static_ik(stepper: InterpretedStepper, targets: np.ndarray, q_init: np.ndarray,
              iterations: int = START_ITERATIONS) -> np.ndarray:
    """Per-frame IK without velocity limits (position limits hard): (M, 30) targets from (M, n)
    initial configurations -> (M, n)."""
    T = np.repeat(targets[:, None, :], iterations, axis=1)
    return stepper.run_last(q_init, T, 1.0, 1e6)


def solve_clip(stepper: InterpretedStepper, targets: np.ndarray, frame_time: float,
               progress: Callable[[int], None] | None = None, clearance=None) -> IKSolution:
    """Joint positions for every frame of `targets` (N, 30); `clearance`: see `start_pose`."""
    q0, e0 = start_pose(stepper, targets[0], clearance=clearance)
    Q = stepper.run(q0, targets, frame_time, progress=progress)
    return IKSolution(q=Q, q_start=q0, start_error=e0, failed=stepper.last_failed.copy(),
                      slack=stepper.last_slack.copy())
