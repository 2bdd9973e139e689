"""`motionc robot init MODEL -o FOLDER`: write a `robot.toml` for an MJCF or URDF humanoid.

Every choice comes from the model's topology and geometry; names only break ties (the arm chains,
the root frame's check and the elbow: `robot/arm_chains.py`):
- arms: the two mirrored serial chains of 1-DOF revolute joints that branch from one body (the
  torso) and end at a tip (a joint with no revolute child, or where a hand's fingers branch). Of the
  candidate pairs (legs are mirrored chains too), the one whose chains start above the root frame
  and whose names read like arms wins. Left is the chain at +y of the root frame.
- elbow: the chain joint that changes the shoulder-to-wrist distance most (sampled inside the
  limits); shoulder frame: the body of the chain's first joint; wrist frame: the body of its last.
- root frame: a body named like a pelvis, else the body of the root joint (the base link).
- locked: every other joint, at the model's first keyframe (MJCF), else its reference value
  (MuJoCo `qpos0`: a free joint at its body's standing height), else Pinocchio's neutral value;
  clipped into the joint's limits.
- limits: position limits from the model; velocity (URDF `velocity`) and effort (URDF `effort`,
  MJCF `actuatorfrcrange` or an actuator's `forcerange` x gear) where the model has them, else
  `DEFAULT_VELOCITY`; acceleration and jerk are always `DEFAULT_ACCELERATION` / `DEFAULT_JERK`.
- `[solver] velocity_scale`: where an arm joint is slower than `REFERENCE_VELOCITY` / 2, the IK's
  velocity bounds are its limits times ceil(REFERENCE_VELOCITY / the slowest limit): bounded by the
  real limits at the clip's own timing, such an arm lags the operator and misses targets it can
  reach (Talos, 1.76 rad/s wrists), while the smoothing's time-scale policy slows the trajectory
  until the limits hold anyway.
- calibration: arms hanging, palms to the thighs, by optimisation inside the limits (IPOPT via
  CasADi): upper arm straight down, forearm `CAL_ELBOW_BEND` forward of down (so the elbow flexes
  forward, as it does with the palm facing the thigh), wrist joints as near their zero as allowed
  (the hand continuing the forearm).
- priority levels: the paper's [wrist pose] > [elbow], unless a wrist joint's range is under
  `SHORT_WRIST_RANGE`: then [wrist position] > [wrist orientation, elbow] (a short-ranged wrist
  cannot follow the operator's hand orientation, and the position should not pay for that; the
  elbow shares the orientation's level, because a strict orientation level spends the arm's whole
  redundancy on orientations the wrist cannot reach and settles at the joint limits: docs/benchmarks.md,
  issue 18, the strict stack's lower levels).
- `[retarget] project_orientation = true`: where the paper's pose level leaves a wrist short of a
  position some configuration reaches, because of an orientation none reaches there, the orientation
  target is projected onto the one reached with the position first (`solver/reach_orientation.py`).
- `[retarget] wrist_first = false`: the collision-aware reachability pass repairs lagging wrists with
  avoidance on too, and easing the elbow targets towards the wrist-only QP's cost the HQP its elbow
  (docs/benchmarks.md, third session: RB-Y1, tiny_humanoid and Ruina, elbow lower on every clip).
Where the model cannot decide, a MotioncError says in one line what to add.
Over 400 lines for one reason: the rules above read best beside each other (model facts, the
choices, the calibration, the file), and each piece is small.
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from motionc.errors import MotioncError
from motionc.layout import SIDES
from motionc.robot.arm_chains import _body_frame, _elbow_index, _root_frame, check_root_axes, find_arms
from motionc.robot.arm_chains import words as words  # re-exported: the name rules live there
from motionc.robot.config import MIN_ARM_JOINTS as NEEDED_ARM_JOINTS
from motionc.robot.model import _load_model, commandable_range

DEFAULT_VELOCITY = 10.0  # rad/s, where the model has no velocity limit (MJCF never has one)
DEFAULT_ACCELERATION = 100.0  # rad/s^2
DEFAULT_JERK = 5000.0  # rad/s^3
CAL_ELBOW_BEND = math.radians(10.0)  # forearm forward of straight down in the calibration pose
SHORT_WRIST_RANGE = 1.2  # rad (upper - lower) of a joint after the elbow: below it, position first
REFERENCE_VELOCITY = 10.0  # rad/s: arms this fast follow the shared clips at their own timing (H1-2: 9-31)
POSITION_FIRST = [["wrist_position"], ["wrist_orientation", "elbow_position"]]

@dataclass
class ArmChoice:
    joints: list[str]
    shoulder_frame: str
    elbow_frame: str
    wrist_frame: str
    elbow_index: int


@dataclass
class Onboarding:
    """What `robot init` chose for a model (written as robot.toml by `render_toml`)."""

    model_file: Path
    name: str
    root_frame: str
    arms: dict[str, ArmChoice]
    locked: dict[str, list[float]]  # joint -> value(s), Pinocchio order (free joint: x y z qx qy qz qw)
    limits: dict[str, dict[str, float]]  # arm joint -> velocity, acceleration, jerk (, effort)
    limit_sources: dict[str, str]  # arm joint -> where its velocity/effort came from
    position_limits: dict[str, tuple[float, float]]
    calibration: dict[str, float] = field(default_factory=dict)
    calibration_residual: dict[str, float] = field(default_factory=dict)  # side -> rad
    levels: list[list[str]] | None = None  # [solver] levels, None: the paper's default
    levels_reason: str = ""
    velocity_scale: int = 1  # [solver] velocity_scale: the IK's velocity bounds, limits x this
    notes: list[str] = field(default_factory=list)
    collision: object = None  # robot.collision_pairs.PairChoice (MJCF), None: no self-collision pairs


# ---------------------------------------------------------------------------------- model facts
def _mujoco_facts(model_file: Path) -> tuple[dict, dict]:
    """MJCF only: joint -> reference q (first keyframe, else qpos0; MuJoCo order) and joint -> effort (N m)."""
    import mujoco

    try:
        m = mujoco.MjModel.from_xml_path(str(model_file))
    except Exception as exc:  # MuJoCo raises ValueError with its own message
        raise MotioncError(f"MuJoCo cannot load the model: {str(exc).strip().splitlines()[0]}", model_file) from None
    qref = np.array(m.key_qpos[0] if m.nkey else m.qpos0)
    ref, effort = {}, {}
    for j in range(m.njnt):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        if not name:
            continue
        nq = {0: 7, 1: 4}.get(int(m.jnt_type[j]), 1)
        adr = int(m.jnt_qposadr[j])
        ref[name] = qref[adr:adr + nq].copy()
        if m.jnt_actfrclimited[j]:
            effort[name] = float(np.max(np.abs(m.jnt_actfrcrange[j])))
    for a in range(m.nu):
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or not m.actuator_forcelimited[a]:
            continue
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.actuator_trnid[a, 0]))
        if name and name not in effort:
            effort[name] = float(np.max(np.abs(m.actuator_forcerange[a])) * abs(m.actuator_gear[a, 0]))
    return ref, effort


def _reference_q(full: pin.Model, model_file: Path) -> tuple[np.ndarray, dict, dict]:
    """Full-model configuration to lock joints at, the efforts found, the joints clipped into their
    limits (name -> value)."""
    q = pin.neutral(full)
    clipped: dict[str, float] = {}
    effort: dict[str, float] = {}
    if model_file.suffix.lower() == ".xml":
        ref, effort = _mujoco_facts(model_file)
        for i in range(1, full.njoints):
            jm, name = full.joints[i], full.names[i]
            if name not in ref:
                continue
            v = ref[name]
            if jm.nq == 7 and v.size == 7:
                v = np.r_[v[:3], v[4:7], v[3]]  # MuJoCo wxyz -> Pinocchio xyzw
            elif jm.nq == 4 and v.size == 4:
                v = np.r_[v[1:4], v[0]]
            if v.size == jm.nq:
                q[jm.idx_q:jm.idx_q + jm.nq] = v
    else:  # URDF: a free root joint (if any) stands on its lowest body
        for i in range(1, full.njoints):
            if full.joints[i].shortname() == "JointModelFreeFlyer" and full.parents[i] == 0:
                data = full.createData()
                pin.framesForwardKinematics(full, data, q)
                zmin = min(data.oMf[f].translation[2] for f in range(full.nframes))
                q[full.joints[i].idx_q + 2] = -zmin
    lo, hi = full.lowerPositionLimit, full.upperPositionLimit
    for i in range(1, full.njoints):
        jm = full.joints[i]
        if jm.nq != 1:
            continue
        k = jm.idx_q
        if np.isfinite(lo[k]) and np.isfinite(hi[k]) and not lo[k] <= q[k] <= hi[k]:
            q[k] = min(max(q[k], lo[k]), hi[k])
            clipped[full.names[i]] = float(q[k])
    return q, effort, clipped


# ---------------------------------------------------------------------------------- the choice
def onboard(model_file: str | Path) -> Onboarding:
    """Everything robot.toml needs for `model_file`, except the calibration (see `calibrate`)."""
    model_file = Path(model_file).resolve()
    full = _load_model(model_file)
    q_ref, effort, clipped = _reference_q(full, model_file)
    notes: list[str] = []
    root = _root_frame(full, model_file)
    chains = find_arms(full, q_ref, root, model_file)
    root, chains, root_notes = check_root_axes(full, q_ref, root, chains, model_file)
    if len(chains["left"]) < NEEDED_ARM_JOINTS:
        ch = chains["left"]
        raise MotioncError(f"the arms found ('{full.names[ch[0]]}' .. '{full.names[ch[-1]]}') have {len(ch)} revolute "
                           f"joints: motionc needs at least {NEEDED_ARM_JOINTS} per arm (6 for the wrist pose, 1 for "
                           "the elbow); out of scope (docs/robots.md)", model_file)
    notes += root_notes
    arms, limits, sources, plim = {}, {}, {}, {}
    lo, hi = full.lowerPositionLimit, full.upperPositionLimit
    for s in SIDES:
        ch = chains[s]
        e = _elbow_index(full, ch, q_ref)
        arms[s] = ArmChoice([full.names[j] for j in ch], _body_frame(full, ch[0]), _body_frame(full, ch[e]),
                            _body_frame(full, ch[-1]), e)
        for j in ch:
            name, k, kv = full.names[j], full.joints[j].idx_q, full.joints[j].idx_v
            if not (np.isfinite(lo[k]) and np.isfinite(hi[k]) and lo[k] < hi[k]):
                raise MotioncError(f"arm joint '{name}' has no position limits in the model; add them "
                                   "(MJCF range=, URDF <limit lower upper>)", model_file)
            plim[name] = (float(lo[k]), float(hi[k]))
            v = float(full.velocityLimit[kv])
            f = effort.get(name, float(full.effortLimit[kv]))
            has_v = np.isfinite(v) and v > 0
            limits[name] = {"velocity": v if has_v else DEFAULT_VELOCITY, "acceleration": DEFAULT_ACCELERATION,
                            "jerk": DEFAULT_JERK}
            if np.isfinite(f) and f > 0:
                limits[name]["effort"] = f
            sources[name] = ("velocity from the model" if has_v else "default velocity") + \
                (", effort from the model" if "effort" in limits[name] else ", no effort limit in the model")
    names = list(plim)
    plo, phi = (np.array([plim[j][k] for j in names]) for k in (0, 1))
    nlo, nhi = commandable_range(model_file, names, plo, phi)
    narrowed = [j for i, j in enumerate(names) if (nlo[i], nhi[i]) != (plo[i], phi[i])]
    plim.update({j: (float(nlo[i]), float(nhi[i])) for i, j in enumerate(names)})
    if narrowed:
        notes.append("position limits narrowed to the position servos' ctrlrange (what they can be commanded "
                     "to): " + ", ".join(narrowed))
    active = {n for s in SIDES for n in arms[s].joints}
    notes += [f"locked joint '{j}': its reference value is outside its limits; locked at {v:.4g}"
              for j, v in clipped.items() if j not in active]  # an arm joint's value is the calibration's
    locked = {}
    for i in range(1, full.njoints):
        jm = full.joints[i]
        if full.names[i] not in active and jm.nq > 0:
            locked[full.names[i]] = [float(x) for x in q_ref[jm.idx_q:jm.idx_q + jm.nq]]
    name = re.sub(r"[^A-Za-z0-9_]+", "_", model_file.stem).strip("_") or "robot"
    ob = Onboarding(model_file, name, root, arms, locked, limits, sources, plim, notes=notes)
    slowest = min((lim["velocity"], j) for j, lim in limits.items())
    if REFERENCE_VELOCITY / slowest[0] >= 2.0:
        ob.velocity_scale = math.ceil(REFERENCE_VELOCITY / slowest[0])
        ob.notes.append(f"'{slowest[1]}' moves at most {slowest[0]:g} rad/s: the IK solves the clip as if played "
                        f"{ob.velocity_scale}x slower ([solver] velocity_scale; the smoothing's time-scale policy "
                        "then slows the trajectory until the limits hold)")
    wrist = [(plim[j][1] - plim[j][0], j) for s in SIDES for j in arms[s].joints[arms[s].elbow_index + 1:]]
    if wrist and min(wrist)[0] < SHORT_WRIST_RANGE:
        ob.levels = POSITION_FIRST
        ob.levels_reason = f"'{min(wrist)[1]}' ranges over only {min(wrist)[0]:.2f} rad"
    return ob


def calibrate(ob: Onboarding, robot) -> None:
    """Fill `ob.calibration`: arms hanging, palms to the thighs (module docstring), per arm, by IPOPT
    inside the joint limits from a few starts; the residual (rad) of the direction terms is kept."""
    import casadi as ca

    from motionc.robot.kinematics import SymbolicKinematics, _joint_kind

    k = SymbolicKinematics(robot.model)
    root = k.frame(robot.root_frame)
    lo, hi = robot.limits.lower, robot.limits.upper
    zero = np.clip(0.0, lo, hi)
    down = ca.DM([0.0, 0.0, -1.0])
    fwd = ca.DM([math.sin(CAL_ELBOW_BEND), 0.0, -math.cos(CAL_ELBOW_BEND)])
    q_cal = zero.copy()
    rng = np.random.default_rng(0)
    for s in SIDES:
        arm = ob.arms[s]
        idx = robot.arm_indices(s)
        ps, pe, pw = (ca.mtimes(root.R.T, k.frame(f).p - root.p)
                      for f in (arm.shoulder_frame, arm.elbow_frame, arm.wrist_frame))
        ue = (pe - ps) / ca.norm_2(pe - ps)
        fw = (pw - pe) / ca.norm_2(pw - pe)
        jm = robot.model.joints[robot.model.getJointId(arm.joints[arm.elbow_index])]
        axis = ca.mtimes(ca.mtimes(root.R.T, k.frame(arm.elbow_frame).R), ca.DM(_joint_kind(jm)[1]))
        rng_w = (hi - lo)[idx]
        # wrist joints nearest zero (the hand continues the forearm), shoulder joints near zero, elbow free
        order = np.arange(len(idx))
        w = np.where(order > arm.elbow_index, 3.0, np.where(order < arm.elbow_index, 0.3, 0.0))
        qa = k.q[idx.tolist()]
        # the upper arm may splay a little where the shoulder's axes do not meet (link offsets)
        direction = 0.3 * ca.sumsqr(ue - down) + ca.sumsqr(fw - fwd) + (1.0 - axis[1] ** 2)
        reg = ca.sumsqr(ca.DM(np.sqrt(w) / rng_w) * (qa - ca.DM(zero[idx])))
        x = ca.SX.sym("x", len(idx))
        qfull = ca.vertcat(*[x[list(idx).index(i)] if i in idx else zero[i] for i in range(robot.nq)])
        f = ca.substitute(direction + reg, k.q, qfull)
        solver = ca.nlpsol("cal", "ipopt", {"x": x, "f": f},
                           {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.max_iter": 300})
        dirf = ca.Function("d", [x], [ca.substitute(direction, k.q, qfull)])
        starts = [zero[idx]] + [rng.uniform(lo[idx], hi[idx]) for _ in range(5)]
        best = None
        for x0 in starts:
            r = solver(x0=x0, lbx=lo[idx], ubx=hi[idx])
            xv = np.clip(np.asarray(r["x"]).ravel(), lo[idx], hi[idx])
            cost = float(r["f"])
            if best is None or cost < best[0] - 1e-9:
                best = (cost, xv)
        q_cal[idx] = best[1]
        ob.calibration_residual[s] = float(math.sqrt(max(float(dirf(best[1])), 0.0)))
        if ob.calibration_residual[s] > 0.35:
            ob.notes.append(f"{s} arm: the joint limits keep it {ob.calibration_residual[s]:.2f} rad from hanging "
                            "straight down; check [calibration]")
    ob.calibration = {n: float(q_cal[i]) for i, n in enumerate(robot.joint_names)}


# ---------------------------------------------------------------------------------- the file
def _fmt(x: float) -> str:
    return repr(round(float(x), 6))


def render_toml(ob: Onboarding, folder: Path) -> str:
    """robot.toml for the choice (model path relative to `folder`)."""
    folder = folder.resolve()
    model = str(ob.model_file)  # relative when the two share more than the file system's root
    if Path(os.path.commonpath([ob.model_file, folder])).parent != Path(folder.anchor):
        model = os.path.relpath(ob.model_file, folder)
    L = [f"# Written by `motionc robot init` from {ob.model_file.name}; docs/robots.md explains each choice.",
         f"name = {json.dumps(ob.name)}", f"model = {json.dumps(model)}",
         f"root_frame = {json.dumps(ob.root_frame)}", "control_rate = 500.0", "",
         "[locked]   # every joint that is not an arm joint (free joints: x y z qx qy qz qw)"]
    for j, v in ob.locked.items():
        L.append(f"{json.dumps(j)} = " + (_fmt(v[0]) if len(v) == 1 else "[" + ", ".join(map(_fmt, v)) + "]"))
    for s in SIDES:
        a = ob.arms[s]
        L += ["", f"[arms.{s}]", "joints = [" + ", ".join(json.dumps(j) for j in a.joints) + "]",
              f"shoulder_frame = {json.dumps(a.shoulder_frame)}", f"elbow_frame = {json.dumps(a.elbow_frame)}",
              f"wrist_frame = {json.dumps(a.wrist_frame)}"]
    L += ["", "[calibration]   # arms hanging, palms to the thighs (optimised inside the limits), rad"]
    L += [f"{json.dumps(j)} = {_fmt(v)}" for j, v in ob.calibration.items()]
    L += ["", "[retarget]   # docs/robots.md", "project_orientation = true   # an orientation no configuration reaches "
          "at the wrist position gives way to the position",
          "wrist_first = false   # the reachability pass repairs lagging wrists, with avoidance too; easing the "
          "elbows towards the wrist-only QP's costs the HQP its elbow"]
    if ob.levels or ob.velocity_scale > 1:
        L += ["", "[solver]" + (f"   # wrist position first: {ob.levels_reason}" if ob.levels else "")]
    if ob.levels:
        L += ["levels = [" + ", ".join("[" + ", ".join(json.dumps(t) for t in lv) + "]" for lv in ob.levels) + "]"]
    if ob.velocity_scale > 1:
        L += [f"velocity_scale = {float(ob.velocity_scale)}   # an arm joint is slower than "
              f"{REFERENCE_VELOCITY:g} rad/s / 2: the IK solves the clip as if played this many times slower"]
    L += ["", "[limits.default]   # documented defaults (docs/robots.md); per joint below",
          f"velocity = {DEFAULT_VELOCITY}", f"acceleration = {DEFAULT_ACCELERATION}", f"jerk = {DEFAULT_JERK}"]
    for j, lim in ob.limits.items():
        L += ["", f"[limits.{json.dumps(j)}]   # {ob.limit_sources[j]}"]
        L += [f"{k} = {_fmt(v)}" + ("   # N m (or N)" if k == "effort" else "") for k, v in lim.items()]
    if ob.collision is not None:
        pc = ob.collision
        L += ["", "[collision]   # the model's capsules and spheres below the elbows against the fixed ones and "
              "each other (docs/robots.md)", "enabled = true",
              "pairs = [" + ", ".join(f"[{json.dumps(a)}, {json.dumps(b)}]" for a, b in pc.pairs) + "]"]
        for g in pc.geoms:
            L += ["", "[[collision.geoms]]", f"name = {json.dumps(g.name)}", f"body = {json.dumps(g.body)}"]
            if np.allclose(g.a, g.b):
                L.append("centre = [" + ", ".join(map(_fmt, g.a)) + "]")
            else:
                L += ["from = [" + ", ".join(map(_fmt, g.a)) + "]", "to = [" + ", ".join(map(_fmt, g.b)) + "]"]
            L.append(f"radius = {_fmt(g.radius)}")
    return "\n".join(L) + "\n"


def choose_collision(ob: Onboarding) -> None:
    """`ob.collision`: self-collision pairs from the model's capsules and spheres
    (`robot.collision_pairs`), or a note saying why there are none."""
    if ob.model_file.suffix.lower() != ".xml":
        ob.notes.append("self-collision avoidance needs MJCF capsules or spheres: none written for a URDF "
                        "(convert the model to MJCF, or add [[collision.geoms]] and [collision] pairs)")
        return
    from motionc.robot.collision_pairs import choose_pairs

    q = {**{j: v[0] for j, v in ob.locked.items() if len(v) == 1}, **ob.calibration}
    pc = choose_pairs(ob.model_file, {s: (a.joints, a.elbow_index) for s, a in ob.arms.items()}, q)
    bare = [s for s, k in pc.arm_geoms.items() if not k]
    if bare:
        ob.notes.append(f"no capsule or sphere geom below the elbow of the {' and '.join(bare)} arm: self-collision "
                        "avoidance off; add [[collision.geoms]] and [collision] pairs (docs/collision.md)")
        return
    if pc.left_out:
        ob.notes.append(f"{pc.left_out} collision pair(s) left out: closer than 2 cm with the arms hanging")
    if pc.pairs:
        ob.collision = pc


def init_robot(model_file: str | Path, folder: str | Path, force: bool = False) -> Onboarding:
    """Choose, calibrate, write FOLDER/robot.toml atomically, and load it back (the check)."""
    from motionc.fsio import atomic_file, check_target
    from motionc.robot.model import load_robot

    folder = Path(folder)
    out = folder / "robot.toml"
    if folder.exists():  # before the work
        check_target(out, inputs=[model_file], force=force, what="robot config")
    else:
        check_target(folder, what="robot folder's parent")  # its parent must exist
    ob = onboard(model_file)
    folder.mkdir(exist_ok=True)  # only once there is something to write
    with tempfile.TemporaryDirectory(dir=folder) as tmp:  # a first config without calibration
        draft = Path(tmp) / "robot.toml"
        draft.write_text(render_toml(ob, Path(tmp)))
        calibrate(ob, load_robot(draft))
    choose_collision(ob)
    text = render_toml(ob, folder)
    with atomic_file(out, force=force, inputs=[model_file], what="robot config") as tmp:
        Path(tmp).write_text(text)
    load_robot(out)
    return ob


def describe(ob: Onboarding) -> list[str]:
    """What was chosen, one line each (the CLI prints these)."""
    lines = [f"model        {ob.model_file}", f"root frame   {ob.root_frame}"]
    for s in SIDES:
        a = ob.arms[s]
        lines.append(f"{s:<5} arm    {len(a.joints)} joints {a.joints[0]} .. {a.joints[-1]}; "
                     f"shoulder {a.shoulder_frame}, "
                     f"elbow {a.elbow_frame} (joint {a.joints[a.elbow_index]}), wrist {a.wrist_frame}")
    lines.append(f"locked       {len(ob.locked)} joints: " + ", ".join(ob.locked))
    srcs = sorted(set(ob.limit_sources.values()))
    lines.append("limits       position from the model; " + "; ".join(srcs))
    lines.append("levels       " + (" > ".join("[" + ", ".join(lv) + "]" for lv in ob.levels) +
                                    f" ({ob.levels_reason})" if ob.levels else "the paper's [wrist pose] > [elbow]"))
    lines.append("retarget     orientations no configuration reaches give way to the position "
                 "(project_orientation); wrist first off")
    pc = ob.collision
    lines.append("collision    " + (f"avoidance on: {len(pc.pairs)} pairs of {len(pc.geoms)} capsules/spheres "
                                    "from the model" if pc is not None else "avoidance off (see the notes)"))
    lines.append("calibration  " + ", ".join(f"{j}={v:+.3f}" for j, v in ob.calibration.items() if abs(v) > 1e-6))
    lines.append("             residual from hanging straight: " +
                 ", ".join(f"{s} {r:.3f} rad" for s, r in ob.calibration_residual.items()))
    return lines + [f"note         {n}" for n in ob.notes]
