"""The four formulations of the per-frame problem, as objects with one small interface.

All share level 1's QP (hard joint position and velocity limits as bounds, collision rows when on)
and differ in what level 1 minimises and in what follows it:

  qp             one QP on level 1 only (the paper's "traditional QP");
  wqp            one QP on every level, level t weighted by `elbow_weight**(t - 1)`: no strict priority;
  hqp-original   level t keeps every higher level's optimum as equality constraints (METHOD eq. 5);
  hqp-nullspace  level t optimises u in dq = dq*_{t-1} + N_{t-1} u, N an orthonormal basis of the null
                 space of the stacked higher-level Jacobians (eqs. 8-11), from a Householder QR written
                 in CasADi SX (so it code-generates); the variable shrinks from n to n - rank.

A formulation gives: `levels(all)` (which levels it uses), `objective` (level 1's H, g in SX),
`prepare` (SX quantities the lower levels need, computed with level 1's before the iteration) and
`lower` (the lower levels' QPs in the iteration's MX graph, after level 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from motionc.solver.collision_rows import RowSet
from motionc.solver.tasks import null_space_basis_blocks

Level = tuple[ca.SX, ca.SX]  # (J (rows, n), e (rows,)) of one priority level, weighted


@dataclass
class Iteration:
    """What a formulation's lower levels see inside one iteration (MX): the start configuration and
    targets, the step bounds, level 1's collision rows, and their share of `pre`'s outputs."""

    qk: ca.MX
    tm: ca.MX
    lbm: ca.MX
    ubm: ca.MX
    rows: RowSet
    pre: list  # the outputs of `prepare`, as MX inputs


class Formulation:
    """Level 1 only: the plain QP."""

    name = "qp"
    level1_qp = "level1"  # name of level 1's bounds-only QP
    posture = False  # whether an optional posture level joins the hierarchy
    max_levels: int | None = 1  # how many of the configured levels it uses (None: all)

    def levels(self, levels: list[Level]) -> list[Level]:
        return levels if self.max_levels is None else levels[:self.max_levels]

    def objective(self, levels: list[Level], lam: float, r: ca.SX, I: ca.SX) -> tuple[ca.SX, ca.SX]:  # noqa: E741
        """Level 1's Hessian and gradient: |J1 dq - e1|^2 + lam |dq - r|^2."""
        J1, e1 = levels[0]
        return ca.mtimes(J1.T, J1) + lam * I, -ca.mtimes(J1.T, e1) - lam * r

    def prepare(self, h, levels: list[Level], lam: float, r: ca.SX, I: ca.SX) -> list[ca.SX]:  # noqa: E741
        """SX quantities of the lower levels (appended to `pre`'s outputs)."""
        return []

    def lower(self, h, it: Iteration, dq: ca.MX) -> ca.MX:
        """The lower levels after level 1's dq."""
        return dq


class WeightedQP(Formulation):
    """Every level in one QP, level t weighted by elbow_weight**(t - 1) (w = 0.3: elbow 0.09 in H)."""

    name = "wqp"
    level1_qp = "wqp"
    max_levels = None

    def __init__(self, elbow_weight: float):
        self.w = elbow_weight

    def objective(self, levels, lam, r, I):  # noqa: E741
        J1, e1 = levels[0]
        H, g = ca.mtimes(J1.T, J1), ca.mtimes(J1.T, e1)
        for t, (J, e) in enumerate(levels[1:], start=2):
            w2 = (self.w ** (t - 1)) ** 2
            H = H + w2 * ca.mtimes(J.T, J)
            g = g + w2 * ca.mtimes(J.T, e)
        return H + lam * I, -g - lam * r


