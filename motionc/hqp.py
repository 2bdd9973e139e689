"""Velocity-level hierarchical QP per frame, as CasADi Functions around a code-generatable QP solver.

Per iteration the unknown is the joint step dq = qd * dt (rad) over the frame time dt. Levels:
  1. both wrists' 6-D pose: J_w dq = e_w (position error in m, orientation error in rad, weighted by
     `orientation_weight` m/rad), e = gain * (target - current): task errors are fed back;
  2. both elbows' position: J_e dq = e_e;
  3. (optional) posture: dq = gain * (q_calibration - q), only where redundancy is left.
Hard at every level: joint position limits as bounds on dq over the step, and joint velocity limits
|q_next - q_frame_start| <= v_max * dt.

Solvers (all with the same hard limits):
  qp             one QP on level 1 only (the paper's "traditional QP");
  wqp            one QP with levels 1 and 2 weighted (`elbow_weight`), no strict priority;
  hqp-original   level t keeps every higher level's optimum as equality constraints (METHOD eq. 5);
  hqp-nullspace  level t optimises u in dq = dq*_{t-1} + N_{t-1} u, N an orthonormal basis of the null
                 space of the stacked higher-level Jacobians (eqs. 8-11), from a Householder QR written
                 in CasADi SX (so it code-generates); the variable shrinks from n to n - rank.
Every level adds Tikhonov damping `damping * |dq - r|^2` towards a posture step
r = posture_gain * (q_calibration - q). It keeps each QP strictly convex, and near singularities (the
stretched elbow, the shoulder's gimbal with the arm held sideways) it acts only along the directions
the tasks barely constrain, steering the arm back towards its calibration posture instead of letting
it drift along the singular manifold into a joint limit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .kinematics import SymbolicKinematics
from .robot import SIDES, Robot

SOLVERS = ("qp", "wqp", "hqp-original", "hqp-nullspace")
QP_BACKENDS = ("daqp", "qrqp")
N_TARGET = 30  # per frame: p_wl(3) R_wl(9, column-major) p_wr(3) R_wr(9) p_el(3) p_er(3)


@dataclass(frozen=True)
class SolverOptions:
    solver: str = "hqp-nullspace"
    qpsol: str = "daqp"
    gain: float = 1.0
    iterations: int = 2
    damping: float = 1e-6
    orientation_weight: float = 0.3  # m/rad
    elbow_weight: float = 0.3  # wqp only: weight of the elbow task relative to the wrist task
    posture_gain: float = 0.0  # per iteration, pull of the damping term towards q_calibration
    posture: bool = False
    qpsol_options: dict = field(default_factory=dict)

    @staticmethod
    def from_robot(robot: Robot, **overrides) -> SolverOptions:
        cfg = {k: v for k, v in robot.solver.items() if k in SolverOptions.__dataclass_fields__}
        cfg.update({k: v for k, v in overrides.items() if v is not None})
        return SolverOptions(**cfg)

    def key(self) -> str:
        return repr(sorted((k, v) for k, v in self.__dict__.items()))


def null_space_basis(A: ca.SX) -> ca.SX:
    """Orthonormal basis (k, k - m) of the null space of A (m, k), m < k, by Householder QR of A^T.

    Exact (to rounding) when A has full row rank; when it does not, still a subset of the null
    space (conservative). Branch-free but for the reflector's sign, so it code-generates.
    """
    m, k = A.shape
    R = ca.SX(A.T)
    Q = ca.SX.eye(k)
    for j in range(m):
        x = R[j:, j]
        nx = ca.sqrt(ca.dot(x, x))
        s = ca.if_else(x[0] >= 0, 1.0, -1.0)
        v = ca.vertcat(x[0] + s * nx, x[1:])
        beta = 2.0 / (ca.dot(v, v) + 1e-300)
        R[j:, :] = R[j:, :] - beta * ca.mtimes(v, ca.mtimes(v.T, R[j:, :]))
        Q[:, j:] = Q[:, j:] - beta * ca.mtimes(ca.mtimes(Q[:, j:], v), v.T)
    return Q[:, m:]


def rotation_error(R_target: ca.SX, R: ca.SX) -> ca.SX:
    """Angular error (rad, world/root axes) rotating R onto R_target: log(R_target R^T) as a vector."""
    E = ca.mtimes(R_target, R.T)
    s = 0.5 * ca.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    n = ca.sqrt(ca.dot(s, s) + 1e-30)
    return s * (ca.atan2(n, c) / n)


class TaskModel:
    """Symbolic task Jacobians and errors of a robot, in its root frame."""

    def __init__(self, robot: Robot):
        self.robot = robot
        k = SymbolicKinematics(robot.model)
        self.q = k.q
        root = k.frame(robot.root_frame)
        Rt = root.R.T
        rot6 = ca.diagcat(Rt, Rt)
        self.wrist, self.elbow = {}, {}
        for s in SIDES:
            a = robot.arms[s]
            w, e = k.frame(a.wrist_frame), k.frame(a.elbow_frame)
            self.wrist[s] = (ca.mtimes(Rt, w.p - root.p), ca.mtimes(Rt, w.R), ca.mtimes(rot6, w.J))
            self.elbow[s] = (ca.mtimes(Rt, e.p - root.p), ca.mtimes(Rt, e.J[0:3, :]))
        self.fk = ca.Function(
            "fk_root", [self.q],
            [self.wrist[s][0] for s in SIDES] + [self.wrist[s][1] for s in SIDES]
            + [self.elbow[s][0] for s in SIDES],
            ["q"], ["p_wl", "p_wr", "R_wl", "R_wr", "p_el", "p_er"])


def pack_targets(wrist_pos: dict, wrist_rot: dict, elbow_pos: dict) -> np.ndarray:
    """(N, 30) rows of the per-frame target vector (see N_TARGET)."""
    cols = []
    for s in SIDES:
        cols += [wrist_pos[s], wrist_rot[s].transpose(0, 2, 1).reshape(-1, 9)]
    cols += [elbow_pos[s] for s in SIDES]
    return np.ascontiguousarray(np.concatenate(cols, axis=1))


def _qp(name: str, opts: SolverOptions, nx: int, na: int) -> ca.Function:
    h = ca.Sparsity.dense(nx, nx)
    a = ca.Sparsity.dense(na, nx)
    o = {"error_on_fail": False}
    if opts.qpsol == "qrqp":
        o.update({"print_iter": False, "print_header": False, "print_info": False})
    o.update(opts.qpsol_options)
    return ca.conic(name, opts.qpsol, {"h": h, "a": a}, o)


class HQP:
    """Builds `step(q, t, dt, vscale) -> q_next`: one mocap frame, `iterations` solver iterations."""

    def __init__(self, robot: Robot, opts: SolverOptions, tasks: TaskModel | None = None):
        if opts.solver not in SOLVERS:
            raise ValueError(f"unknown solver {opts.solver}")
        self.robot, self.opts = robot, opts
        self.tasks = tasks or TaskModel(robot)
        n = robot.nq
        self.n = n
        T = self.tasks
        q, t = T.q, ca.SX.sym("t", N_TARGET)
        # Level matrices: J (rows x n) and e (rows), weighted.
        J1, e1 = [], []
        wo = opts.orientation_weight
        off = 0
        for s in SIDES:
            p, R, J = T.wrist[s]
            p_t = t[off:off + 3]
            R_t = ca.reshape(t[off + 3:off + 12], 3, 3)
            off += 12
            J1 += [J[0:3, :], wo * J[3:6, :]]
            e1 += [opts.gain * (p_t - p), wo * opts.gain * rotation_error(R_t, R)]
        J2, e2 = [], []
        for s in SIDES:
            p, J = T.elbow[s]
            J2.append(J)
            e2.append(opts.gain * (t[off:off + 3] - p))
            off += 3
        q_cal = ca.DM(robot.q_calibration)
        levels = [(ca.vertcat(*J1), ca.vertcat(*e1))]
        if opts.solver != "qp":
            levels.append((ca.vertcat(*J2), ca.vertcat(*e2)))
        if opts.posture and opts.solver in ("hqp-nullspace", "hqp-original"):
            levels.append((ca.SX.eye(n), opts.gain * (q_cal - q)))
        r = opts.posture_gain * (q_cal - q)
        self.task_fun = ca.Function("tasks", [q, t], [x for lv in levels for x in lv] + [r])
        self.levels_rows = [int(lv[0].shape[0]) for lv in levels]
        self._build()

    def _build(self) -> None:
        o, n = self.opts, self.n
        lam = o.damping
        q = ca.MX.sym("q", n)
        t = ca.MX.sym("t", N_TARGET)
        dt = ca.MX.sym("dt")
        vscale = ca.MX.sym("vscale")
        lo, hi = ca.DM(self.robot.limits.lower), ca.DM(self.robot.limits.upper)
        vmax = ca.DM(self.robot.limits.velocity)
        q0 = q
        qk = q
        nl = len(self.levels_rows)
        # SX helpers on numeric matrices (fast, code-generatable).
        Js = [ca.SX.sym(f"J{i}", r, n) for i, r in enumerate(self.levels_rows)]
        for _ in range(o.iterations):
            outs = self.task_fun(qk, t)
            Jm = [outs[2 * i] for i in range(nl)]
            em = [outs[2 * i + 1] for i in range(nl)]
            r = outs[2 * nl]
            lb = ca.fmin(ca.fmax(lo - qk, q0 - vmax * dt * vscale - qk), 0)
            ub = ca.fmax(ca.fmin(hi - qk, q0 + vmax * dt * vscale - qk), 0)
            if o.solver == "wqp":
                H = ca.mtimes(Jm[0].T, Jm[0]) + o.elbow_weight**2 * ca.mtimes(Jm[1].T, Jm[1]) + lam * ca.MX.eye(n)
                g = -(ca.mtimes(Jm[0].T, em[0]) + o.elbow_weight**2 * ca.mtimes(Jm[1].T, em[1])) - lam * r
                dq = self._solve("wqp", H, g, lb, ub)
            else:
                H = ca.mtimes(Jm[0].T, Jm[0]) + lam * ca.MX.eye(n)
                g = -ca.mtimes(Jm[0].T, em[0]) - lam * r
                dq = self._solve("level1", H, g, lb, ub)
                if o.solver == "hqp-nullspace":
                    dq = self._nullspace_levels(Js, Jm, em, r, dq, lb, ub)
                elif o.solver == "hqp-original":
                    dq = self._original_levels(Jm, em, r, dq, lb, ub)
            # QP solvers meet bounds only to their tolerance (daqp's dual active set can overshoot
            # by 1e-3 rad after a failed solve): project onto the box so the limits hold exactly.
            qk = qk + ca.fmin(ca.fmax(dq, lb), ub)
        self.step = ca.Function("motionc_step", [q, t, dt, vscale], [qk], ["q", "t", "dt", "vscale"], ["q_next"])

    @staticmethod
    def _feasible_step(base, delta, lb, ub):
        """base + alpha * delta with the largest alpha in [0, 1] that keeps lb <= . <= ub.

        A lower level's change is shrunk, never distorted, when its QP returns a point outside the
        bounds (solver tolerance, or a failed solve on a degenerate problem): the higher levels'
        optimum, which `base` holds and `delta` does not disturb, is kept exactly."""
        big = 1e30
        up = ca.if_else(delta > 1e-15, (ub - base) / ca.fmax(delta, 1e-15), big)
        dn = ca.if_else(delta < -1e-15, (lb - base) / ca.fmin(delta, -1e-15), big)
        alpha = ca.fmax(0.0, ca.fmin(1.0, ca.mmin(ca.fmin(up, dn))))
        return base + alpha * delta

    def _solve(self, name, H, g, lb, ub, A=None, lba=None, uba=None):
        nx = H.shape[0]
        na = 0 if A is None else A.shape[0]
        key = (name, nx, na)
        if not hasattr(self, "_qps"):
            self._qps = {}
        if key not in self._qps:
            self._qps[key] = _qp(f"{name}_{nx}_{na}", self.opts, nx, na)
        args = {"h": H, "g": g, "lbx": lb, "ubx": ub}
        if A is not None:
            args.update({"a": A, "lba": lba, "uba": uba})
        return self._qps[key](**args)["x"]

    def _nullspace_levels(self, Js, Jm, em, r, dq, lb, ub):
        n, lam = self.n, self.opts.damping
        # Recursive null space: N_t = N_{t-1} null(J_t N_{t-1}).
        Nsym = ca.SX.eye(n)
        Nfuns = []
        for i in range(len(Js) - 1):
            A = ca.mtimes(Js[i], Nsym)
            if A.shape[0] >= A.shape[1]:
                break
            Nsym = ca.mtimes(Nsym, null_space_basis(A))
            Nfuns.append(ca.Function(f"null{i + 1}", Js[: i + 1], [Nsym]))
        for i, Nf in enumerate(Nfuns):
            N = Nf(*Jm[: i + 1])
            J, e = Jm[i + 1], em[i + 1]
            JN = ca.mtimes(J, N)
            k = N.shape[1]
            H = ca.mtimes(JN.T, JN) + lam * ca.MX.eye(k)
            g = ca.mtimes(JN.T, ca.mtimes(J, dq) - e) - lam * ca.mtimes(N.T, r - dq)
            u = self._solve(f"level{i + 2}", H, g, -ca.inf * ca.MX.ones(k), ca.inf * ca.MX.ones(k),
                            A=N, lba=lb - dq, uba=ub - dq)
            dq = self._feasible_step(dq, ca.mtimes(N, u), lb, ub)
        return dq

    def _original_levels(self, Jm, em, r, dq, lb, ub):
        n, lam = self.n, self.opts.damping
        Aeq = Jm[0]
        beq = ca.mtimes(Jm[0], dq)
        for i in range(1, len(Jm)):
            J, e = Jm[i], em[i]
            H = ca.mtimes(J.T, J) + lam * ca.MX.eye(n)
            g = -ca.mtimes(J.T, e) - lam * r
            dq2 = self._solve(f"orig{i + 1}", H, g, lb, ub, A=Aeq, lba=beq, uba=beq)
            # Keep the higher levels' optimum: a solve that broke the equality (daqp can, on
            # degenerate active sets) is rejected and the level contributes nothing this iteration.
            viol = ca.norm_inf(ca.mtimes(Aeq, dq2) - beq)
            delta = ca.if_else(viol <= 1e-10 * (1 + ca.norm_inf(beq)), dq2 - dq, ca.MX.zeros(n))
            dq = self._feasible_step(dq, delta, lb, ub)
            Aeq = ca.vertcat(Aeq, J)
            beq = ca.vertcat(beq, ca.mtimes(J, dq))
        return dq
