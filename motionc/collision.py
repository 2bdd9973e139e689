"""Self-collision avoidance: capsules on the robot's links, symbolic distances for the HQP.

Collision bodies are the MJCF's capsule and sphere geoms (one source of truth), attached to their
bodies (Pinocchio frames of the same name); `[collision]` of the robot config lists the pairs to keep
apart and their minimum distance. `distances(kin)` gives the SX vector of signed distances between
the capsules' surfaces (segment-segment distance minus both radii, parallel segments handled); the
HQP differentiates it and adds, per pair, the velocity damper
    d_dot >= -xi (d - d_safe) / (d_influence - d_safe)      when d < d_influence
as a hard constraint at every level (with one slack of last resort per level, heavily penalised).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import MotioncError
from .kinematics import SymbolicKinematics
from .robot import Robot


@dataclass(frozen=True)
class Capsule:
    name: str
    frame: str  # Pinocchio frame (the MJCF body)
    a: np.ndarray  # (3,) segment end in the frame, m
    b: np.ndarray  # (3,)
    radius: float  # m


@dataclass(frozen=True)
class CollisionConfig:
    pairs: list[tuple[Capsule, Capsule, float]]  # (capsule, capsule, d_safe m)
    d_influence: float  # m
    xi: float  # m/s


def load_collision(robot: Robot) -> CollisionConfig | None:
    cfg = robot.config.get("collision")
    if not cfg or not cfg.get("pairs"):
        return None
    if robot.model_file.suffix.lower() != ".xml":
        raise MotioncError("collision bodies come from MJCF geoms: this robot's model is not MJCF", robot.config_file)
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(robot.model_file))
    caps: dict[str, Capsule] = {}

    def capsule(name: str) -> Capsule:
        if name in caps:
            return caps[name]
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        if g < 0:
            raise MotioncError(f"collision geom '{name}' is not in the model", robot.config_file)
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))
        if not robot.model.existFrame(body):
            raise MotioncError(f"geom '{name}' hangs on body '{body}', which is no frame of the model",
                               robot.config_file)
        pos = m.geom_pos[g].copy()
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.geom_quat[g])
        axis = R.reshape(3, 3)[:, 2]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            h = float(m.geom_size[g][1])
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
            h = 0.0
        else:
            raise MotioncError(f"collision geom '{name}' must be a capsule or a sphere", robot.config_file)
        caps[name] = Capsule(name, body, pos - h * axis, pos + h * axis, float(m.geom_size[g][0]))
        return caps[name]

    d_safe = float(cfg.get("d_safe", 0.01))
    pairs = []
    for p in cfg["pairs"]:
        if len(p) not in (2, 3):
            raise MotioncError("each collision pair is [geom, geom] or [geom, geom, d_safe]", robot.config_file)
        pairs.append((capsule(p[0]), capsule(p[1]), float(p[2]) if len(p) == 3 else d_safe))
    return CollisionConfig(pairs, float(cfg.get("d_influence", 0.05)), float(cfg.get("xi", 0.5)))


def segment_distance(A, B, C, D) -> ca.SX:
    """Distance between segments AB and CD (SX, 3-vectors), clamped closest points (Ericson 5.1.9);
    parallel or degenerate segments are handled with small regularisers, so it is branch-light and
    code-generates."""
    eps = 1e-12
    d1, d2, r = B - A, D - C, A - C
    a, e, f = ca.dot(d1, d1), ca.dot(d2, d2), ca.dot(d2, r)
    c, b = ca.dot(d1, r), ca.dot(d1, d2)
    denom = a * e - b * b
    s = ca.if_else(denom > eps, ca.fmin(ca.fmax((b * f - c * e) / (denom + eps), 0), 1), 0)
    t = (b * s + f) / (e + eps)
    s_lo = ca.fmin(ca.fmax(-c / (a + eps), 0), 1)
    s_hi = ca.fmin(ca.fmax((b - c) / (a + eps), 0), 1)
    s = ca.if_else(t < 0, s_lo, ca.if_else(t > 1, s_hi, s))
    t = ca.fmin(ca.fmax(t, 0), 1)
    # CD degenerate (a sphere): the closest point of AB to C
    s = ca.if_else(e <= eps, s_lo, s)
    t = ca.if_else(e <= eps, 0, t)
    v = (A + s * d1) - (C + t * d2)
    return ca.sqrt(ca.dot(v, v) + 1e-16)


def distances(kin: SymbolicKinematics, cc: CollisionConfig) -> tuple[ca.SX, np.ndarray]:
    """(m,) SX surface distances of the pairs (world frame), and their d_safe."""
    poses = {}
    out = []
    for ca_, cb, _ in cc.pairs:
        pts = []
        for cap in (ca_, cb):
            if cap.frame not in poses:
                poses[cap.frame] = kin.frame(cap.frame)
            fp = poses[cap.frame]
            pts += [fp.p + ca.mtimes(fp.R, ca.DM(cap.a)), fp.p + ca.mtimes(fp.R, ca.DM(cap.b))]
        out.append(segment_distance(*pts) - ca_.radius - cb.radius)
    return ca.vertcat(*out), np.array([p[2] for p in cc.pairs])
