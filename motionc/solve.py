"""Run the per-frame HQP over a whole clip: start-pose search, then one compiled-graph call per chunk.

The frame loop runs inside CasADi (`Function.mapaccum`), so Python calls the solver once per chunk of
frames (for the progress bar), never once per frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .hqp import HQP
from .robot import SIDES

CHUNK = 512
START_CANDIDATES = 32
START_ITERATIONS = 60


@dataclass(frozen=True)
class IKSolution:
    q: np.ndarray  # (N, n) rad, joint positions after each frame
    q_start: np.ndarray  # (n,) the configuration the clip starts from
    start_error: float  # m, summed wrist position error of the start pose on frame 0


def start_pose(hqp: HQP, t0: np.ndarray, seed: int = 0) -> tuple[np.ndarray, float]:
    """A start configuration for frame 0's targets: multi-start (calibration pose plus seeded random
    configurations), each converged without velocity limits; the lowest wrist error wins, ties broken
    by distance from the calibration pose (normalised by joint range)."""
    r = hqp.robot
    rng = np.random.default_rng(seed)
    lo, hi = r.limits.lower, r.limits.upper
    cands = np.vstack([r.q_calibration, rng.uniform(lo, hi, (START_CANDIDATES - 1, r.nq))])
    K = START_ITERATIONS
    run = hqp.step.mapaccum(K).map(START_CANDIDATES)
    T = np.tile(np.repeat(t0[:, None], K, axis=1), START_CANDIDATES)
    Q = np.asarray(run(cands.T, T, 1.0, 1e6)).reshape(r.nq, START_CANDIDATES, K)[:, :, -1].T
    out = hqp.tasks.fk.map(START_CANDIDATES)(Q.T)
    err = np.zeros(START_CANDIDATES)
    off = 0
    for i in range(len(SIDES)):
        err += np.linalg.norm(np.asarray(out[i]).T - t0[off:off + 3], axis=1)
        off += 12
    dev = np.sum(((Q - r.q_calibration) / (hi - lo)) ** 2, axis=1)
    best = int(np.argmin(np.round(err, 6) + 1e-6 * dev))
    return Q[best], float(err[best])


def static_ik(hqp: HQP, targets: np.ndarray, q_init: np.ndarray, iterations: int = START_ITERATIONS
              ) -> np.ndarray:
    """Per-frame IK without velocity limits (position limits hard): (M, 30) targets from (M, n)
    initial configurations -> (M, n). One call, vectorised over frames."""
    M = targets.shape[0]
    run = hqp.step.mapaccum(iterations).map(M)
    T = np.repeat(targets.T, iterations, axis=1)  # frame-major blocks of `iterations` columns
    Q = np.asarray(run(q_init.T, T, 1.0, 1e6)).reshape(hqp.n, M, iterations)[:, :, -1]
    return Q.T


def solve_clip(hqp: HQP, targets: np.ndarray, frame_time: float,
               progress: Callable[[int], None] | None = None) -> IKSolution:
    """Joint positions for every frame of `targets` (N, 30)."""
    N = targets.shape[0]
    q0, e0 = start_pose(hqp, targets[0])
    chunk = min(CHUNK, N)
    full = hqp.step.mapaccum(chunk)
    Q = np.empty((N, hqp.n))
    q = q0
    i = 0
    while i < N:
        m = min(chunk, N - i)
        f = full if m == chunk else hqp.step.mapaccum(m)
        out = np.asarray(f(q, targets[i:i + m].T, frame_time, 1.0)).T
        Q[i:i + m] = out
        q = out[-1]
        i += m
        if progress:
            progress(m)
    return IKSolution(q=Q, q_start=q0, start_error=e0)
