"""The MuJoCo models a trajectory is played back on, built from the robot's MJCF (or its URDF, imported
by MuJoCo: `motionc.robot.mujoco_model`) with `MjSpec`.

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
from motionc.robot.mujoco_model import mujoco_spec

ALL_BIT = 1 << 30  # the contact bit every robot collision geom of `col` carries


@dataclass
class Models:
    sim: object  # mujoco.MjModel: locked joints welded, config geoms and scene added
    col: object  # mujoco.MjModel: the same, robot collision geoms mutually colliding
    welded: list[str]  # joints removed (welded at the locked configuration)
    collision_geoms: np.ndarray  # (ngeom,) bool, the robot's collision geometry (col and sim share ids)
    env_body: np.ndarray  # (nbody,) bool: the world and the config's environment bodies
    notes: list[str] = field(default_factory=list)
    excluded: list[dict] = field(default_factory=list)  # body pairs excluded: {bodies: [a, b], reason}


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

    spec, spec_notes = mujoco_spec(model_file)  # an MJCF as it is, a URDF imported (motionc.robot.mujoco_model)
    m0 = _compile(spec, model_file)
    qlock, notes = _locked_qpos(m0, robot, attrs)
    notes = spec_notes + notes
    d0 = mj.MjData(m0)
    d0.qpos[:] = qlock
    mj.mj_kinematics(m0, d0)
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
    excluded = [{"bodies": [str(b1), str(b2)], "reason": "[validation] exclude"} for b1, b2 in cfg["exclude"]]
    _add_excludes(spec, excluded)
    sim = _compile(spec, model_file)
    tree = [{"bodies": list(p), "reason": "parent and child in the model's tree (MuJoCo's parent filter, "
             "lost where the locked joints are welded to the world)"} for p in _lost_parent_pairs(m0, sim)]
    _add_excludes(spec, tree)
    excluded += tree
    sim = _compile(spec, model_file)
    col = _compile(spec, model_file)
    env_names = set(cfg["environment_bodies"])
    env_body = np.array([b == 0 or mj.mj_id2name(sim, mj.mjtObj.mjOBJ_BODY, b) in env_names
                         for b in range(sim.nbody)])
    groups = set(int(g) for g in cfg["collision_groups"])
    named = {n for p in (robot.config.collision.pairs if robot else ()) for n in (p.a, p.b)}
    names = [mj.mj_id2name(sim, mj.mjtObj.mjOBJ_GEOM, g) or "" for g in range(sim.ngeom)]
    robot_geom = ~env_body[sim.geom_bodyid]
    is_col = robot_geom & (((sim.geom_contype | sim.geom_conaffinity) != 0)
                           | np.isin(sim.geom_group, list(groups))
                           | np.array([n in extra or n in named for n in names], dtype=bool))  # bool also with no geom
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
    urdf = model_file.suffix.lower() == ".urdf"
    if urdf:  # a URDF states no contacts: the replay has none (`col` checks them)
        sim.geom_contype[robot_geom], sim.geom_conaffinity[robot_geom] = 0, 0
        notes.append("URDF model: its collision geometry is checked (self_collision), not simulated in the replay")
    models = Models(sim, col, welded, is_col, env_body, notes, excluded)
    always = always_touching(models, active, float(cfg["penetration_tolerance"]))
    if always:
        stuck = [{"bodies": list(p), "reason": f"in contact in the model's reference pose and in all {n} random "
                  "poses within the joint limits (the model's own geometry)"} for p, n in always]
        _add_excludes(spec, stuck)
        models.excluded += stuck
        sim, col2 = _compile(spec, model_file), _compile(spec, model_file)
        for f in ("geom_contype", "geom_conaffinity", "body_contype", "body_conaffinity", "geom_margin", "geom_gap"):
            getattr(col2, f)[:] = getattr(col, f)
        if urdf:
            sim.geom_contype[robot_geom], sim.geom_conaffinity[robot_geom] = 0, 0
        models.sim, models.col = sim, col2
    return models


def _compile(spec, model_file):
    try:
        return spec.compile()
    except Exception as exc:  # MuJoCo raises ValueError with its compiler message
        raise MotioncError(f"cannot build the validation model: {str(exc).strip().splitlines()[0]}",
                           model_file) from None


def _add_excludes(spec, pairs: list[dict]) -> None:
    for p in pairs:
        ex = spec.add_exclude()
        ex.bodyname1, ex.bodyname2 = p["bodies"]


def _filtered(m, b1: int, b2: int) -> bool:
    """Whether MuJoCo never collides bodies b1, b2 of `m`: same weld, parent and child (weld level,
    not the world), or an `<exclude>`."""
    import mujoco as mj

    w1, w2 = int(m.body_weldid[b1]), int(m.body_weldid[b2])
    if w1 == w2:
        return True
    if not m.opt.disableflags & mj.mjtDisableBit.mjDSBL_FILTERPARENT and w1 and w2 and (
            w1 == m.body_weldid[m.body_parentid[w2]] or w2 == m.body_weldid[m.body_parentid[w1]]):
        return True
    lo, hi = min(b1, b2), max(b1, b2)
    return bool(np.isin((lo << 16) + hi, m.exclude_signature[: m.nexclude]))


def _lost_parent_pairs(m0, m) -> list[tuple[str, str]]:
    """Body pairs (with geoms) MuJoCo's parent-child filter leaves out in the file's model `m0` but not
    in the validation model `m` (welding a body to the world turns its weld id to 0, which the filter
    skips)."""
    import mujoco as mj

    has_geom = np.bincount(m0.geom_bodyid, minlength=m0.nbody) > 0
    name = [mj.mj_id2name(m0, mj.mjtObj.mjOBJ_BODY, b) for b in range(m0.nbody)]
    ids = {n: mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, n) for n in name}
    out = []
    for b1 in np.flatnonzero(has_geom):
        for b2 in np.flatnonzero(has_geom):
            if b2 <= b1 or not b1 or not _filtered(m0, int(b1), int(b2)) or \
                    m0.body_weldid[b1] == m0.body_weldid[b2]:
                continue  # only pairs the file's parent filter removes
            i1, i2 = ids[name[b1]], ids[name[b2]]
            if i1 >= 0 and i2 >= 0 and not _filtered(m, i1, i2):
                out.append((name[b1], name[b2]))
    return out


def always_touching(models: Models, active: list[str], tol: float, n: int = 100,
                    seed: int = 0) -> list[tuple[tuple[str, str], int]]:
    """Robot body pairs of `models.col` that penetrate deeper than `tol` (m) in the reference pose (the
    file's locked configuration, driven joints at qpos0) and in each of `n` random poses of the driven
    joints uniform within their limits (MoveIt's "always in collision"): geometry, not motion."""
    import mujoco as mj

    m = models.col
    d = mj.MjData(m)
    jid = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, j) for j in active]
    jid = [j for j in jid if j >= 0 and m.jnt_type[j] in (mj.mjtJoint.mjJNT_HINGE, mj.mjtJoint.mjJNT_SLIDE)]
    adr = np.array([m.jnt_qposadr[j] for j in jid], dtype=int)
    lo = np.array([m.jnt_range[j][0] if m.jnt_limited[j] else -np.pi for j in jid])
    hi = np.array([m.jnt_range[j][1] if m.jnt_limited[j] else np.pi for j in jid])
    rng = np.random.default_rng(seed)
    common = None
    for k in range(n + 1):
        d.qpos[:] = m.qpos0
        if k:
            d.qpos[adr] = rng.uniform(lo, hi)
        mj.mj_kinematics(m, d)
        mj.mj_collision(m, d)
        touching = set()
        for c in d.contact[: d.ncon]:
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            if c.dist < -tol and not (models.env_body[b1] or models.env_body[b2]):
                touching.add((min(b1, b2), max(b1, b2)))
        common = touching if common is None else common & touching
        if not common:
            return []
    name = [mj.mj_id2name(m, mj.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody)]
    return [((name[a], name[b]), n) for a, b in sorted(common)]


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


def checked_partners(m, collision_geoms: np.ndarray, inside: np.ndarray) -> int:
    """Body pairs MuJoCo's filters (weld, parent, `<exclude>`) leave to be checked between the
    collision geometry on the bodies `inside` (nbody,) bool (an arm) and any other collision geometry."""
    bodies = np.unique(m.geom_bodyid[collision_geoms])
    mine = [b for b in bodies if inside[b]]
    return sum(not _filtered(m, int(a), int(b)) for a in mine for b in bodies if b != a and not (inside[b] and b < a))
