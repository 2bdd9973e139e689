"""Self-collision pairs for `motionc robot init`, from the model's own collision geometry (MJCF).

Rules (docs/robots.md), from the model's tree and geometry only:
- collision bodies: every capsule and sphere geom (a cylinder counts as the capsule around it),
  whatever its contype/conaffinity or group (menagerie models often switch contacts off);
- a geom belongs to an arm when an arm joint moves its body; its place on the arm is the last arm
  joint above it. "Distal" geoms hang at or below the elbow joint (forearm, wrist, hand);
- fixed geoms: bodies no arm joint moves (pelvis, torso, legs, head: all locked);
- pairs: each arm's distal geoms against every fixed geom and against the other arm's distal
  geoms; a pair closer than `CLEAR_AT_CALIBRATION` in the calibration pose is left out (it touches
  where the arms hang, e.g. a hand at the thigh; the notes say how many);
- the geoms are written as `[[collision.geoms]]` (body frame), so that unnamed model geoms can be
  paired, and validation checks the same capsules.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CLEAR_AT_CALIBRATION = 0.02  # m: pairs closer than this with the arms hanging are left out
MIN_RADIUS = 1e-3  # m: smaller geoms (sites, markers) are no collision bodies


@dataclass(frozen=True)
class Geom:
    name: str
    body: str
    a: np.ndarray  # (3,) segment end in the body frame, m (a sphere: a == b)
    b: np.ndarray
    radius: float
    side: str | None  # arm side, or None for a fixed geom
    distal: bool  # at or below the elbow joint


@dataclass
class PairChoice:
    geoms: list[Geom] = field(default_factory=list)  # the geoms the pairs use
    pairs: list[tuple[str, str]] = field(default_factory=list)
    left_out: int = 0  # pairs too close in the calibration pose
    arm_geoms: dict = field(default_factory=dict)  # side -> number of distal geoms found


def _segment_distance(p1, q1, p2, q2) -> float:
    """Distance between segments p1q1 and p2q2 (numpy, m), by dense sampling of one and exact
    projection on the other (exact enough for a 2 cm screen)."""
    d2 = q2 - p2
    L2 = float(d2 @ d2)
    s = np.linspace(0.0, 1.0, 33)[:, None]
    P = p1 + s * (q1 - p1)
    t = np.clip(((P - p2) @ d2) / L2, 0.0, 1.0)[:, None] if L2 > 1e-12 else np.zeros((len(P), 1))
    return float(np.linalg.norm(P - (p2 + t * d2), axis=1).min())


def choose_pairs(model_file, arms: dict, q: dict[str, float]) -> PairChoice:
    """`arms`: side -> (joint names in chain order, elbow index); `q`: joint name -> value (rad) of
    the calibration pose (other joints at the model's reference). MJCF only."""
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(model_file))
    d = mujoco.MjData(m)
    d.qpos[:] = m.key_qpos[0] if m.nkey else m.qpos0
    jid = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j): j for j in range(m.njnt)}
    for name, v in q.items():
        if name in jid and m.jnt_type[jid[name]] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            d.qpos[m.jnt_qposadr[jid[name]]] = v
    mujoco.mj_kinematics(m, d)
    place = {jid[n]: (s, i, i >= e) for s, (names, e) in arms.items() for i, n in enumerate(names) if n in jid}

    def owner(body: int):  # (side, distal) of the last arm joint above the body, or None
        while body > 0:
            for j in range(m.body_jntadr[body], m.body_jntadr[body] + m.body_jntnum[body]):
                if j in place:
                    return place[j][0], place[j][2]
            body = int(m.body_parentid[body])
        return None

    kinds = {int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)}
    geoms, world = [], []
    for g in range(m.ngeom):
        if int(m.geom_type[g]) not in kinds or m.geom_bodyid[g] == 0 or m.geom_size[g][0] < MIN_RADIUS:
            continue
        body = int(m.geom_bodyid[g])
        own = owner(body)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.geom_quat[g])
        h = 0.0 if int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_SPHERE) else float(m.geom_size[g][1])
        axis = R.reshape(3, 3)[:, 2]
        bname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)
        gm = Geom(f"init_{bname}_{g}", bname, m.geom_pos[g] - h * axis, m.geom_pos[g] + h * axis,
                  float(m.geom_size[g][0]), own[0] if own else None, bool(own and own[1]))
        geoms.append(gm)
        Rb, pb = d.xmat[body].reshape(3, 3), d.xpos[body]
        world.append((pb + Rb @ gm.a, pb + Rb @ gm.b))
    out = PairChoice(arm_geoms={s: sum(g.side == s and g.distal for g in geoms) for s in arms})
    used: dict[str, Geom] = {}
    sides = list(arms)
    for i, gi in enumerate(geoms):
        if not (gi.side and gi.distal):
            continue
        for k, gk in enumerate(geoms):
            other_arm = gk.side is not None and gk.side != gi.side and gk.distal and sides.index(gk.side) > \
                sides.index(gi.side)
            if not (gk.side is None or other_arm):
                continue
            gap = _segment_distance(*world[i], *world[k]) - gi.radius - gk.radius
            if gap < CLEAR_AT_CALIBRATION:
                out.left_out += 1
                continue
            out.pairs.append((gi.name, gk.name))
            used[gi.name], used[gk.name] = gi, gk
    out.geoms = list(used.values())
    return out
