"""Velocity-level hierarchical QP per frame, as CasADi Functions around a code-generatable QP solver.

Per iteration the unknown is the joint step dq = qd * dt (rad) over the frame time dt. The levels are
data (`SolverOptions.levels`, from `[solver] levels` in robot.toml), highest priority first; each is a
group of tasks of both arms (`options.TASKS`):
  wrist_position     J_p dq = e_p (m), e = gain * (target - current): task errors are fed back;
  wrist_orientation  w J_o dq = w e_o (rad, weighted by `orientation_weight` w m/rad);
  elbow_position     J_e dq = e_e (m);
by default the paper's [wrist pose] > [elbow]; then (optional, hqp-*) posture: dq = gain * (q_cal - q),
only where redundancy is left. Hard at every level: joint position limits as bounds on dq over the
step, and joint velocity limits |q_next - q_frame_start| <= v_max * dt; collision rows
(`collision_rows`) when on.

A QP that ends without success (an iteration limit, a degenerate or infeasible active set) fails
the whole step, in both backends: the frame keeps its configuration and is flagged (`failed`, status
8). The generated C does so because CasADi's generated QP wrappers return an error whatever
`error_on_fail` says; the interpreter's steppers build their step with `error_on_fail = True`
(`HQP(..., error_on_fail=True)`) and hold the frame where it raises (`backends`). The guards after
each lower level (`formulations`, `feasible_step`) still catch answers that report success but break
a higher level's optimum or the bounds to the solver's tolerance.

The formulation (qp, wqp, hqp-original, hqp-nullspace) is an object (`formulations`): what level 1
minimises and what follows it. Every level adds Tikhonov damping `damping * |dq - r|^2` towards a
posture step r = posture_gain * (q_calibration - q). It keeps each QP strictly convex, and near
singularities (the stretched elbow, the shoulder's gimbal with the arm held sideways) it acts only
along the directions the tasks barely constrain, steering the arm back towards its calibration
posture instead of letting it drift along the singular manifold into a joint limit.
"""

from __future__ import annotations

import casadi as ca

from motionc.layout import N_TARGET
from motionc.robot import Robot
from motionc.solver.collision_rows import CollisionRows, RowSet, with_collision_rows
from motionc.solver.formulations import Formulation, Iteration, formulation
from motionc.solver.options import SolverOptions
from motionc.solver.tasks import TaskModel, level_rows


def _qp(name: str, opts: SolverOptions, nx: int, na: int, error_on_fail: bool = False) -> ca.Function:
    h = ca.Sparsity.dense(nx, nx)
    a = ca.Sparsity.dense(na, nx)
    o = {"error_on_fail": error_on_fail}
    if opts.qpsol == "qrqp":
        o.update({"print_iter": False, "print_header": False, "print_info": False})
    o.update(opts.qpsol_options)
    return ca.conic(name, opts.qpsol, {"h": h, "a": a}, o)


def components(H: ca.SX) -> list[list[int]]:
    """Connected components of the structural sparsity graph of a symmetric matrix."""
    n = H.shape[0]
    sp = H.sparsity()
    adj = [set() for _ in range(n)]
    for i, j in zip(*sp.get_triplet(), strict=True):
        if not (H[i, j].is_zero()):
            adj[i].add(j)
            adj[j].add(i)
    seen, comps = [False] * n, []
    for s0 in range(n):
        if seen[s0]:
            continue
        stack, comp = [s0], []
        seen[s0] = True
        while stack:
            v = stack.pop()
            comp.append(v)
            for w in adj[v]:
                if not seen[w]:
                    seen[w] = True
                    stack.append(w)
        comps.append(sorted(comp))
    return comps


STEP_TOL = 1e-9  # rad: a lower level's change may overshoot a bound by this much before it is shrunk