class HQPOriginal(Formulation):
    """Strict priority by equality constraints: level t's QP keeps J_s dq = J_s dq*_{t-1} for s < t."""

    name, posture, max_levels = "hqp-original", True, None

    def prepare(self, h, levels, lam, r, I):  # noqa: E741
        self.n_eq = []
        out = []
        for Jl, el in levels[1:]:
            out += [ca.mtimes(Jl.T, Jl) + lam * I, -ca.mtimes(Jl.T, el) - lam * r, Jl]
            self.n_eq.append(int(Jl.shape[0]))
        return out

    def lower(self, h, it, dq):
        n, rows, lbm, ubm, rho = h.n, it.rows, it.lbm, it.ubm, h.opts.slack_weight
        n_c, Jd, lbd = rows.n_c, rows.Jd, rows.lbd
        Aeq = h.J1(it.qk, it.tm)
        beq = ca.mtimes(Aeq, dq)
        for i in range(len(self.n_eq)):
            H2, g2, Jl = it.pre[3 * i: 3 * i + 3]
            ne = int(Aeq.shape[0])
            if n_c:
                gap = ca.fmax(ca.mmax(lbd - ca.mtimes(Jd, dq)), 0)
                x = h.qp(f"orig{i + 2}c", n + 1, ne + n_c)(
                    h=ca.diagcat(H2, ca.MX(rho)), g=ca.vertcat(g2, 0), lbx=ca.vertcat(lbm, 0),
                    ubx=ca.vertcat(ubm, ca.fmax(rows.w1, gap)),
                    a=ca.vertcat(ca.horzcat(Aeq, ca.MX.zeros(ne, 1)), ca.horzcat(Jd, ca.MX.ones(n_c))),
                    lba=ca.vertcat(beq, lbd), uba=ca.vertcat(beq, ca.inf * ca.DM.ones(n_c)))["x"]
                dq2 = x[:n]
            else:
                dq2 = h.qp(f"orig{i + 2}", n, ne)(h=H2, g=g2, lbx=lbm, ubx=ubm, a=Aeq, lba=beq, uba=beq)["x"]
            # Keep the higher levels' optimum: a solve that broke the equality (daqp can, on
            # degenerate active sets) is rejected and the level contributes nothing this time.
            viol = ca.norm_inf(ca.mtimes(Aeq, dq2) - beq)
            delta = ca.if_else(viol <= 1e-10 * (1 + ca.norm_inf(beq)), dq2 - dq, ca.MX.zeros(n))
            dq = h.feasible_step(dq, delta, lbm, ubm)
            Aeq = ca.vertcat(Aeq, Jl)
            beq = ca.vertcat(beq, ca.mtimes(Jl, dq))
        return dq


