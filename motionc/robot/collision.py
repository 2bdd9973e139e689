"""Self-collision avoidance: capsules on the robot's links, symbolic distances for the HQP.

Collision bodies are the MJCF's capsule and sphere geoms (one source of truth), attached to their
bodies (Pinocchio frames of the same name), or for a model without them capsules the config adds
with `[[collision.geoms]]` ({name, body, from, to, radius} or {name, body, centre, radius}, body
frame, m; validation adds the same ones to its MuJoCo model); `[collision]` of the robot config lists the pairs to keep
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

from motionc.errors import MotioncError
from motionc.robot import Robot
from motionc.robot.kinematics import SymbolicKinematics
from motionc.robot.scene import Scene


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
    max_rows: int = 2  # per arm, an iteration carries only the rows within influence: up to 2 (or 4), else all


def load_collision(robot: Robot, scene: Scene | None = None, self_pairs: bool = True) -> CollisionConfig | None:
    """The robot config's collision pairs (unless not `self_pairs`), plus, with a scene, every listed
    robot geom against every obstacle (fixed in the root frame). None when there is nothing to keep
    apart."""
    cfg = robot.config.collision
    if not cfg.pairs and scene is None:
        return None
    if robot.model_file.suffix.lower() != ".xml":
        raise MotioncError("collision bodies come from MJCF geoms: this robot's model is not MJCF", robot.config_file)
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(robot.model_file))
    caps: dict[str, Capsule] = {}
    extra = {e["name"]: e for e in cfg.geoms}

    def capsule(name: str, source=robot.config_file) -> Capsule:
        if name in caps:
            return caps[name]
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        if g < 0 and name in extra:  # [[collision.geoms]] of the config: for models without collision geoms
            e = extra[name]
            a = np.asarray(e.get("from", e.get("centre")), dtype=float)
            caps[name] = Capsule(name, str(e["body"]), a, np.asarray(e.get("to", a), dtype=float), float(e["radius"]))
            if not robot.model.existFrame(caps[name].frame):
                raise MotioncError(f"[[collision.geoms]] '{name}': body '{e['body']}' is no frame of the model",
                                   robot.config_file)
            return caps[name]
        if g < 0:
            raise MotioncError(f"collision geom '{name}' is not in the model {robot.model_file.name}", source)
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

    pairs = [(capsule(p.a), capsule(p.b), p.d_safe if p.d_safe is not None else cfg.d_safe) for p in cfg.pairs]
    if scene is not None:
        if scene.links is not None:
            links = [capsule(n, scene.path) for n in scene.links]
        else:
            moving = [c.name for p in pairs for c in p[:2]
                      if robot.model.frames[robot.model.getFrameId(c.frame)].parentJoint > 0]
            links = [capsule(n) for n in dict.fromkeys(moving)]
        if not self_pairs:
            pairs = []
        if not links:
            raise MotioncError("the scene names no robot geoms ('links') and the robot config has no collision "
                               "pairs to take them from", scene.path)
        if scene.d_safe >= cfg.d_influence:
            raise MotioncError(f"'d_safe' ({scene.d_safe:g} m) must be below the robot's collision.d_influence "
                               f"({cfg.d_influence:g} m)", scene.path)
        fixed, boxes = [], []  # geoms fixed to the root frame (bodies of no arm joint)
        for g in range(m.ngeom):
            body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}"
            if not (body and robot.model.existFrame(body)
                    and robot.model.frames[robot.model.getFrameId(body)].parentJoint == 0):
                continue
            if m.geom_type[g] in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_SPHERE) and name[0] != "#":
                fixed.append(capsule(name))
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                R = np.zeros(9)
                mujoco.mju_quat2Mat(R, m.geom_quat[g])
                boxes.append((name, body, m.geom_pos[g].copy(), R.reshape(3, 3), m.geom_size[g][:3].copy()))
        for i, o in enumerate(scene.obstacles):
            obstacle = Capsule(f"scene:{o.name}", robot.root_frame, o.a, o.b, o.radius)
            _check_obstacle(robot, obstacle, fixed, boxes, f"'obstacle[{i}]' ({o.name})", scene.path)
            pairs += [(c, obstacle, scene.d_safe) for c in links]
    return CollisionConfig(pairs, cfg.d_influence, cfg.xi, cfg.max_rows)


def _check_obstacle(robot: Robot, obstacle: Capsule, fixed: list[Capsule], boxes: list, where: str,
                    source) -> None:
    """Refuse an obstacle no motion can keep clear of: one that overlaps a geom fixed to the root (the
    base, the torso of a robot with a locked waist: capsules, spheres, boxes) or holds a shoulder."""
    import pinocchio as pin

    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_calibration)
    root = data.oMf[robot.model.getFrameId(robot.root_frame)]

    def in_root(frame: str, x: np.ndarray) -> ca.DM:
        return ca.DM(root.actInv(data.oMf[robot.model.getFrameId(frame)].act(np.asarray(x, dtype=float))))

    A, B = ca.DM(obstacle.a), ca.DM(obstacle.b)
    la = float(np.sum((obstacle.b - obstacle.a) ** 2))
    for c in fixed:
        P, Q = closest_points(A, B, in_root(c.frame, c.a), in_root(c.frame, c.b), la, float(np.sum((c.b - c.a) ** 2)))
        gap = float(ca.norm_2(P - Q)) - obstacle.radius - c.radius
        if gap < 0:
            raise MotioncError(f"{where} overlaps the robot's fixed geom '{c.name}' by "
                               f"{-gap * 1000:.0f} mm: no motion keeps clear of it", source)
    pts = np.linspace(obstacle.a, obstacle.b, 201)  # along the obstacle's axis (a sphere: one point)
    for name, frame, pos, R, half in boxes:  # point-box distance in the box's frame, exact per point
        M = root.inverse() * data.oMf[robot.model.getFrameId(frame)]
        local = (pts - (M.rotation @ pos + M.translation)) @ (M.rotation @ R)
        gap = float(np.linalg.norm(np.maximum(np.abs(local) - half, 0.0), axis=1).min()) - obstacle.radius
        if gap < 0:
            raise MotioncError(f"{where} overlaps the robot's fixed geom '{name}' by "
                               f"{-gap * 1000:.0f} mm: no motion keeps clear of it", source)
    for side in robot.arms:
        s = in_root(robot.arms[side].shoulder_frame, np.zeros(3))
        P, Q = closest_points(A, B, s, s, la, 0.0)
        if float(ca.norm_2(P - Q)) < obstacle.radius:
            raise MotioncError(f"{where} holds the robot's {side} shoulder: no motion keeps "
                               "clear of it", source)


def segment_distance(A, B, C, D) -> ca.SX:
    """Distance between segments AB and CD (SX, 3-vectors); see `closest_points`."""
    P, Q = closest_points(A, B, C, D)
    v = P - Q
    return ca.sqrt(ca.dot(v, v) + 1e-16)


def _clamp01(x):
    return ca.if_else(x < 0, 0, ca.if_else(x > 1, 1, x))


def closest_points(A, B, C, D, len2_ab: float | None = None, len2_cd: float | None = None) -> tuple[ca.SX, ca.SX]:
    """Closest points of segments AB and CD (SX, 3-vectors), clamped (Ericson 5.1.9); parallel or
    degenerate segments are handled with small regularisers, so it is branch-light and
    code-generates. `len2_ab`, `len2_cd`: the segments' squared lengths (m^2) when known (rigid
    capsules): constants then, and a zero length (a sphere) is a case decided here, not in the code."""
    eps = 1e-12
    d1, d2, r = B - A, D - C, A - C
    a = ca.dot(d1, d1) if len2_ab is None else len2_ab
    e = ca.dot(d2, d2) if len2_cd is None else len2_cd
    f, c = ca.dot(d2, r), ca.dot(d1, r)
    if len2_ab is not None and len2_cd is not None and (a <= eps or e <= eps):
        if a <= eps and e <= eps:  # two spheres
            return A, C
        if e <= eps:  # CD is a point: the closest point of AB to C
            return A + _clamp01(-c * (1 / a)) * d1, C
        return A, C + _clamp01(f * (1 / e)) * d2  # AB is a point
    b = ca.dot(d1, d2)
    inv_a, inv_e = 1 / (a + eps), 1 / (e + eps)
    denom = a * e - b * b
    s = ca.if_else(denom > eps, _clamp01((b * f - c * e) / (denom + eps)), 0)
    t = (b * s + f) * inv_e
    s_lo = _clamp01(-c * inv_a)
    s_hi = _clamp01((b - c) * inv_a)
    s = ca.if_else(t < 0, s_lo, ca.if_else(t > 1, s_hi, s))
    t = _clamp01(t)
    if len2_cd is None:  # CD degenerate (a sphere): the closest point of AB to C
        s = ca.if_else(e <= eps, s_lo, s)
        t = ca.if_else(e <= eps, 0, t)
    return A + s * d1, C + t * d2


def distances(kin: SymbolicKinematics, cc: CollisionConfig) -> tuple[ca.SX, np.ndarray]:
    """(P,) SX surface distances of the pairs (m), and their d_safe."""
    d, _, _ = distance_rows(kin, cc)
    return d, np.array([p[2] for p in cc.pairs])


def distance_rows(kin: SymbolicKinematics, cc: CollisionConfig) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Per pair: the surface distance d (P,) in m, its gradient with respect to the joints (P, nv),
    and a cheap lower bound of d (P,) from the capsules' bounding spheres.

    The gradient is n^T (J_pa - J_pb), n the unit vector between the closest points p_a, p_b and J
    their point Jacobians: the envelope theorem (the closest points' own motion along the segments
    does not change d to first order), a fraction of the cost of differentiating the clamped
    closest-point computation."""
    poses, ends = {}, {}

    def world(cap: Capsule):
        """World segment ends and centre of a capsule (computed once per capsule)."""
        if cap.name not in ends:
            if cap.frame not in poses:
                poses[cap.frame] = kin.frame(cap.frame)
            fp = poses[cap.frame]
            ends[cap.name] = [fp.p + ca.mtimes(fp.R, ca.DM(x)) for x in (cap.a, cap.b, 0.5 * (cap.a + cap.b))]
        return ends[cap.name]

    def along(cap: Capsule, p, n):
        """n^T J_p for the point p moving with the capsule's frame: n^T Jv + (r x n)^T Jw, r = p - origin."""
        fp = poses[cap.frame]
        return ca.mtimes(n.T, fp.J[0:3, :]) + ca.mtimes(ca.cross(p - fp.p, n).T, fp.J[3:6, :])

    d, rows, bound = [], [], []
    for ca_, cb, _ in cc.pairs:
        (A, B, c1), (C, D, c2) = world(ca_), world(cb)
        P, Q = closest_points(A, B, C, D, *(float(np.sum((x.b - x.a) ** 2)) for x in (ca_, cb)))
        v = P - Q
        dist = ca.sqrt(ca.dot(v, v) + 1e-16)
        n = v * (1 / dist)
        d.append(dist - ca_.radius - cb.radius)
        rows.append(along(ca_, P, n) - along(cb, Q, n))
        c = c1 - c2
        reach = sum(0.5 * float(np.linalg.norm(x.b - x.a)) + x.radius for x in (ca_, cb))
        bound.append(ca.sqrt(ca.dot(c, c)) - reach)
    return ca.vertcat(*d), ca.vertcat(*rows), ca.vertcat(*bound)