def feasible_step(base, delta, lb, ub):
    """base + alpha * delta with the largest alpha in [0, 1] that keeps lb <= . <= ub.

    A lower level's change is shrunk, never distorted, when its QP returns a point outside the bounds
    (a failed solve on a degenerate problem): the higher levels' optimum, which `base` holds and
    `delta` does not disturb, is kept exactly. Overshoots within the QP solvers' tolerance are not
    shrunk for: a `base` already beyond a bound by its solver's tolerance (level 1's dq; daqp meets
    bounds only to about 1e-12) counts as on it, and `delta` may pass a bound by `STEP_TOL` (the
    iteration's projection onto the box removes both). Otherwise a 1e-13 overshoot would zero the
    whole lower level: alpha = (ub - base) / delta < 0 (issue 18: H1-2's wrist orientation level
    discarded on frames where a wrist joint sat at its limit, orientation 62.8 deg against 36.5 deg
    with the elbow merged into that level)."""
    big = 1e30
    hi = ca.fmax(ub, base) + STEP_TOL
    lo = ca.fmin(lb, base) - STEP_TOL
    up = ca.if_else(delta > 1e-15, (hi - base) / ca.fmax(delta, 1e-15), big)
    dn = ca.if_else(delta < -1e-15, (lo - base) / ca.fmin(delta, -1e-15), big)
    alpha = ca.fmax(0.0, ca.fmin(1.0, ca.mmin(ca.fmin(up, dn))))
    return base + alpha * delta


