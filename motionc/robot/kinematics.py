"""Symbolic forward kinematics and frame Jacobians, built by walking a Pinocchio `Model`.

pip's `pin` has no `pinocchio.casadi`, so we rebuild the kinematic tree in CasADi SX: joint
placements and frame placements are constants, each 1-DOF joint contributes a rotation about (or a
translation along) its axis. Jacobians are geometric (LOCAL_WORLD_ALIGNED convention: linear rows
are the velocity of the frame origin, angular rows the angular velocity, both in world axes).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from motionc.errors import MotioncError

_REVOLUTE_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
_PRISMATIC_AXES = {"JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0), "JointModelPZ": (0.0, 0.0, 1.0)}


def _joint_kind(jm) -> tuple[str, np.ndarray]:
    """('revolute'|'prismatic', unit axis in the joint frame) of a 1-DOF Pinocchio joint model."""
    name = jm.shortname()
    if name in _REVOLUTE_AXES:
        return "revolute", np.array(_REVOLUTE_AXES[name])
    if name in _PRISMATIC_AXES:
        return "prismatic", np.array(_PRISMATIC_AXES[name])
    ext = jm.extract() if hasattr(jm, "extract") else jm
    if name == "JointModelRevoluteUnaligned":
        return "revolute", np.asarray(ext.axis, dtype=float).ravel()
    if name == "JointModelPrismaticUnaligned":
        return "prismatic", np.asarray(ext.axis, dtype=float).ravel()
    raise MotioncError(f"joint type {name} is not supported in the active kinematic chain")


def _axis_rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rodrigues rotation matrix about a constant unit axis."""
    x, y, z = (float(a) for a in axis)
    c, s = ca.cos(angle), ca.sin(angle)
    C = 1 - c
    return ca.vertcat(
        ca.horzcat(c + x * x * C, x * y * C - z * s, x * z * C + y * s),
        ca.horzcat(y * x * C + z * s, c + y * y * C, y * z * C - x * s),
        ca.horzcat(z * x * C - y * s, z * y * C + x * s, c + z * z * C),
    )


@dataclass
class SymbolicPose:
    """A frame's world pose and its Jacobian as SX expressions of q."""

    R: ca.SX  # (3, 3) world rotation
    p: ca.SX  # (3,) world position, m
    J: ca.SX  # (6, nv) [linear; angular], LOCAL_WORLD_ALIGNED


class SymbolicKinematics:
    """Symbolic tree of a Pinocchio model with only 1-DOF joints (revolute or prismatic).

    `q` is the SX symbol of the configuration (nq,); `frame(name)` gives a `SymbolicPose`.
    """

    def __init__(self, model: pin.Model):
        if model.nq != model.nv:
            raise MotioncError("symbolic kinematics needs a model whose joints all have nq == nv")
        self.model = model
        self.q = ca.SX.sym("q", model.nq)
        self._R: list[ca.SX] = [ca.SX.eye(3)]
        self._p: list[ca.SX] = [ca.SX.zeros(3)]
        self._axis_world: list[ca.SX | None] = [None]
        self._kind: list[str | None] = [None]
        for i in range(1, model.njoints):
            jm = model.joints[i]
            kind, axis = _joint_kind(jm)
            parent = model.parents[i]
            M = model.jointPlacements[i]
            R0 = ca.mtimes(self._R[parent], ca.DM(M.rotation))
            p0 = self._p[parent] + ca.mtimes(self._R[parent], ca.DM(M.translation))
            qi = self.q[jm.idx_q]
            if kind == "revolute":
                R = ca.mtimes(R0, _axis_rotation(axis, qi))
                p = p0
            else:
                R = R0
                p = p0 + ca.mtimes(R0, ca.DM(axis)) * qi
            self._R.append(R)
            self._p.append(p)
            self._axis_world.append(ca.mtimes(R0, ca.DM(axis)))
            self._kind.append(kind)

    def frame(self, name: str) -> SymbolicPose:
        """World pose and LOCAL_WORLD_ALIGNED Jacobian of a Pinocchio frame."""
        if not self.model.existFrame(name):
            raise MotioncError(f"frame '{name}' is not in the model")
        f = self.model.frames[self.model.getFrameId(name)]
        j = f.parentJoint
        R = ca.mtimes(self._R[j], ca.DM(f.placement.rotation))
        p = self._p[j] + ca.mtimes(self._R[j], ca.DM(f.placement.translation))
        J = ca.SX.zeros(6, self.model.nv)
        k = j
        while k > 0:
            col = self.model.joints[k].idx_v
            a = self._axis_world[k]
            if self._kind[k] == "revolute":
                J[0:3, col] = ca.cross(a, p - self._p[k])
                J[3:6, col] = a
            else:
                J[0:3, col] = a
            k = self.model.parents[k]
        return SymbolicPose(R=R, p=p, J=J)

    def frame_function(self, names: list[str]) -> ca.Function:
        """CasADi Function q -> (p_i, R_i, J_i for each frame), world frame."""
        outs, labels = [], []
        for n in names:
            fp = self.frame(n)
            outs += [fp.p, fp.R, fp.J]
            labels += [f"p_{n}", f"R_{n}", f"J_{n}"]
        return ca.Function("frames", [self.q], outs, ["q"], labels)
