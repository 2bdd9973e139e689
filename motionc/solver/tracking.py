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


@dataclass(frozen=True)
class IKSolution:
    q: np.ndarray  # (N, n) rad, joint positions after each frame
    q_start: np.ndarray  # (n,) the configuration the clip starts from
    start_error: float  # m, summed wrist position error of the start pose on frame 0
    failed: np.ndarray  # (N,) bool, the step failed (QP setup or a non-finite result): configuration held
    slack: np.ndarray  # (N,) m, the largest collision-constraint slack used in the frame (0: none)


def start_pose(stepper: InterpretedStepper, t0: np.ndarray, seed: int = 0) -> tuple[np.ndarray, float]:
    """A start configuration for frame 0's targets: multi-start (calibration pose plus seeded random
    configurations), each converged without velocity limits; of those within 5 mm of the lowest wrist
    error, the one nearest the calibration pose (normalised by joint range) wins."""
    r = stepper.robot
    rng = np.random.default_rng(seed)
    lo, hi = r.limits.lower, r.limits.upper
    cands = np.vstack([r.q_calibration, rng.uniform(lo, hi, (START_CANDIDATES - 1, r.nq))])
    T = np.broadcast_to(t0, (START_CANDIDATES, START_ITERATIONS, t0.size))
    Q = stepper.run_last(cands, np.ascontiguousarray(T), 1.0, 1e6)
    out = stepper.poses(Q)
    err = np.zeros(START_CANDIDATES)
    for s in SIDES:
        p = np.asarray(out[layout.FK_OUTPUTS.index(f"{s}_wrist_pos")]).T
        err += np.linalg.norm(p - t0[layout.SLICES[f"{s}_wrist_pos"]], axis=1)
    dev = np.sum(((Q - r.q_calibration) / (hi - lo)) ** 2, axis=1)
    # among the starts within 5 mm of the best, the one nearest the calibration pose: a start in an
    # odd branch (joints at their limits) makes the whole clip track badly
    eligible = err <= err.min() + START_TOLERANCE
    best = int(np.argmin(np.where(eligible, dev, np.inf)))
    return Q[best], float(err[best])


def static_ik(stepper: InterpretedStepper, targets: np.ndarray, q_init: np.ndarray,
              iterations: int = START_ITERATIONS) -> np.ndarray:
    """Per-frame IK without velocity limits (position limits hard): (M, 30) targets from (M, n)
    initial configurations -> (M, n)."""
    T = np.repeat(targets[:, None, :], iterations, axis=1)
    return stepper.run_last(q_init, T, 1.0, 1e6)


def solve_clip(stepper: InterpretedStepper, targets: np.ndarray, frame_time: float,
               progress: Callable[[int], None] | None = None) -> IKSolution:
    """Joint positions for every frame of `targets` (N, 30)."""
    q0, e0 = start_pose(stepper, targets[0])
    Q = stepper.run(q0, targets, frame_time, 1.0, progress)
    return IKSolution(q=Q, q_start=q0, start_error=e0, failed=stepper.last_failed.copy(),
                      slack=stepper.last_slack.copy())