class HQP:
    """Builds `step(q, t, dt, vscale) -> (q_next, slack)`: one mocap frame, `iterations` solver
    iterations, for the formulation and levels of `opts`.

    All dense linear algebra (Hessians, gradients, null-space bases, bounds) is written in SX, so
    CasADi exploits the structure of the Jacobians (each arm's rows depend on its own joints only);
    the MX graph only chains these SX functions and the QP solves.
    Attributes: `levels` [(J, e)] as used, `task_fun(q, t) -> (*J_e per level, r)`, `blocks` (level 1's
    independent joint blocks, one per arm), `collision` (the collision config, or None),
    `distance_fun` (with collision), `step`.
    """

    feasible_step = staticmethod(feasible_step)

    def __init__(self, robot: Robot, opts: SolverOptions, tasks: TaskModel | None = None,
                 error_on_fail: bool = False):
        self.form: Formulation = formulation(opts.solver, opts.elbow_weight)
        self.robot, self.opts = robot, opts
        self.error_on_fail = error_on_fail
        self.tasks = tasks or TaskModel(robot)
        n = robot.nq
        self.n = n
        T = self.tasks
        q, t = T.q, ca.SX.sym("t", N_TARGET)
        levels = [level_rows(T, group, t, opts.gain, opts.orientation_weight) for group in opts.levels]
        q_cal = ca.DM(robot.q_calibration)
        if opts.posture and self.form.posture:
            levels.append((ca.SX.eye(n), opts.gain * (q_cal - q)))
        levels = self.form.levels(levels)
        r = opts.posture_gain * (q_cal - q)
        self.levels = levels
        self.task_fun = ca.Function("tasks", [q, t], [x for lv in levels for x in lv] + [r])
        self._qps: dict = {}
        self._build(q, t, r)

    def _bounds(self, q):
        dt, vscale = ca.SX.sym("dt"), ca.SX.sym("vscale")
        q0 = ca.SX.sym("q0", self.n)
        lo, hi = ca.DM(self.robot.limits.lower), ca.DM(self.robot.limits.upper)
        vmax = ca.DM(self.robot.limits.velocity)
        lb = ca.fmin(ca.fmax(lo - q, q0 - vmax * dt * vscale - q), 0)
        ub = ca.fmax(ca.fmin(hi - q, q0 + vmax * dt * vscale - q), 0)
        return [q0, dt, vscale], lb, ub

    def qp(self, name: str, nx: int, na: int) -> ca.Function:
        """The QP solver Function of this size (one per name and size, shared by every iteration)."""
        key = (name, nx, na)
        if key not in self._qps:
            # the raising variant under its own name: with one name for both, a library generated in a
            # process that had evaluated the raising variant lacked the QP status checks (casadi 3.8.2)
            suffix = "_raise" if self.error_on_fail else ""
            self._qps[key] = _qp(f"{name}_{nx}_{na}{suffix}", self.opts, nx, na, self.error_on_fail)
        return self._qps[key]

    def _box_qp(self, name, H, g, lb, ub):
        """A QP with only bounds, split into the independent blocks of its Hessian's structure (with the
        torso locked, one per arm): the same optimum, at a fraction of the dense solver's O(n^3) cost."""
        n = self.n
        blocks = self.blocks
        if len(blocks) == 1:
            return self.qp(name, n, 0)(h=H, g=g, lbx=lb, ubx=ub)["x"]
        parts = [None] * n
        for b, idx in enumerate(blocks):
            k = len(idx)
            x = self.qp(f"{name}_b{b}", k, 0)(h=H[idx, idx], g=g[idx], lbx=lb[idx], ubx=ub[idx])["x"]
            for i, j in enumerate(idx):
                parts[j] = x[i]
        return ca.vertcat(*parts)

    def _iteration(self, n_c: int, split: bool = False) -> ca.Function:
        """One solver iteration as an MX Function (q, t, q0, dt, vscale, slack, *pre(q, t, q0, dt,
        vscale)[, J_d, lb_d]) -> (q_next, slack): given `pre`'s SX quantities at q, level 1's QP, the
        formulation's lower levels, then the projection onto the box. With n_c collision rows
        J_d dq >= lb_d (linearised at q, where the iteration starts).
        `split`: instead, per block of level 1 (one per arm), n_c rows on that block's joints
        (inputs J_d_b (n_c, block size), lb_d_b, for each block), and every level is one QP per block."""
        n = self.n
        qk = ca.MX.sym("q", n)
        tm = ca.MX.sym("t", N_TARGET)
        qm = ca.MX.sym("q0", n)
        dtm = ca.MX.sym("dt")
        vsm = ca.MX.sym("vscale")
        slack_in = ca.MX.sym("slack")
        slack = slack_in
        out = [ca.MX.sym(f"pre{i}", self.pre.sparsity_out(i)) for i in range(self.pre.n_out())]
        H, g, lbm, ubm = out[0], out[1], out[2], out[3]
        rows = RowSet.make(n_c, split, self.blocks, n)
        if n_c:
            dq, w1 = rows.level1(self.qp, H, g, lbm, ubm, self.opts.slack_weight, n)
            slack = ca.fmax(slack, w1)
        else:
            dq = self._box_qp(self.form.level1_qp, H, g, lbm, ubm)
        dq = self.form.lower(self, Iteration(qk, tm, lbm, ubm, rows, out[4:]), dq)
        # QP solvers meet bounds only to their tolerance (daqp's dual active set can overshoot
        # after a failed solve): project onto the box so the limits hold exactly.
        q_next = qk + ca.fmin(ca.fmax(dq, lbm), ubm)
        return ca.Function(f"motionc_iteration{'_c' if n_c else ''}{'s' if split else ''}",
                           [qk, tm, qm, dtm, vsm, slack_in, *out, *rows.inputs], [q_next, slack])

    def _build(self, q, t, r) -> None:
        o, n, lam = self.opts, self.n, self.opts.damping
        extra, lb, ub = self._bounds(q)
        I = ca.SX.eye(n)  # noqa: E741
        H, g = self.form.objective(self.levels, lam, r, I)
        pre_out = [H, g, lb, ub]
        self.blocks = components(H)
        self.collision = None
        rows: CollisionRows | None = None
        if o.collision or o.scene:
            from motionc.robot.collision import load_collision
            from motionc.robot.scene import load_scene

            cc = load_collision(self.robot, load_scene(o.scene) if o.scene else None, self_pairs=o.collision)
            if cc is not None:
                rows = CollisionRows(self.tasks.kin, cc, q, extra[1], n, self.blocks)
                self.collision, self.distance_fun = cc, rows.distance_fun
        pre_out += self.form.prepare(self, self.levels, lam, r, I)
        self.J1 = ca.Function("J1", [q, t], [self.levels[0][0]])
        self.pre = ca.Function("motionc_pre", [q, t] + extra, pre_out)
        qm = ca.MX.sym("q", n)
        tm = ca.MX.sym("t", N_TARGET)
        dtm = ca.MX.sym("dt")
        vsm = ca.MX.sym("vscale")
        it = self._iteration(0)  # inputs: q, t, q0, dt, vscale, slack, *pre
        n_pre = self.pre.n_out()
        pre = self.pre
        if rows is not None:
            it = with_collision_rows(rows, self._iteration, it)
            pre = ca.Function("motionc_pre_b", [q, t] + extra, pre_out + [rows.bound_margin])
        qk, slack = qm, ca.MX(0)
        for _ in range(o.iterations):
            out = pre(qk, tm, qm, dtm, vsm)
            qk, slack = it(qk, tm, qm, dtm, vsm, slack, *out[:n_pre], *out[n_pre:])
        self.step = ca.Function("motionc_step", [qm, tm, dtm, vsm], [qk, slack], ["q", "t", "dt", "vscale"],
                                ["q_next", "slack"])
