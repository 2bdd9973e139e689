"""Steppers: the HQP step run over whole clips, interpreted (CasADi's VM, `mapaccum`) or compiled
(the generated C library, one ctypes call per clip). Both expose `run`, `run_last` and `poses`."""

from __future__ import annotations

import ctypes
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from motionc import layout
from motionc.errors import MotioncError
from motionc.layout import N_TARGET
from motionc.robot import Robot
from motionc.solver.build import build, cached_build
from motionc.solver.options import SolverOptions

if TYPE_CHECKING:
    import casadi as ca

    from motionc.solver.hqp import HQP


class InterpretedStepper:
    """The step evaluated by CasADi's virtual machine; the frame loop is a `mapaccum`.

    `step(q, t, dt, vscale) -> q_next` and `fk(q) -> root-frame poses` are CasADi Functions."""

    backend = "interpreted"
    CHUNK = 512

    def __init__(self, robot: Robot, opts: SolverOptions, hqp: HQP | None = None):
        self.robot, self.opts = robot, opts
        self.n = robot.nq
        if hqp is not None or self.backend == "interpreted":
            # a QP ending without success raises, so the frame fails as in the generated C (motionc.solver.hqp)
            self.hqp = hqp or _hqp(robot, opts, error_on_fail=True)
        self._maps: dict[int, ca.Function] = {}
        self._batches: dict[tuple[int, int], ca.Function] = {}

    @property
    def step(self) -> ca.Function:
        return self.hqp.step

    @property
    def fk(self) -> ca.Function:
        return self.hqp.tasks.fk

    def poses(self, q: np.ndarray) -> list[np.ndarray]:
        """`fk` over frames (N, n): the six outputs, each (rows, N) (rotations (3, 3N))."""
        return [np.asarray(o) for o in self.fk.map(q.shape[0])(q.T)]

    def _accum(self, m: int) -> ca.Function:
        if m not in self._maps:
            self._maps[m] = self.step.mapaccum(m)
        return self._maps[m]

    def run(self, q0: np.ndarray, targets: np.ndarray, dt: float, vscale: float | None = None,
            progress=None) -> np.ndarray:
        """The frame loop from q0 over targets (N, 30), frame time dt (s); the velocity bounds are the
        limits times vscale (None: the options' `velocity_scale`)."""
        vscale = self.opts.velocity_scale if vscale is None else vscale
        N = targets.shape[0]
        Q = np.empty((N, self.n))
        q = np.asarray(q0, dtype=float)
        failed = np.zeros(N, dtype=bool)
        slack = np.zeros(N)
        bad_t = ~np.all(np.isfinite(targets), axis=1)
        if bad_t.any():  # as the C runtime does: a frame with a non-finite target holds the configuration
            k = int(np.argmax(bad_t))
            if k:
                Q[:k] = self.run(q, targets[:k], dt, vscale)
                failed[:k], slack[:k] = self.last_failed, self.last_slack
            Q[k] = Q[k - 1] if k else q
            failed[k] = True
            if k + 1 < N:
                Q[k + 1:] = self.run(Q[k], targets[k + 1:], dt, vscale)
                failed[k + 1:], slack[k + 1:] = self.last_failed, self.last_slack
            self.last_failed, self.last_slack = failed, slack
            return Q
        for i in range(0, N, self.CHUNK):
            m = min(self.CHUNK, N - i)
            try:
                qo, so = self._accum(m)(q, targets[i:i + m].T, dt, vscale)
                Q[i:i + m] = np.asarray(qo).T
                slack[i:i + m] = np.asarray(so).ravel()
            except RuntimeError:  # a QP ended without success in this chunk: frame by frame, holding those
                Q[i:i + m], slack[i:i + m], failed[i:i + m] = self._frames(q, targets[i:i + m], dt, vscale)
            bad = ~np.all(np.isfinite(Q[i:i + m]), axis=1)
            if bad.any():  # hold the configuration from the first failed frame on, then go on from there
                k = i + int(np.argmax(bad))
                failed[k] = True
                Q[k] = Q[k - 1] if k > 0 else q
                if k + 1 < N:
                    Q[k + 1:] = self.run(Q[k], targets[k + 1:], dt, vscale)
                    failed[k + 1:], slack[k + 1:] = self.last_failed, self.last_slack
                self.last_failed, self.last_slack = failed, slack
                return Q
            q = Q[i + m - 1]
            if progress:
                progress(m)
        self.last_failed, self.last_slack = failed, slack
        return Q

    def _frames(self, q: np.ndarray, targets: np.ndarray, dt: float, vscale: float):
        """The step frame by frame over (M, 30) targets: (Q (M, n), slack (M,), failed (M,)); a frame whose
        step raises (a QP without success) or is not finite holds the configuration, as motionc_run_clip."""
        M = targets.shape[0]
        Q, slack, failed = np.empty((M, self.n)), np.zeros(M), np.zeros(M, dtype=bool)
        for j in range(M):
            try:
                qn, sl = self.step(q, targets[j], dt, vscale)
                qn = np.asarray(qn).ravel()
                ok = bool(np.all(np.isfinite(qn)))
            except RuntimeError:
                ok = False
            if ok:
                Q[j], slack[j] = qn, float(sl)
            else:
                Q[j], failed[j] = q, True
            q = Q[j]
        return Q, slack, failed

    def run_last(self, Q0: np.ndarray, targets: np.ndarray, dt: float, vscale: float) -> np.ndarray:
        """Batch (B, n) starts, each run over its own (M, 30) targets (B, M, 30): last configurations."""
        B, M = targets.shape[0], targets.shape[1]
        if (M, B) not in self._batches:  # the global IK calls it with a few shapes, many times
            self._batches[M, B] = self._accum(M).map(B)
        f = self._batches[M, B]
        try:
            out = np.asarray(f(Q0.T, targets.transpose(2, 0, 1).reshape(N_TARGET, B * M), dt, vscale)[0])
        except RuntimeError:  # a QP ended without success somewhere: each start on its own
            return np.stack([self.run(Q0[b], targets[b], dt, vscale)[-1] for b in range(B)])
        return out.reshape(self.n, B, M)[:, :, -1].T


    def sweep(self, starts: np.ndarray, targets: np.ndarray, iterations: int, dt: float, vscale: float,
              tol: float, same: float) -> np.ndarray:
        """Static IK frame after frame over (M, 30) targets from each of (S, n) starts, up to `iterations`
        steps per frame (a frame's steps stop at the first that moves no joint by more than `tol`
        rad), each frame from the previous one's result:
        (M, S, n). In lockstep: before each frame, a start within `same` (rad, every joint; < 0:
        never) of an earlier one still swept follows that one from there on. `last_sweep_steps`: the
        steps taken."""
        M, S = targets.shape[0], len(starts)
        out = np.empty((M, S, self.n))
        cur = np.array(starts, dtype=float, copy=True)
        follow = np.arange(S)
        self.last_sweep_steps = 0
        for k in range(M):
            for r in range(S):
                if follow[r] == r and same >= 0:
                    lead = [i for i in range(r) if follow[i] == i and np.abs(cur[r] - cur[i]).max() <= same]
                    follow[r] = lead[0] if lead else r
            run = np.flatnonzero(follow == np.arange(S))
            for _ in range(iterations):  # one step for every start still iterated on this frame
                if not run.size:
                    break
                qn = self.run_last(cur[run], np.repeat(targets[k][None, None], run.size, axis=0), dt, vscale)
                self.last_sweep_steps += run.size
                done = np.abs(qn - cur[run]).max(axis=1) <= tol
                cur[run] = qn
                run = run[~done]
            roots = follow.copy()
            while np.any(roots[roots] != roots):
                roots = roots[roots]
            out[k] = cur[roots]
        return out


