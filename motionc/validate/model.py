"""The MuJoCo models a trajectory is played back on, built from the robot's MJCF with `MjSpec`.

- Every joint the file does not drive (the floating base, legs, waist: the robot's locked joints) is
  removed and its body welded to its parent at the pose it has in the file's locked configuration
  (`locked_q_full`): the base and locked joints are held exactly, a floating-base humanoid cannot
  fall, and the arms move on a fixed base. Actuators, sensors and equality constraints of removed
  joints go with them.
- `[[collision.geoms]]` (also used by collision avoidance) and `[[validation.geoms]]` of the robot
  config add collision capsules/spheres to bodies (for models without collision geometry on the
  arms); a scene file adds world obstacles.
- `sim`: the model for dynamics (its own contact bits, as the robot's author set them).
- `col`: the same with every collision geom of the robot able to touch every other and the
  environment, whatever its contype/conaffinity; MuJoCo's own filters stay (same or parent-child
  bodies, `<exclude>` pairs, plus `[validation] exclude` body pairs). Collision geometry: geoms whose
  contype or conaffinity is non-zero, geoms in `[validation] collision_groups`, the config's geoms and
  the geoms named in `[collision] pairs`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from motionc.errors import MotioncError
from motionc.robot.config import ValidationConfig

ALL_BIT = 1 << 30  # the contact bit every robot collision geom of `col` carries


@dataclass
class Models:
    sim: object  # mujoco.MjModel: locked joints welded, config geoms and scene added
    col: object  # mujoco.MjModel: the same, robot collision geoms mutually colliding
    welded: list[str]  # joints removed (welded at the locked configuration)
    collision_geoms: np.ndarray  # (ngeom,) bool, the robot's collision geometry (col and sim share ids)
    env_body: np.ndarray  # (nbody,) bool: the world and the config's environment bodies
    notes: list[str] = field(default_factory=list)


def _locked_qpos(m, robot, attrs) -> tuple[np.ndarray, list[str]]:
    """MuJoCo qpos of the file's locked configuration: Pinocchio's `locked_q_full` mapped joint by
    joint (quaternions xyzw -> wxyz), or the 1-DOF `locked_joints` and the model's qpos0."""
    import mujoco

    q = m.qpos0.copy()
    notes = []
    q_full = np.asarray(attrs.get("locked_q_full", []), dtype=float)
    if robot is not None and q_full.size == robot.full_model.nq:
        fm = robot.full_model
        for i in range(1, fm.njoints):
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, fm.names[i])
            if j < 0:
                continue
            v = q_full[fm.joints[i].idx_q: fm.joints[i].idx_q + fm.joints[i].nq]
            a, t = m.jnt_qposadr[j], m.jnt_type[j]
            if t == mujoco.mjtJoint.mjJNT_FREE:
                q[a:a + 7] = np.concatenate([v[:3], [v[6]], v[3:6]])
            elif t == mujoco.mjtJoint.mjJNT_BALL:
                q[a:a + 4] = np.concatenate([[v[3]], v[:3]])
            else:
                q[a] = v[0]
    else:
        notes.append("robot config not found: locked joints from the file's 1-DOF values, others at qpos0")
        for jn, val in (attrs.get("locked_joints") or {}).items():
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jn)
            if j >= 0 and m.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                q[m.jnt_qposadr[j]] = val
    return q, notes


def _rel_pose(xpos, xquat, parent: int, child: int) -> tuple[np.ndarray, np.ndarray]:
    """Pose of body `child` in the frame of body `parent` (position, quaternion wxyz)."""
    import mujoco

    qinv = np.zeros(4)
    mujoco.mju_negQuat(qinv, xquat[parent])
    pos = np.zeros(3)
    mujoco.mju_rotVecQuat(pos, xpos[child] - xpos[parent], qinv)
    quat = np.zeros(4)
    mujoco.mju_mulQuat(quat, qinv, xquat[child])
    return pos, quat