CLEARANCE_CHUNK = 256  # configurations per call of the mapped clearance Function


def clearance_function(robot: Robot, cc: CollisionConfig):
    """`clearance(Q (M, n)) -> (M,)` in m: per configuration, the smallest margin d - d_safe over the
    pairs of `cc` (negative: closer than a pair's minimum distance). Numeric, for checking
    candidate configurations (the global IK) with the same capsules the HQP's rows keep apart."""
    kin = SymbolicKinematics(robot.model)
    d, _, _ = distance_rows(kin, cc)
    ds = ca.DM([p[2] for p in cc.pairs])
    f = ca.Function("clearance", [kin.q], [ca.mmin(d - ds)]).map(CLEARANCE_CHUNK)

    def clearance(Q: np.ndarray) -> np.ndarray:
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        M = Q.shape[0]
        pad = -M % CLEARANCE_CHUNK  # fixed-size chunks: one mapped Function, however many configurations
        X = np.concatenate([Q, np.repeat(Q[-1:], pad, axis=0)]) if M else Q
        out = [np.asarray(f(X[i:i + CLEARANCE_CHUNK].T)).reshape(-1) for i in range(0, len(X), CLEARANCE_CHUNK)]
        return np.concatenate(out)[:M] if out else np.zeros(0)

    return clearance
