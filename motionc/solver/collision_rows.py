"""Collision rows of the HQP step: velocity dampers J_d dq >= lb_d per collision pair (self and scene),
their gathering per arm, the branch-free compaction of the pairs within influence, and the switches
that pick how many rows an iteration carries (none, the first K / 2K / 4K per arm, or all).

`CollisionRows` is built once per step, in SX, from the robot's collision config; a `RowSet` is the
rows one iteration variant carries (MX inputs of that iteration); `with_collision_rows` wraps the
rows-free iteration into the switched one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca


def compact(active: ca.SX, K: int, candidates: list[int]) -> ca.SX:
    """(K,) indices of the first K true entries of `active` (P,) among `candidates`, in order; slots
    beyond the count hold P (a padding row). Prefix counts, then one-hot sums: branch-free, so it
    code-generates."""
    P = active.shape[0]
    count, idx = 0, [P] * K
    for i in candidates:
        count = count + active[i]
        for k in range(K):
            idx[k] = idx[k] + (i - P) * active[i] * (count == k + 1)
    return ca.vertcat(*idx)


class CollisionRows:
    """The symbolic damper rows of a collision config `cc` (`robot.collision.load_collision`) for a
    step over n joints whose level-1 QP splits into `blocks` (one per arm).

    Functions: `rows(q, dt) -> (J_d padded, lb_d padded, most, d, *per block (indices of the first
    2K pairs within influence, that block's share of lb_d))`, `rows_4k(d) -> per block the first 4K`,
    `distance_fun(q) -> d`; `bound_margin` (SX of q) is > 0 while the capsules' bounding spheres say
    every pair is farther than d_influence."""

    def __init__(self, kin, cc, q: ca.SX, dt: ca.SX, n: int, blocks: list[list[int]]):
        from motionc.robot.collision import distance_rows

        self.cc, self.blocks = cc, blocks
        d, Jd, bound = distance_rows(kin, cc)
        ds = ca.DM([p[2] for p in cc.pairs])
        damper = -cc.xi * dt * (d - ds) / (cc.d_influence - ds)
        # a discrete step never asks for more than closing the gap to d_safe: no approach past it, no
        # push beyond it (this also keeps long steps, e.g. dt = 1 s, sensible)
        damper = ca.if_else(d >= ds, ca.fmax(damper, ds - d), ca.fmin(damper, ds - d))
        lbd = ca.if_else(d < cc.d_influence, damper, -1e3)
        self.distance_fun = ca.Function("distances", [q], [d])
        # per block of level 1 (arm): which rows touch its joints, and its share of each
        touch = [[any(not Jd[i, j].is_zero() for j in idx) for i in range(len(cc.pairs))] for idx in blocks]
        members = [[i for i, x in enumerate(tc) if x] for tc in touch]
        self.row_share = [[tc[i] / max(1, sum(tb[i] for tb in touch)) for i in range(len(cc.pairs))]
                          for tc in touch]
        # which pairs are within influence (per block, the first 2 `max_rows` of them), and the most
        # a block has: most frames need only a few rows
        active = d < cc.d_influence
        K = cc.max_rows
        idx, most = [], 0
        for mine in members:
            idx.append(compact(active, 2 * K, mine))
            most = ca.fmax(most, sum(active[i] for i in mine))
        # the iteration's rows, linearised where it starts: J_d dq >= lb_d; each with a last row, zero
        # and inactive, that the gathered rows are padded with
        per_block = []
        for b in range(len(blocks) if K > 0 else 0):
            per_block += [idx[b], ca.vertcat(ca.DM(self.row_share[b]) * lbd, -1e3)]
        self.rows = ca.Function("motionc_collision_rows", [q, dt], [
            ca.vertcat(Jd, ca.SX.zeros(1, n)), ca.vertcat(lbd, -1e3), most, d, *per_block])
        # the first 4K rows within influence per block, computed only when that many are
        dd = ca.SX.sym("d", len(cc.pairs))
        self.rows_4k = ca.Function("motionc_collision_rows_4k", [dd], [
            compact(dd < cc.d_influence, 4 * K, mine) for mine in members])
        self.bound_margin = ca.mmin(bound) - cc.d_influence

    @property
    def n_pairs(self) -> int:
        return len(self.cc.pairs)


@dataclass
class RowSet:
    """The collision rows one iteration variant carries: J_d dq + w >= lb_d with a slack w >= 0.

    `n_c` rows in all (`Jd` (n_c, n), `lbd` (n_c,)); `split`: `n_c // len(blocks)` rows per block
    (arm), each on that block's joints only (`block(b)`); `inputs`: the iteration's extra MX inputs."""

    n_c: int
    split: bool
    blocks: list[list[int]]
    inputs: list = field(default_factory=list)
    Jd: ca.MX | None = None
    lbd: ca.MX | None = None
    w1: ca.MX | None = None  # level 1's slack

    @staticmethod
    def make(n_c: int, split: bool, blocks: list[list[int]], n: int) -> RowSet:
        """Symbolic inputs for n_c rows (per block when `split`)."""
        if not n_c:
            return RowSet(0, split, blocks)
        if split:
            rows_b = [(ca.MX.sym(f"Jd{b}", n_c, len(idx)), ca.MX.sym(f"lbd{b}", n_c)) for b, idx in enumerate(blocks)]
            return RowSet(n_c, True, blocks, [x for r in rows_b for x in r])
        Jd, lb0 = ca.MX.sym("Jd", n_c, n), ca.MX.sym("lbd", n_c)
        return RowSet(n_c, False, blocks, [Jd, lb0], Jd, lb0)

    def level1(self, qp, H, g, lbm, ubm, rho: float, n: int) -> tuple[ca.MX, ca.MX]:
        """Level 1's QP with these rows and a slack of last resort (cost `rho` w^2): (dq, w1). In split
        mode one QP per block; afterwards `Jd`, `lbd` hold all blocks' rows and `n_c` counts them."""
        n_c, blocks = self.n_c, self.blocks
        if self.split:
            rows_b = [(self.inputs[2 * b], self.inputs[2 * b + 1]) for b in range(len(blocks))]
            dq_parts, Jd, lbd, w1 = [None] * n, ca.MX(len(blocks) * n_c, n), [], ca.MX(0)
            for b, (idx, (Jb, lb0)) in enumerate(zip(blocks, rows_b, strict=True)):
                k = len(idx)
                x = qp(f"level1c_b{b}", k + 1, n_c)(
                    h=ca.diagcat(H[idx, idx], ca.MX(rho)), g=ca.vertcat(g[idx], 0), lbx=ca.vertcat(lbm[idx], 0),
                    ubx=ca.vertcat(ubm[idx], ca.inf), a=ca.horzcat(Jb, ca.MX.ones(n_c)), lba=lb0,
                    uba=ca.inf * ca.DM.ones(n_c))["x"]
                for i, j in enumerate(idx):
                    dq_parts[j] = x[i]
                w1 = ca.fmax(w1, x[k])
                Jd[b * n_c:(b + 1) * n_c, idx] = Jb
                lbd.append(lb0)
            self.Jd, self.lbd, self.n_c, self.w1 = Jd, ca.vertcat(*lbd), len(blocks) * n_c, w1
            return ca.vertcat(*dq_parts), w1
        x = qp("level1c", n + 1, n_c)(
            h=ca.diagcat(H, ca.MX(rho)), g=ca.vertcat(g, 0), lbx=ca.vertcat(lbm, 0),
            ubx=ca.vertcat(ubm, ca.inf), a=ca.horzcat(self.Jd, ca.MX.ones(n_c)), lba=self.lbd,
            uba=ca.inf * ca.DM.ones(n_c))["x"]
        self.w1 = ca.fmax(x[n], 0)
        return x[:n], self.w1

    def block(self, b: int, cols: list[int]) -> tuple[ca.MX, ca.MX]:
        """Block b's rows on its joints `cols` (split mode): (J_d_b, lb_d_b)."""
        per = self.n_c // len(self.blocks)
        r = slice(b * per, (b + 1) * per)
        return self.Jd[r, cols], self.lbd[r]

    @staticmethod
    def gap(Jd, lbd, dq) -> ca.MX:
        """How far dq falls short of the rows (>= 0): a lower level's slack may use up to that."""
        return ca.fmax(ca.mmax(lbd - ca.mtimes(Jd, dq)), 0)