def build_models(model_file: Path, active: list[str], robot, attrs, scene=None) -> Models:
    """The validation models of `model_file` driving the joints `active` (the file's joint names)."""
    import mujoco as mj

    m0 = mj.MjModel.from_xml_path(str(model_file))
    qlock, notes = _locked_qpos(m0, robot, attrs)
    d0 = mj.MjData(m0)
    d0.qpos[:] = qlock
    mj.mj_kinematics(m0, d0)
    spec = mj.MjSpec.from_file(str(model_file))
    for k in list(spec.keys):
        spec.delete(k)
    act = set(active)
    welded = []
    for b in spec.bodies:
        if b.name == "world" or not b.joints:
            continue
        drop = [j for j in b.joints if j.name not in act]
        if not drop:
            continue
        if len(drop) != len(b.joints):
            raise MotioncError(f"body '{b.name}' mixes driven and locked joints; validation cannot weld it",
                               model_file)
        bid = mj.mj_name2id(m0, mj.mjtObj.mjOBJ_BODY, b.name)
        pos, quat = _rel_pose(d0.xpos, d0.xquat, int(m0.body_parentid[bid]), bid)
        for j in drop:
            welded.append(j.name)
            spec.delete(j)
        b.alt.type = mj.mjtOrientation.mjORIENTATION_QUAT
        b.pos, b.quat = pos, quat
    gone = set(welded)
    for a in list(spec.actuators):
        if a.trntype == mj.mjtTrn.mjTRN_JOINT and a.target in gone:
            spec.delete(a)
    for s in list(spec.sensors):
        if s.objname in gone:
            spec.delete(s)
    for e in list(spec.equalities):
        if e.name1 in gone or e.name2 in gone:
            spec.delete(e)
    cfg = asdict(robot.config.validation if robot else ValidationConfig())
    col_geoms = list(robot.config.collision.geoms) if robot else []
    extra = _add_config_geoms(spec, col_geoms + list(cfg["geoms"]), robot)
    if scene is not None:
        _add_scene(spec, m0, d0, attrs["root_frame"], scene)
    for b1, b2 in cfg["exclude"]:
        ex = spec.add_exclude()
        ex.bodyname1, ex.bodyname2 = str(b1), str(b2)
    try:
        sim = spec.compile()
        col = spec.compile()
    except Exception as exc:  # MuJoCo raises ValueError with its compiler message
        raise MotioncError(f"cannot build the validation model: {str(exc).strip().splitlines()[0]}",
                           model_file) from None
    env_names = set(cfg["environment_bodies"])
    env_body = np.array([b == 0 or mj.mj_id2name(sim, mj.mjtObj.mjOBJ_BODY, b) in env_names
                         for b in range(sim.nbody)])
    groups = set(int(g) for g in cfg["collision_groups"])
    named = {n for p in (robot.config.collision.pairs if robot else ()) for n in (p.a, p.b)}
    names = [mj.mj_id2name(sim, mj.mjtObj.mjOBJ_GEOM, g) or "" for g in range(sim.ngeom)]
    robot_geom = ~env_body[sim.geom_bodyid]
    is_col = robot_geom & (((sim.geom_contype | sim.geom_conaffinity) != 0)
                           | np.isin(sim.geom_group, list(groups))
                           | np.array([n in extra or n in named for n in names]))
    env_bits = int(np.bitwise_or.reduce((sim.geom_contype | sim.geom_conaffinity)[~robot_geom], initial=0))
    col.geom_contype[:] = np.where(is_col, sim.geom_contype | ALL_BIT | env_bits,
                                   np.where(robot_geom, 0, sim.geom_contype))
    col.geom_conaffinity[:] = np.where(is_col, sim.geom_conaffinity | ALL_BIT | env_bits,
                                       np.where(robot_geom, 0, sim.geom_conaffinity))
    for b in range(col.nbody):  # the broadphase filters bodies by the union of their geoms' bits
        mine = col.geom_bodyid == b
        col.body_contype[b] = int(np.bitwise_or.reduce(col.geom_contype[mine], initial=0))
        col.body_conaffinity[b] = int(np.bitwise_or.reduce(col.geom_conaffinity[mine], initial=0))
    for g in np.flatnonzero(is_col):  # the contact's margin is the check's, not the model's
        col.geom_margin[g] = 0.0
        col.geom_gap[g] = 0.0
    return Models(sim, col, welded, is_col, env_body, notes)