class CompiledStepper(InterpretedStepper):
    """The generated C step; a whole clip is one call into C. A cached build needs no symbolic
    construction at all: `step` and `fk` are `casadi.external` Functions of the library."""

    backend = "compiled"

    def __init__(self, robot: Robot, opts: SolverOptions):
        b = cached_build(robot, opts)
        super().__init__(robot, opts, hqp=None if b else _hqp(robot, opts))
        self.build = b or build(self.hqp)
        self.lib = ctypes.CDLL(str(self.build.library))
        dp = ctypes.POINTER(ctypes.c_double)
        self.lib.motionc_run_clip.argtypes = [ctypes.c_int, ctypes.c_double, ctypes.c_double, dp, dp, dp,
                                              ctypes.c_void_p, ctypes.c_void_p]
        self.lib.motionc_run_clip.restype = ctypes.c_int
        if self.lib.motionc_nq() != self.n:
            raise MotioncError(f"compiled library {self.build.library} does not match the robot")
        self.failed_steps = 0  # frames whose step failed (held their configuration), over all runs
        self.lib.motionc_fk_frames.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
        self.lib.motionc_fk_frames.restype = ctypes.c_int
        self.lib.motionc_run_batch.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                               ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self.lib.motionc_run_batch.restype = ctypes.c_int
        self.lib.motionc_sweep_batch.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_double,
                                                 ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double,
                                                 ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p]
        self.lib.motionc_sweep_batch.restype = ctypes.c_int
        self._clearance_c = getattr(self.lib, "motionc_clearance_frames", None)  # with collision pairs only
        if self._clearance_c is not None:
            self._clearance_c.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
            self._clearance_c.restype = ctypes.c_int

    @property
    def has_clearance(self) -> bool:
        """Whether the library carries the generated clearance (built with collision pairs)."""
        return self._clearance_c is not None

    def clearance(self, Q: np.ndarray) -> np.ndarray:
        """(M, n) configurations -> (M,) m: the smallest margin d - d_safe over the step's collision
        pairs (`robot.collision.clearance_function`, generated C), in one call."""
        Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=np.float64)
        out = np.empty(Q.shape[0])
        if self._clearance_c is None or self._clearance_c(Q.shape[0], Q.ctypes.data, out.ctypes.data) != 0:
            raise MotioncError("clearance evaluation failed in the compiled library", self.build.library)
        return out

    @cached_property
    def step(self) -> ca.Function:
        """The library's step as a `casadi.external` (loaded on first use: a clip run needs none)."""
        import casadi as ca

        return ca.external("motionc_step", str(self.build.library))

    @cached_property
    def fk(self) -> ca.Function:
        import casadi as ca

        return ca.external("fk_root", str(self.build.library))

    def poses(self, q: np.ndarray) -> list[np.ndarray]:
        """`fk` over frames (N, n) in one C call: the six outputs, each (rows, N) as fk.map would give."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        N = q.shape[0]
        out = np.empty((N, N_TARGET))
        if self.lib.motionc_fk_frames(N, q.ctypes.data, out.ctypes.data) != 0:
            raise MotioncError("forward kinematics failed in the compiled library")
        res = []
        for name in layout.FK_OUTPUTS:
            v = out[:, layout.SLICES[name]]
            # fk.map gives R as (3, 3N) with frame k's matrix in columns 3k..3k+2
            res.append(v.reshape(N, 3, 3).transpose(2, 0, 1).reshape(3, 3 * N) if name.endswith("_rot") else v.T)
        return res

    def run(self, q0: np.ndarray, targets: np.ndarray, dt: float, vscale: float | None = None,
            progress=None) -> np.ndarray:
        """The frame loop from q0 over targets (N, 30), frame time dt (s); the velocity bounds are the
        limits times vscale (None: the options' `velocity_scale`)."""
        vscale = self.opts.velocity_scale if vscale is None else vscale
        N = targets.shape[0]
        T = np.ascontiguousarray(targets, dtype=np.float64)
        q0 = np.ascontiguousarray(q0, dtype=np.float64)
        Q = np.empty((N, self.n))
        dp = ctypes.POINTER(ctypes.c_double)
        status = np.zeros(N, dtype=np.intc)
        slack = np.zeros(N)
        failed = self.lib.motionc_run_clip(N, float(dt), float(vscale), q0.ctypes.data_as(dp), T.ctypes.data_as(dp),
                                           Q.ctypes.data_as(dp), status.ctypes.data, slack.ctypes.data)
        if failed == -2:  # MOTIONC_EINVAL: nothing was written
            raise MotioncError(f"motionc_run_clip refused its arguments (dt {dt!r}, vscale {vscale!r}, "
                               f"{N} frames, or a non-finite start configuration)", self.build.library)
        if failed < 0:
            raise MemoryError("motionc_run_clip: out of memory")
        self.failed_steps += failed
        self.last_failed = status.astype(bool)
        self.last_slack = slack
        if progress:
            progress(N)
        return Q

    def run_last(self, Q0: np.ndarray, targets: np.ndarray, dt: float, vscale: float) -> np.ndarray:
        """As `run` per start (a failed step holds the configuration), all starts in one C call."""
        B, M = targets.shape[0], targets.shape[1]
        Q0 = np.ascontiguousarray(Q0, dtype=np.float64)
        T = np.ascontiguousarray(targets, dtype=np.float64)
        out = np.empty((B, self.n))
        if B == 0:
            return out
        failed = self.lib.motionc_run_batch(B, M, float(dt), float(vscale), Q0.ctypes.data, T.ctypes.data,
                                            out.ctypes.data)
        if failed == -2:
            raise MotioncError(f"motionc_run_batch refused its arguments (dt {dt!r}, vscale {vscale!r}, "
                               f"{B} x {M} frames, or a non-finite start configuration)", self.build.library)
        if failed < 0:
            raise MemoryError("motionc_run_batch: out of memory")
        self.failed_steps += failed
        return out

    def sweep(self, starts: np.ndarray, targets: np.ndarray, iterations: int, dt: float, vscale: float,
              tol: float, same: float) -> np.ndarray:
        """As `sweep` of the interpreter, in one C call (`motionc_sweep_batch`)."""
        M = targets.shape[0]
        Q0 = np.ascontiguousarray(starts, dtype=np.float64)
        T = np.ascontiguousarray(targets, dtype=np.float64)
        S = Q0.shape[0]
        out = np.empty((S, M, self.n))
        steps = ctypes.c_long(0)
        self.last_sweep_steps = 0
        if M == 0 or S == 0:
            return out.transpose(1, 0, 2)
        failed = self.lib.motionc_sweep_batch(S, M, int(iterations), float(dt), float(vscale), Q0.ctypes.data,
                                              T.ctypes.data, float(tol), float(same), out.ctypes.data,
                                              ctypes.byref(steps))
        self._check(failed, "motionc_sweep_batch", f"{S} starts x {M} frames x {iterations} iterations")
        self.last_sweep_steps = steps.value
        return out.transpose(1, 0, 2)

    def _check(self, failed: int, name: str, what: str) -> None:
        if failed == -2:
            raise MotioncError(f"{name} refused its arguments ({what}, or a non-finite start configuration)",
                               self.build.library)
        if failed < 0:
            raise MemoryError(f"{name}: out of memory")
        self.failed_steps += failed


def _hqp(robot: Robot, opts: SolverOptions, **kw) -> HQP:
    """The symbolic HQP (CasADi): built only for the interpreter or a library not cached yet."""
    from motionc.solver.hqp import HQP

    return HQP(robot, opts, **kw)


def stepper(robot: Robot, opts: SolverOptions, backend: str = "compiled") -> InterpretedStepper:
    if backend == "interpreted":
        return InterpretedStepper(robot, opts)
    if backend == "compiled":
        return CompiledStepper(robot, opts)
    raise MotioncError(f"unknown backend '{backend}' (compiled or interpreted)", "--backend")
