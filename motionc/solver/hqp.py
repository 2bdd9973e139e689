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

Over 400 lines because one builder composes four formulations with three collision modes (to be
split into formulation objects).
"""

from __future__ import annotations

import casadi as ca

from motionc.layout import N_TARGET
from motionc.robot import SIDES, Robot
from motionc.solver.options import SOLVERS, SolverOptions
from motionc.solver.tasks import TaskModel, null_space_basis_blocks, rotation_error


def _qp(name: str, opts: SolverOptions, nx: int, na: int) -> ca.Function:
    h = ca.Sparsity.dense(nx, nx)
    a = ca.Sparsity.dense(na, nx)
    o = {"error_on_fail": False}
    if opts.qpsol == "qrqp":
        o.update({"print_iter": False, "print_header": False, "print_info": False})
    o.update(opts.qpsol_options)
    return ca.conic(name, opts.qpsol, {"h": h, "a": a}, o)


class HQP:
    """Builds `step(q, t, dt, vscale) -> q_next`: one mocap frame, `iterations` solver iterations.

    All dense linear algebra (Hessians, gradients, null-space bases, bounds) is written in SX, so
    CasADi exploits the structure of the Jacobians (each arm's rows depend on its own joints only);
    the MX graph only chains these SX functions and the QP solves.
    """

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
        self.levels = levels
        self.task_fun = ca.Function("tasks", [q, t], [x for lv in levels for x in lv] + [r])
        self._qps: dict = {}
        self._build(q, t, r)

    # -- SX building blocks -------------------------------------------------------------------
    def _bounds(self, q):
        dt, vscale = ca.SX.sym("dt"), ca.SX.sym("vscale")
        q0 = ca.SX.sym("q0", self.n)
        lo, hi = ca.DM(self.robot.limits.lower), ca.DM(self.robot.limits.upper)
        vmax = ca.DM(self.robot.limits.velocity)
        lb = ca.fmin(ca.fmax(lo - q, q0 - vmax * dt * vscale - q), 0)
        ub = ca.fmax(ca.fmin(hi - q, q0 + vmax * dt * vscale - q), 0)
        return [q0, dt, vscale], lb, ub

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

    def _qp(self, name, nx, na):
        key = (name, nx, na)
        if key not in self._qps:
            self._qps[key] = _qp(f"{name}_{nx}_{na}", self.opts, nx, na)
        return self._qps[key]

    def _box_qp(self, name, H, g, lb, ub):
        """A QP with only bounds, split into the independent blocks of its Hessian's structure (with the
        torso locked, one per arm): the same optimum, at a fraction of the dense solver's O(n^3) cost."""
        n = self.n
        blocks = self._blocks
        if len(blocks) == 1:
            return self._qp(name, n, 0)(h=H, g=g, lbx=lb, ubx=ub)["x"]
        parts = [None] * n
        for b, idx in enumerate(blocks):
            k = len(idx)
            x = self._qp(f"{name}_b{b}", k, 0)(h=H[idx, idx], g=g[idx], lbx=lb[idx], ubx=ub[idx])["x"]
            for i, j in enumerate(idx):
                parts[j] = x[i]
        return ca.vertcat(*parts)

    @staticmethod
    def _components(H: ca.SX) -> list[list[int]]:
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

    @staticmethod
    def _compact(active: ca.SX, K: int, candidates: list[int]) -> ca.SX:
        """(K,) indices of the first K true entries of `active` (P,) among `candidates`, in order;
        slots beyond the count hold P (a padding row). Prefix counts, then one-hot sums: branch-free,
        so it code-generates."""
        P = active.shape[0]
        count, idx = 0, [P] * K
        for i in candidates:
            count = count + active[i]
            for k in range(K):
                idx[k] = idx[k] + (i - P) * active[i] * (count == k + 1)
        return ca.vertcat(*idx)

    def _iteration(self, n_c: int, post_levels: list, split: bool = False) -> ca.Function:
        """One solver iteration as an MX Function (q, t, q0, dt, vscale, slack, *pre(q, t, q0, dt,
        vscale)[, J_d, lb_d]) -> (q_next, slack): given `pre`'s SX quantities at q, level 1's QP, the
        lower levels, then the projection onto the box. With n_c collision rows J_d dq >= lb_d
        (linearised at q, where the iteration starts).
        `split`: instead, per block of level 1 (one per arm), n_c rows on that block's joints
        (inputs J_d_b (n_c, block size), lb_d_b, for each block), and every level is one QP per block."""
        o, n, lam = self.opts, self.n, self.opts.damping
        qk = ca.MX.sym("q", n)
        tm = ca.MX.sym("t", N_TARGET)
        qm = ca.MX.sym("q0", n)
        dtm = ca.MX.sym("dt")
        vsm = ca.MX.sym("vscale")
        slack_in = ca.MX.sym("slack")
        slack = slack_in
        rho = o.slack_weight
        out = [ca.MX.sym(f"pre{i}", self.pre.sparsity_out(i)) for i in range(self.pre.n_out())]
        H, g, lbm, ubm = out[0], out[1], out[2], out[3]
        extra_in = []
        if n_c and split:
            blocks = self._blocks
            rows_b = [(ca.MX.sym(f"Jd{b}", n_c, len(idx)), ca.MX.sym(f"lbd{b}", n_c)) for b, idx in enumerate(blocks)]
            extra_in = [x for r in rows_b for x in r]
            dq_parts, Jd, lbd, w1 = [None] * n, ca.MX(len(blocks) * n_c, n), [], ca.MX(0)
            for b, (idx, (Jb, lb0)) in enumerate(zip(blocks, rows_b, strict=True)):
                k = len(idx)
                x = self._qp(f"level1c_b{b}", k + 1, n_c)(
                    h=ca.diagcat(H[idx, idx], ca.MX(rho)), g=ca.vertcat(g[idx], 0), lbx=ca.vertcat(lbm[idx], 0),
                    ubx=ca.vertcat(ubm[idx], ca.inf), a=ca.horzcat(Jb, ca.MX.ones(n_c)), lba=lb0,
                    uba=ca.inf * ca.DM.ones(n_c))["x"]
                for i, j in enumerate(idx):
                    dq_parts[j] = x[i]
                w1 = ca.fmax(w1, x[k])
                Jd[b * n_c:(b + 1) * n_c, idx] = Jb
                lbd.append(lb0)
            dq = ca.vertcat(*dq_parts)
            lbd = ca.vertcat(*lbd)
            n_c = len(blocks) * n_c
            slack = ca.fmax(slack, w1)
        elif n_c:
            Jd, lb0 = ca.MX.sym("Jd", n_c, n), ca.MX.sym("lbd", n_c)
            extra_in = [Jd, lb0]
            lbd = lb0
            x = self._qp("level1c", n + 1, n_c)(
                h=ca.diagcat(H, ca.MX(rho)), g=ca.vertcat(g, 0), lbx=ca.vertcat(lbm, 0),
                ubx=ca.vertcat(ubm, ca.inf), a=ca.horzcat(Jd, ca.MX.ones(n_c)), lba=lbd,
                uba=ca.inf * ca.DM.ones(n_c))["x"]
            dq, w1 = x[:n], ca.fmax(x[n], 0)
            slack = ca.fmax(slack, w1)
        else:
            dq = self._box_qp("level1" if o.solver != "wqp" else "wqp", H, g, lbm, ubm)
        if o.solver == "hqp-nullspace":
            for i, k in enumerate(post_levels):
                N, H2, BJ, Be, Nr = out[4 + 5 * i: 9 + 5 * i]
                g2 = ca.mtimes(BJ, dq) - Be - lam * (Nr - ca.mtimes(N.T, dq))
                inf = ca.inf * ca.DM.ones(k)
                # u = 0 must stay feasible although dq meets its bounds only to the solver's
                # tolerance (daqp reports "infeasible" for a 1e-16 overshoot otherwise)
                ublocks = self._ublocks[i] if (split or not n_c) else None
                if ublocks:
                    # one QP per arm: u_b, its joints' bound rows, its collision rows (split mode)
                    parts = [None] * k
                    for b, (cols, ub_) in enumerate(zip(self._blocks, ublocks, strict=True)):
                        Nb = N[cols, ub_]
                        kb = len(ub_)
                        lo_b, hi_b = ca.fmin(lbm[cols] - dq[cols], 0), ca.fmax(ubm[cols] - dq[cols], 0)
                        if n_c:
                            r = slice(b * (n_c // len(self._blocks)), (b + 1) * (n_c // len(self._blocks)))
                            Jb, lbb = Jd[r, cols], lbd[r]
                            nr = Jb.shape[0]
                            gap = ca.fmax(ca.mmax(lbb - ca.mtimes(Jb, dq[cols])), 0)
                            x = self._qp(f"level{i + 2}c_b{b}", kb + 1, len(cols) + nr)(
                                h=ca.diagcat(H2[ub_, ub_], ca.MX(rho)), g=ca.vertcat(g2[ub_], 0),
                                lbx=ca.vertcat(-ca.inf * ca.DM.ones(kb), 0),
                                ubx=ca.vertcat(ca.inf * ca.DM.ones(kb), ca.fmax(w1, gap)),
                                a=ca.vertcat(ca.horzcat(Nb, ca.MX.zeros(len(cols), 1)),
                                             ca.horzcat(ca.mtimes(Jb, Nb), ca.MX.ones(nr))),
                                lba=ca.vertcat(lo_b, lbb - ca.mtimes(Jb, dq[cols])),
                                uba=ca.vertcat(hi_b, ca.inf * ca.DM.ones(nr)))["x"]
                        else:
                            x = self._qp(f"level{i + 2}_b{b}", kb, len(cols))(
                                h=H2[ub_, ub_], g=g2[ub_], lbx=-ca.inf * ca.DM.ones(kb), ubx=ca.inf * ca.DM.ones(kb),
                                a=Nb, lba=lo_b, uba=hi_b)["x"]
                        for j, c in enumerate(ub_):
                            parts[c] = x[j]
                    u = ca.vertcat(*parts)
                elif n_c:
                    # collision rows: J_d (dq + N u) + w2 >= lb_d, w2 within level 1's slack
                    gap = ca.fmax(ca.mmax(lbd - ca.mtimes(Jd, dq)), 0)
                    A2 = ca.vertcat(ca.horzcat(N, ca.MX.zeros(n, 1)),
                                    ca.horzcat(ca.mtimes(Jd, N), ca.MX.ones(n_c)))
                    x = self._qp(f"level{i + 2}c", k + 1, n + n_c)(
                        h=ca.diagcat(H2, ca.MX(rho)), g=ca.vertcat(g2, 0), lbx=ca.vertcat(-inf, 0),
                        ubx=ca.vertcat(inf, ca.fmax(w1, gap)), a=A2,
                        lba=ca.vertcat(ca.fmin(lbm - dq, 0), lbd - ca.mtimes(Jd, dq)),
                        uba=ca.vertcat(ca.fmax(ubm - dq, 0), ca.inf * ca.DM.ones(n_c)))["x"]
                    u = x[:k]
                else:
                    u = self._qp(f"level{i + 2}", k, n)(h=H2, g=g2, lbx=-inf, ubx=inf, a=N,
                                                         lba=ca.fmin(lbm - dq, 0), uba=ca.fmax(ubm - dq, 0))["x"]
                dq = self._feasible_step(dq, ca.mtimes(N, u), lbm, ubm)
        elif o.solver == "hqp-original":
            Aeq = self._J1(qk, tm)
            beq = ca.mtimes(Aeq, dq)
            for i in range(len(post_levels)):
                H2, g2, Jl = out[4 + 3 * i: 7 + 3 * i]
                ne = int(Aeq.shape[0])
                if n_c:
                    gap = ca.fmax(ca.mmax(lbd - ca.mtimes(Jd, dq)), 0)
                    x = self._qp(f"orig{i + 2}c", n + 1, ne + n_c)(
                        h=ca.diagcat(H2, ca.MX(rho)), g=ca.vertcat(g2, 0), lbx=ca.vertcat(lbm, 0),
                        ubx=ca.vertcat(ubm, ca.fmax(w1, gap)),
                        a=ca.vertcat(ca.horzcat(Aeq, ca.MX.zeros(ne, 1)), ca.horzcat(Jd, ca.MX.ones(n_c))),
                        lba=ca.vertcat(beq, lbd), uba=ca.vertcat(beq, ca.inf * ca.DM.ones(n_c)))["x"]
                    dq2 = x[:n]
                else:
                    dq2 = self._qp(f"orig{i + 2}", n, ne)(h=H2, g=g2, lbx=lbm, ubx=ubm, a=Aeq,
                                                          lba=beq, uba=beq)["x"]
                # Keep the higher levels' optimum: a solve that broke the equality (daqp can, on
                # degenerate active sets) is rejected and the level contributes nothing this time.
                viol = ca.norm_inf(ca.mtimes(Aeq, dq2) - beq)
                delta = ca.if_else(viol <= 1e-10 * (1 + ca.norm_inf(beq)), dq2 - dq, ca.MX.zeros(n))
                dq = self._feasible_step(dq, delta, lbm, ubm)
                Aeq = ca.vertcat(Aeq, Jl)
                beq = ca.vertcat(beq, ca.mtimes(Jl, dq))
        # QP solvers meet bounds only to their tolerance (daqp's dual active set can overshoot
        # after a failed solve): project onto the box so the limits hold exactly.
        q_next = qk + ca.fmin(ca.fmax(dq, lbm), ubm)
        return ca.Function(f"motionc_iteration{'_c' if n_c else ''}{'s' if split else ''}",
                           [qk, tm, qm, dtm, vsm, slack_in, *out, *extra_in],
                           [q_next, slack])

    def _build(self, q, t, r) -> None:
        o, n, lam = self.opts, self.n, self.opts.damping
        (J1, e1) = self.levels[0]
        extra, lb, ub = self._bounds(q)
        I = ca.SX.eye(n)  # noqa: E741
        if o.solver == "wqp":
            J2, e2 = self.levels[1]
            w2 = o.elbow_weight**2
            H = ca.mtimes(J1.T, J1) + w2 * ca.mtimes(J2.T, J2) + lam * I
            g = -(ca.mtimes(J1.T, e1) + w2 * ca.mtimes(J2.T, e2)) - lam * r
        else:
            H = ca.mtimes(J1.T, J1) + lam * I
            g = -ca.mtimes(J1.T, e1) - lam * r
        pre_out = [H, g, lb, ub]
        self._blocks = self._components(H)
        self.collision = None
        if o.collision or o.scene:
            from motionc.robot.collision import distance_rows, load_collision
            from motionc.robot.scene import load_scene

            cc = load_collision(self.robot, load_scene(o.scene) if o.scene else None, self_pairs=o.collision)
            if cc is not None:
                d, Jd, bound = distance_rows(self.tasks.kin, cc)
                ds = ca.DM([p[2] for p in cc.pairs])
                dt_sym = extra[1]
                damper = -cc.xi * dt_sym * (d - ds) / (cc.d_influence - ds)
                # a discrete step never asks for more than closing the gap to d_safe: no approach past
                # it, no push beyond it (this also keeps long steps, e.g. dt = 1 s, sensible)
                damper = ca.if_else(d >= ds, ca.fmax(damper, ds - d), ca.fmin(damper, ds - d))
                lbd = ca.if_else(d < cc.d_influence, damper, -1e3)
                self.collision = cc
                self.distance_fun = ca.Function("distances", [q], [d])
                # per block of level 1 (arm): which rows touch its joints, and its share of each
                touch = [[any(not Jd[i, j].is_zero() for j in idx) for i in range(len(cc.pairs))]
                         for idx in self._blocks]
                members = [[i for i, x in enumerate(tc) if x] for tc in touch]
                self._row_share = [[tc[i] / max(1, sum(tb[i] for tb in touch)) for i in range(len(cc.pairs))]
                                   for tc in touch]
                # which pairs are within influence (per block, the first 2 `max_rows` of them), and
                # the most a block has: most frames need only a few rows
                active = d < cc.d_influence
                K = cc.max_rows
                idx, most = [], 0
                for mine in members:
                    idx.append(self._compact(active, 2 * K, mine))
                    most = ca.fmax(most, sum(active[i] for i in mine))
                # the iteration's rows, linearised where it starts: J_d dq >= lb_d; each with a last
                # row, zero and inactive, that the gathered rows are padded with
                per_block = []
                for b in range(len(self._blocks) if K > 0 else 0):
                    per_block += [idx[b], ca.vertcat(ca.DM(self._row_share[b]) * lbd, -1e3)]
                self.collision_rows = ca.Function("motionc_collision_rows", [q, dt_sym], [
                    ca.vertcat(Jd, ca.SX.zeros(1, n)), ca.vertcat(lbd, -1e3), most, d, *per_block])
                # the first 4K rows within influence per block, computed only when that many are
                dd = ca.SX.sym("d", len(cc.pairs))
                self.collision_rows_4k = ca.Function("motionc_collision_rows_4k", [dd], [
                    self._compact(dd < cc.d_influence, 4 * K, mine) for mine in members])
                bound_margin = ca.mmin(bound) - cc.d_influence
        n_c = 0 if self.collision is None else len(self.collision.pairs)
        post_levels = []  # per lower level: the SX quantities its QP needs
        self._ublocks = []  # per lower level (hqp-nullspace): per arm block, its u indices (None: one QP)
        if o.solver == "hqp-nullspace":
            N = ca.SX.eye(n)
            for Jl, el in self.levels[1:]:
                A = ca.mtimes(self.levels[len(post_levels)][0], N)
                if A.shape[0] >= A.shape[1]:
                    break
                Nl, ublocks = null_space_basis_blocks(A, self._blocks if not post_levels else [list(range(A.shape[1]))])
                N = ca.mtimes(N, Nl)
                B = ca.mtimes(Jl, N)
                # the level splits per arm when N is block-diagonal by arm and each task row of this level
                # moves one arm's u only (then its Hessian, bound rows and collision rows split too)
                split = len(ublocks) == len(self._blocks) > 1 and all(
                    sum(any(not B[i, c].is_zero() for c in ub) for ub in ublocks) <= 1 for i in range(B.shape[0]))
                self._ublocks.append(ublocks if split else None)
                k = N.shape[1]
                pre_out += [N, ca.mtimes(B.T, B) + lam * ca.SX.eye(k), ca.mtimes(B.T, Jl), ca.mtimes(B.T, el),
                            ca.mtimes(N.T, r)]
                post_levels.append(k)
        elif o.solver == "hqp-original":
            for Jl, el in self.levels[1:]:
                pre_out += [ca.mtimes(Jl.T, Jl) + lam * I, -ca.mtimes(Jl.T, el) - lam * r, Jl]
                post_levels.append(int(Jl.shape[0]))
        self._J1 = ca.Function("J1", [q, t], [self.levels[0][0]])
        self.pre = ca.Function("motionc_pre", [q, t] + extra, pre_out)
        if n_c:
            self.pre_bound = ca.Function("motionc_pre_b", [q, t] + extra, pre_out + [bound_margin])
        qm = ca.MX.sym("q", n)
        tm = ca.MX.sym("t", N_TARGET)
        dtm = ca.MX.sym("dt")
        vsm = ca.MX.sym("vscale")

        it = self._iteration(0, post_levels)  # inputs: q, t, q0, dt, vscale, slack, *pre
        n_pre = self.pre.n_out()
        pre = self.pre
        if n_c:
            # Each iteration linearises the dampers where it starts (once per frame is not enough: a
            # closest point that moves along its capsule makes the frame-start gradient stale, and the
            # arm stalls against a constraint that is no longer there; seen on cmu_max_131_03).
            # Within influence, and with at most `max_rows` pairs within it per arm, the iteration
            # carries only those rows (the other rows are inactive: same optimum), per arm, so that
            # every level stays one small QP per arm: a row of both arms (arm against arm) is split,
            # each arm keeping its side of it to half the damper's bound (conservative). With more
            # pairs within influence, all rows.
            x = [ca.MX.sym(f"x{i}", it.sparsity_in(i)) for i in range(it.n_in())]  # q, t, q0, dt, vscale, slack, *pre
            Jd, lb0, most, d, *per_block = self.collision_rows(x[0], x[3])
            K = self.collision.max_rows
            m = len(x)
            a = [ca.MX.sym(f"a{i}", v.sparsity()) for i, v in enumerate(x + [Jd, lb0, d] + per_block)]
            a_x, a_J, a_d, a_pb = a[:m], a[m], a[m + 2], a[m + 3:]
            full = self._iteration(n_c + 1, post_levels)
            branches = [ca.Function("it_all", a, full(*a[:m + 2]))]

            def gathered(idx: list, k: int) -> list:
                """Per block, the rows of the first k pairs within influence (idx: per block, indices)."""
                out = []
                for b, cols in enumerate(self._blocks):
                    out += [a_J[idx[b][:k], cols], a_pb[2 * b + 1][idx[b][:k]]]
                return out

            if K > 0:
                idx2 = [a_pb[2 * b] for b in range(len(self._blocks))]
                idx4 = self.collision_rows_4k(a_d)
                idx4 = [idx4] if isinstance(idx4, ca.MX) else list(idx4)
                for k, idx in ((4 * K, idx4), (2 * K, idx2), (K, idx2)):
                    near = self._iteration(k, post_levels, split=True)
                    branches.append(ca.Function(f"it_near{k}", a, near(*a_x, *gathered(idx, k))))
                pick = ca.Function.conditional("motionc_iteration_rows", branches[:-1], branches[-1])
                which = ca.if_else(most > 4 * K, 0, ca.if_else(most > 2 * K, 1, ca.if_else(most > K, 2, 3)))
                with_c = ca.Function("motionc_iteration_collision", x, pick(which, *x, Jd, lb0, d, *per_block))
            else:  # max_rows = 0: always all rows
                with_c = ca.Function("motionc_iteration_collision", x, branches[0](*x, Jd, lb0, d, *per_block))
            # A pair's damper only acts within d_influence; farther, its row is inactive and the slack
            # stays 0. While the capsules' bounding spheres say every pair is farther than that, the
            # iteration is solved without the collision rows (the same optimum: only inactive rows
            # are left out); otherwise with them. The switch evaluates only the branch it takes; the
            # bound comes with `pre` (one forward kinematics for both).
            switch = ca.Function.conditional("motionc_iteration_switch", [with_c], it)
            xs = [ca.MX.sym(f"s{i}", v.sparsity()) for i, v in enumerate(x)] + [ca.MX.sym("bound")]
            it = ca.Function("motionc_iteration_any", xs, switch(ca.if_else(xs[-1] > 0, 1, 0), *xs[:-1]))
            pre = self.pre_bound
        qk, slack = qm, ca.MX(0)
        for _ in range(o.iterations):
            out = pre(qk, tm, qm, dtm, vsm)
            qk, slack = it(qk, tm, qm, dtm, vsm, slack, *out[:n_pre], *out[n_pre:])
        self.step = ca.Function("motionc_step", [qm, tm, dtm, vsm], [qk, slack], ["q", "t", "dt", "vscale"],
                                ["q_next", "slack"])