class HQPNullspace(Formulation):
    """Strict priority by null-space projection: level t solves for u in dq*_{t-1} + N_{t-1} u."""

    name, posture, max_levels = "hqp-nullspace", True, None

    def prepare(self, h, levels, lam, r, I):  # noqa: E741
        self.sizes = []  # per lower level: the size of its u
        self.ublocks = []  # per lower level: per arm block, its u indices (None: one QP)
        out = []
        N = ca.SX.eye(h.n)
        blocks = h.blocks  # the column blocks of the current null-space basis (joints at first)
        for Jl, el in levels[1:]:
            A = ca.mtimes(levels[len(self.sizes)][0], N)
            if A.shape[0] >= A.shape[1]:
                break  # no redundancy left for this level and the ones below
            Nl, ublocks = null_space_basis_blocks(A, blocks)
            N = ca.mtimes(N, Nl)
            B = ca.mtimes(Jl, N)
            # the level splits per arm when N is block-diagonal by arm and each task row of this level
            # moves one arm's u only (then its Hessian, bound rows and collision rows split too)
            split = len(ublocks) == len(h.blocks) > 1 and all(
                sum(any(not B[i, c].is_zero() for c in ub) for ub in ublocks) <= 1 for i in range(B.shape[0]))
            self.ublocks.append(ublocks if split else None)
            blocks = ublocks
            k = N.shape[1]
            out += [N, ca.mtimes(B.T, B) + lam * ca.SX.eye(k), ca.mtimes(B.T, Jl), ca.mtimes(B.T, el),
                    ca.mtimes(N.T, r)]
            self.sizes.append(k)
        return out

    def lower(self, h, it, dq):
        lam, rho, lbm, ubm, rows = h.opts.damping, h.opts.slack_weight, it.lbm, it.ubm, it.rows
        n, n_c, Jd, lbd = h.n, rows.n_c, rows.Jd, rows.lbd
        for i, k in enumerate(self.sizes):
            N, H2, BJ, Be, Nr = it.pre[5 * i: 5 * i + 5]
            g2 = ca.mtimes(BJ, dq) - Be - lam * (Nr - ca.mtimes(N.T, dq))
            inf = ca.inf * ca.DM.ones(k)
            # u = 0 must stay feasible although dq meets its bounds only to the solver's tolerance
            # (daqp reports "infeasible" for a 1e-16 overshoot otherwise)
            ublocks = self.ublocks[i] if (rows.split or not n_c) else None
            if ublocks:
                # one QP per arm: u_b, its joints' bound rows, its collision rows (split mode)
                parts = [None] * k
                for b, (cols, ub_) in enumerate(zip(h.blocks, ublocks, strict=True)):
                    Nb = N[cols, ub_]
                    kb = len(ub_)
                    lo_b, hi_b = ca.fmin(lbm[cols] - dq[cols], 0), ca.fmax(ubm[cols] - dq[cols], 0)
                    if n_c:
                        Jb, lbb = rows.block(b, cols)
                        nr = Jb.shape[0]
                        gap = ca.fmax(ca.mmax(lbb - ca.mtimes(Jb, dq[cols])), 0)
                        x = h.qp(f"level{i + 2}c_b{b}", kb + 1, len(cols) + nr)(
                            h=ca.diagcat(H2[ub_, ub_], ca.MX(rho)), g=ca.vertcat(g2[ub_], 0),
                            lbx=ca.vertcat(-ca.inf * ca.DM.ones(kb), 0),
                            ubx=ca.vertcat(ca.inf * ca.DM.ones(kb), ca.fmax(rows.w1, gap)),
                            a=ca.vertcat(ca.horzcat(Nb, ca.MX.zeros(len(cols), 1)),
                                         ca.horzcat(ca.mtimes(Jb, Nb), ca.MX.ones(nr))),
                            lba=ca.vertcat(lo_b, lbb - ca.mtimes(Jb, dq[cols])),
                            uba=ca.vertcat(hi_b, ca.inf * ca.DM.ones(nr)))["x"]
                    else:
                        x = h.qp(f"level{i + 2}_b{b}", kb, len(cols))(
                            h=H2[ub_, ub_], g=g2[ub_], lbx=-ca.inf * ca.DM.ones(kb), ubx=ca.inf * ca.DM.ones(kb),
                            a=Nb, lba=lo_b, uba=hi_b)["x"]
                    for j, c in enumerate(ub_):
                        parts[c] = x[j]
                u = ca.vertcat(*parts)
            elif n_c:
                # collision rows: J_d (dq + N u) + w2 >= lb_d, w2 within level 1's slack
                gap = ca.fmax(ca.mmax(lbd - ca.mtimes(Jd, dq)), 0)
                A2 = ca.vertcat(ca.horzcat(N, ca.MX.zeros(n, 1)), ca.horzcat(ca.mtimes(Jd, N), ca.MX.ones(n_c)))
                x = h.qp(f"level{i + 2}c", k + 1, n + n_c)(
                    h=ca.diagcat(H2, ca.MX(rho)), g=ca.vertcat(g2, 0), lbx=ca.vertcat(-inf, 0),
                    ubx=ca.vertcat(inf, ca.fmax(rows.w1, gap)), a=A2,
                    lba=ca.vertcat(ca.fmin(lbm - dq, 0), lbd - ca.mtimes(Jd, dq)),
                    uba=ca.vertcat(ca.fmax(ubm - dq, 0), ca.inf * ca.DM.ones(n_c)))["x"]
                u = x[:k]
            else:
                u = h.qp(f"level{i + 2}", k, n)(h=H2, g=g2, lbx=-inf, ubx=inf, a=N,
                                                 lba=ca.fmin(lbm - dq, 0), uba=ca.fmax(ubm - dq, 0))["x"]
            dq = h.feasible_step(dq, ca.mtimes(N, u), lbm, ubm)
        return dq


def formulation(name: str, elbow_weight: float = 0.3) -> Formulation:
    """The formulation object of `SolverOptions.solver`."""
    if name == "wqp":
        return WeightedQP(elbow_weight)
    kinds = {f.name: f for f in (Formulation, HQPOriginal, HQPNullspace)}
    if name not in kinds:
        raise ValueError(f"unknown solver {name}")
    return kinds[name]()