def _add_config_geoms(spec, geoms: list, robot) -> set[str]:
    """`[[collision.geoms]]`, `[[validation.geoms]]`: {name, body, from, to, radius} (capsule) or
    {name, body, centre, radius} (sphere), in the body's frame, m. Added without contact bits
    (collision checking only)."""
    import mujoco as mj

    src = robot.config_file if robot else None
    names = set()
    for i, g in enumerate(geoms):
        try:
            body = spec.body(str(g["body"]))
            r = float(g["radius"])
            name = str(g.get("name", f"validation_geom_{i}"))
        except (KeyError, TypeError, ValueError):
            raise MotioncError(f"[[validation.geoms]] entry {i} needs body and radius (and from/to or centre)",
                               src) from None
        if body is None:
            raise MotioncError(f"[[validation.geoms]] entry {i}: body '{g['body']}' is not in the model", src)
        if not r > 0:
            raise MotioncError(f"[[validation.geoms]] entry {i}: radius must be positive", src)
        geom = body.add_geom()
        geom.name = name
        geom.contype, geom.conaffinity, geom.group = 0, 0, 3
        geom.rgba = [0.9, 0.5, 0.2, 0.35]
        geom.size = [r, 0, 0]
        if "centre" in g:
            geom.type = mj.mjtGeom.mjGEOM_SPHERE
            geom.pos = np.asarray(g["centre"], dtype=float)
        elif "from" in g and "to" in g:
            geom.type = mj.mjtGeom.mjGEOM_CAPSULE
            geom.fromto = np.concatenate([np.asarray(g["from"], float), np.asarray(g["to"], float)])
        else:
            raise MotioncError(f"[[validation.geoms]] entry {i} needs from/to (capsule) or centre (sphere)", src)
        names.add(name)
    return names


def _add_scene(spec, m0, d0, root_frame: str, scene) -> None:
    """The scene's obstacles as world geoms (environment), placed by the root frame's pose in the
    locked configuration; contact bits of the model's world geoms."""
    import mujoco as mj

    root = mj.mj_name2id(m0, mj.mjtObj.mjOBJ_BODY, root_frame)
    p0, R0 = d0.xpos[root].copy(), d0.xmat[root].reshape(3, 3).copy()
    env = [g for g in range(m0.ngeom) if m0.geom_bodyid[g] == 0]
    contype = int(m0.geom_contype[env[0]]) if env else 1
    conaffinity = int(m0.geom_conaffinity[env[0]]) if env else 1
    for o in scene.obstacles:
        a, b = p0 + R0 @ o.a, p0 + R0 @ o.b
        g = spec.worldbody.add_geom()
        g.name = f"scene:{o.name}"
        g.contype, g.conaffinity = contype, conaffinity
        g.rgba = [0.85, 0.45, 0.2, 0.6]
        g.size = [o.radius, 0, 0]
        if np.allclose(a, b):
            g.type = mj.mjtGeom.mjGEOM_SPHERE
            g.pos = a
        else:
            g.type = mj.mjtGeom.mjGEOM_CAPSULE
            g.fromto = np.concatenate([a, b])


def arm_bodies(m, shoulder_body: int) -> np.ndarray:
    """(nbody,) bool: the subtree of the shoulder body (an arm)."""
    inside = np.zeros(m.nbody, dtype=bool)
    inside[shoulder_body] = True
    for b in range(shoulder_body + 1, m.nbody):  # MuJoCo orders bodies depth-first: parents first
        inside[b] = inside[m.body_parentid[b]]
    return inside
