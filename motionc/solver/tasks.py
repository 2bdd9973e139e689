"""Symbolic task quantities: wrist/elbow poses and Jacobians in the root frame, null-space bases."""

from __future__ import annotations

import casadi as ca

from motionc.layout import SLICES
from motionc.robot import SIDES, Robot
from motionc.robot.kinematics import SymbolicKinematics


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


def null_space_basis_blocks(A: ca.SX, blocks: list[list[int]]) -> tuple[ca.SX, list[list[int]]]:
    """`null_space_basis` per column block of A when every row of A touches one block only
    (structurally): block-diagonal, so the levels below split per block as level 1 does. Returns
    the basis (k, k - m) and, per block, the indices of its basis columns. Falls back to one block."""
    m, k = A.shape
    owner = []
    for i in range(m):
        bs = {b for b, idx in enumerate(blocks) for j in idx if not A[i, j].is_zero()}
        if len(bs) != 1:
            return null_space_basis(A), [list(range(k - m))]
        owner.append(bs.pop())
    cols, c0 = [], 0
    N = ca.SX(k, k - m)
    for b, idx in enumerate(blocks):
        rows = [i for i in range(m) if owner[i] == b]
        if len(rows) >= len(idx):
            return null_space_basis(A), [list(range(k - m))]
        Nb = null_space_basis(A[rows, idx]) if rows else ca.SX.eye(len(idx))
        kb = Nb.shape[1]
        N[idx, c0:c0 + kb] = Nb
        cols.append(list(range(c0, c0 + kb)))
        c0 += kb
    return N, cols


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
        self.kin = k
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



def task_rows(T: TaskModel, task: str, side: str, t: ca.SX, gain: float, orientation_weight: float
              ) -> tuple[ca.SX, ca.SX]:
    """One side's rows of a task (`options.TASKS`) at T.q against the target vector t (motionc.layout):
    (J, e) with e = gain * (target - current); wrist orientation rows (rad) weighted by
    `orientation_weight` (m/rad) so they weigh like metres."""
    if task == "wrist_position":
        p, _, J = T.wrist[side]
        return J[0:3, :], gain * (t[SLICES[f"{side}_wrist_pos"]] - p)
    if task == "wrist_orientation":
        _, R, J = T.wrist[side]
        R_t = ca.reshape(t[SLICES[f"{side}_wrist_rot"]], 3, 3)
        return orientation_weight * J[3:6, :], orientation_weight * gain * rotation_error(R_t, R)
    if task == "elbow_position":
        p, J = T.elbow[side]
        return J, gain * (t[SLICES[f"{side}_elbow_pos"]] - p)
    raise ValueError(f"unknown task {task!r}")


def level_rows(T: TaskModel, tasks: tuple[str, ...], t: ca.SX, gain: float, orientation_weight: float
               ) -> tuple[ca.SX, ca.SX]:
    """A priority level's stacked (J, e): per side (SIDES order), its tasks in the given order."""
    J, e = [], []
    for s in SIDES:
        for task in tasks:
            Jt, et = task_rows(T, task, s, t, gain, orientation_weight)
            J.append(Jt)
            e.append(et)
    return ca.vertcat(*J), ca.vertcat(*e)