def with_collision_rows(cr: CollisionRows, iteration, it: ca.Function) -> ca.Function:
    """The switched iteration: `it` (rows-free; inputs q, t, q0, dt, vscale, slack, *pre) becomes
    (q, t, q0, dt, vscale, slack, *pre, bound) -> (q_next, slack). `iteration(n_c, split)` builds an
    iteration variant carrying n_c rows (per block when `split`).

    Each iteration linearises the dampers where it starts (once per frame is not enough: a closest
    point that moves along its capsule makes the frame-start gradient stale, and the arm stalls
    against a constraint that is no longer there; seen on cmu_max_131_03). Within influence, and with
    at most `max_rows` pairs within it per arm, the iteration carries only those rows (the other rows
    are inactive: same optimum), per arm, so that every level stays one small QP per arm: a row of
    both arms (arm against arm) is split, each arm keeping its side of it to half the damper's bound
    (conservative). With more pairs within influence, all rows."""
    blocks = cr.blocks
    x = [ca.MX.sym(f"x{i}", it.sparsity_in(i)) for i in range(it.n_in())]  # q, t, q0, dt, vscale, slack, *pre
    Jd, lb0, most, d, *per_block = cr.rows(x[0], x[3])
    K = cr.cc.max_rows
    m = len(x)
    a = [ca.MX.sym(f"a{i}", v.sparsity()) for i, v in enumerate(x + [Jd, lb0, d] + per_block)]
    a_x, a_J, a_d, a_pb = a[:m], a[m], a[m + 2], a[m + 3:]
    full = iteration(cr.n_pairs + 1, False)
    branches = [ca.Function("it_all", a, full(*a[:m + 2]))]

    def gathered(idx: list, k: int) -> list:
        """Per block, the rows of the first k pairs within influence (idx: per block, indices)."""
        out = []
        for b, cols in enumerate(blocks):
            out += [a_J[idx[b][:k], cols], a_pb[2 * b + 1][idx[b][:k]]]
        return out

    if K > 0:
        idx2 = [a_pb[2 * b] for b in range(len(blocks))]
        idx4 = cr.rows_4k(a_d)
        idx4 = [idx4] if isinstance(idx4, ca.MX) else list(idx4)
        for k, idx in ((4 * K, idx4), (2 * K, idx2), (K, idx2)):
            near = iteration(k, True)
            branches.append(ca.Function(f"it_near{k}", a, near(*a_x, *gathered(idx, k))))
        pick = ca.Function.conditional("motionc_iteration_rows", branches[:-1], branches[-1])
        which = ca.if_else(most > 4 * K, 0, ca.if_else(most > 2 * K, 1, ca.if_else(most > K, 2, 3)))
        with_c = ca.Function("motionc_iteration_collision", x, pick(which, *x, Jd, lb0, d, *per_block))
    else:  # max_rows = 0: always all rows
        with_c = ca.Function("motionc_iteration_collision", x, branches[0](*x, Jd, lb0, d, *per_block))
    # A pair's damper only acts within d_influence; farther, its row is inactive and the slack stays 0.
    # While the capsules' bounding spheres say every pair is farther than that, the iteration is
    # solved without the collision rows (the same optimum: only inactive rows are left out); otherwise
    # with them. The switch evaluates only the branch it takes; the bound comes with `pre` (one
    # forward kinematics for both).
    switch = ca.Function.conditional("motionc_iteration_switch", [with_c], it)
    xs = [ca.MX.sym(f"s{i}", v.sparsity()) for i, v in enumerate(x)] + [ca.MX.sym("bound")]
    return ca.Function("motionc_iteration_any", xs, switch(ca.if_else(xs[-1] > 0, 1, 0), *xs[:-1]))
