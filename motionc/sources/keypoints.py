"""Operator keypoints: skeleton conventions as data (joint maps), units, anatomical frames.

A joint map (TOML) names the joints that matter: pelvis, hips and neck (for the pelvis frame),
shoulders, elbows, wrists, for each hand the joint whose rotation carries the palm (`*_hand`), and
three points that define the hand's geometry in the rest pose: a distal point (`*_hand_tip`), a
thumb-side point (`*_hand_radial`) and optionally a little-finger-side point (`*_hand_ulnar`, default:
the wrist). Finger and thumb joints of real clips are barely tracked (CMU's thumb swings 50 degrees
about the hand), so the hand's points are read off the rest pose and carried by the `*_hand` joint as
virtual markers rigidly attached to the palm.

Frames are built from world geometry after forward kinematics, never from raw local rotations, so
the same physical motion in two conventions gives the same keypoints:
- pelvis frame: attached to the pelvis joint; its axes are those of an anatomical frame built on the
  rest pose (y from right hip to left hip, z up the spine towards the neck, x = y x z forward);
- hand frame: x from the wrist to the hand tip, y towards the thumb side, z = x x y (the virtual
  markers' geometry, i.e. the `*_hand` joint's world rotation times the rest-pose hand axes).
Everything is expressed in the pelvis frame: `T_root_e = inv(T_world_pelvis) @ T_world_e`.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, replace
from importlib.resources import files
from pathlib import Path

import numpy as np

from motionc.errors import MotioncError, read_toml
from motionc.numeric import median, unique
from motionc.sources.bvh import Clip, forward_kinematics, joint_poses, position_channels_absolute, rest_positions
from motionc.sources.handedness import check_handedness, feet_joints

SKELETON_DIR = Path(str(files("motionc.sources").joinpath("skeletons")))  # package data
SIDES = ("left", "right")
REQUIRED = ["pelvis", "left_hip", "right_hip", "neck"] + [
    f"{s}_{k}" for s in SIDES for k in ("shoulder", "elbow", "wrist", "hand")]
OPTIONAL = [f"{s}_{k}" for s in SIDES for k in ("hand_tip", "hand_radial", "hand_ulnar")]

# Length units, metres per file unit. CMU's unit: (1/0.45) inch.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}
TYPICAL_ARM_M = 0.55  # shoulder-to-wrist length of an adult arm, for unit inference
ARM_RANGE_M = (0.2, 1.2)  # a human shoulder-to-wrist length (a small child to beyond any adult), metres


@dataclass(frozen=True)
class JointMap:
    name: str
    joints: dict[str, str]  # role -> BVH joint name
    detect: tuple[str, ...]
    source: str
    reference: int | None = None  # frame whose pose defines the anatomical frames; None: the rest pose
    hand_reference: int | None = None  # frame whose pose gives finger-less hands their thumb side
    why: tuple[str, ...] = ()  # how the roles were found (automatic detection)


@dataclass(frozen=True)
class OperatorKeypoints:
    """Operator keypoints in the operator's pelvis frame (x forward, y left, z up), metres.

    All arrays are indexed by side ("left"/"right") then frame.
    """

    frames: np.ndarray  # (N,) indices into the clip's frames
    time: np.ndarray  # (N,) s from the first kept frame
    wrist_pos: dict[str, np.ndarray]  # (N, 3)
    wrist_rot: dict[str, np.ndarray]  # (N, 3, 3) anatomical hand frame
    elbow_pos: dict[str, np.ndarray]  # (N, 3)
    shoulder_pos: dict[str, np.ndarray]  # (N, 3)
    upper_arm: dict[str, float]  # m, from the rest pose
    forearm: dict[str, float]  # m
    # sides the source does not cover (a one-arm marker set): retargeted to the calibration pose
    held: dict[str, bool] = field(default_factory=lambda: {s: False for s in SIDES})
    gap: np.ndarray | None = None  # (N,) bool, frames resting on a long marker gap (flagged)
    gap_filled: np.ndarray | None = None  # (N,) bool, frames with short marker gaps filled


MAP_KEYS = ("name", "description", "detect", "joints")  # top-level keys of a joint map file
# roles that must name distinct skeleton joints (the hand's points may coincide: the forearm then
# gives the hand frame)
DISTINCT = [("pelvis", "left_hip", "right_hip", "neck")] + [
    tuple(f"{s}_{k}" for k in ("shoulder", "elbow", "wrist")) for s in SIDES]


def _did_you_mean(k: str, known) -> str:
    near = difflib.get_close_matches(k, list(known), n=1, cutoff=0.6)
    return f" (did you mean '{near[0]}'?)" if near else ""


def _parse_map(data: dict, source: str) -> JointMap:
    """A joint map from its TOML: known keys only, strings where names go, distinct joints per role."""
    for k in data:
        if k not in MAP_KEYS:
            raise MotioncError(f"unknown key '{k}'{_did_you_mean(k, MAP_KEYS)}", source)
    for k in ("name", "description"):
        if k in data and (not isinstance(data[k], str) or not data[k].strip()):
            raise MotioncError(f"'{k}' must be a non-empty string", source)
    detect = data.get("detect", [])
    if not isinstance(detect, list) or not all(isinstance(d, str) and d for d in detect):
        raise MotioncError("'detect' must be a list of skeleton joint names", source)
    joints = data.get("joints")
    if not isinstance(joints, dict):
        raise MotioncError("joint map needs a [joints] table", source)
    unknown = [r for r in joints if r not in REQUIRED + OPTIONAL]
    if unknown:
        raise MotioncError(f"joint map has unknown roles {', '.join(unknown)}"
                           f"{_did_you_mean(unknown[0], REQUIRED + OPTIONAL)}", source)
    missing = [r for r in REQUIRED if r not in joints]
    if missing:
        raise MotioncError(f"joint map lacks {', '.join(missing)}", source)
    for r, v in joints.items():
        if not isinstance(v, str) or not v.strip():
            raise MotioncError(f"'joints.{r}' must be a skeleton joint name (a non-empty string)", source)
    sides = [{v for r, v in joints.items() if r.startswith(f"{s}_")} for s in SIDES]
    both = sorted(sides[0] & sides[1])
    if both:
        raise MotioncError(f"joint '{both[0]}' is mapped to a left and a right role", source)
    for group in DISTINCT:
        named = [(r, joints[r]) for r in group if r in joints]
        for i, (r, v) in enumerate(named):
            for r2, v2 in named[:i]:
                if v == v2:
                    raise MotioncError(f"'joints.{r}' names '{v}', as 'joints.{r2}' does: they must differ", source)
    return JointMap(name=data.get("name", Path(source).stem), joints=dict(joints), detect=tuple(detect),
                    source=source)


def load_joint_map(path: str | Path) -> JointMap:
    path = Path(path)
    return _parse_map(read_toml(path, "joint map"), str(path))


def builtin_joint_maps() -> list[JointMap]:
    return [load_joint_map(p) for p in sorted(SKELETON_DIR.glob("*.toml"))]


def detect_joint_map(clip: Clip) -> JointMap:
    """A built-in map whose joints all exist in the clip (preferring the most `detect` names): the
    maps are overrides for the rigs they describe. Otherwise the roles are detected from topology,
    names and geometry (roles.py); MotioncError names the roles that cannot be found."""
    names = set(clip.skeleton.names)
    fits = [m for m in builtin_joint_maps() if all(v in names for v in m.joints.values())]
    if fits:
        fits.sort(key=lambda m: -sum(d in names for d in m.detect))
        return fits[0]
    from motionc.sources.roles import detect_roles  # only here: a known rig does not load the detector
    joints, reference, hand_reference, why = detect_roles(clip)
    return JointMap(name="auto", joints=joints, detect=(), source="detected", reference=reference,
                    hand_reference=hand_reference, why=tuple(why))


def _ancestor(parents, a: int, b: int) -> bool:
    """Joint a is a strict ancestor of joint b."""
    while b >= 0:
        b = int(parents[b])
        if b == a:
            return True
    return False


def check_joint_map(clip: Clip, jmap: JointMap) -> None:
    """Every joint the map names is in the skeleton, and each arm's roles are in chain order
    (shoulder above elbow above wrist); else one line naming the clip and the roles."""
    names = set(clip.skeleton.names)
    missing = [f"{r}={v}" for r, v in jmap.joints.items() if v not in names]
    if missing:
        raise MotioncError(f"skeleton lacks joints of map '{jmap.name}': {', '.join(missing)}", clip.path)
    sk = clip.skeleton
    for s in SIDES:
        chain = [f"{s}_{k}" for k in ("shoulder", "elbow", "wrist") if f"{s}_{k}" in jmap.joints]
        for up, down in zip(chain, chain[1:], strict=False):
            if not _ancestor(sk.parents, sk.index(jmap.joints[up]), sk.index(jmap.joints[down])):
                raise MotioncError(f"joint map '{jmap.name}': {down}={jmap.joints[down]} is not below "
                                   f"{up}={jmap.joints[up]} in the skeleton (roles out of chain order)", clip.path)


def infer_scale(clip: Clip, jmap: JointMap, units: str | float | None = None) -> tuple[float, str]:
    """Metres per file unit, and its name. `units` forces it: a name in UNITS or metres per unit."""
    if units is not None:
        if isinstance(units, str) and units in UNITS:
            v = UNITS[units]
        else:
            v = None
        try:
            v = v if v is not None else float(units)
        except (TypeError, ValueError):
            raise MotioncError(f"unknown unit '{units}' (use {', '.join(UNITS)} or metres per unit)",
                               "--units") from None
        if not (np.isfinite(v) and v > 0):
            raise MotioncError(f"units must be a positive number of metres, got {units}", "--units")
        name = units if isinstance(units, str) and units in UNITS else f"{v:g} m"
    else:
        v, name = None, None
    check_joint_map(clip, jmap)
    rest = rest_positions(clip.skeleton)
    j = clip.skeleton.index
    lengths = []
    for s in SIDES:
        sh, el, wr = (rest[j(jmap.joints[f"{s}_{k}"])] for k in ("shoulder", "elbow", "wrist"))
        lengths.append(np.linalg.norm(el - sh) + np.linalg.norm(wr - el))
    arm = float(np.mean(lengths))
    if not (np.isfinite(arm) and arm > 0):
        raise MotioncError("arm length is zero in the rest pose: cannot infer units (pass --units)", clip.path)
    if v is not None:
        if not ARM_RANGE_M[0] <= arm * v <= ARM_RANGE_M[1]:
            raise MotioncError(f"with --units {units} ({v:g} m per file unit) the arm would be {arm * v:.3g} m "
                               f"long (a human's is {ARM_RANGE_M[0]:g}-{ARM_RANGE_M[1]:g} m): wrong units?", "--units")
        return v, name
    name = min(UNITS, key=lambda u: abs(np.log(arm * UNITS[u] / TYPICAL_ARM_M)))
    implied = arm * UNITS[name]
    if not max(0.25, ARM_RANGE_M[0]) <= implied <= ARM_RANGE_M[1]:
        raise MotioncError(f"cannot infer units: arm length {arm:g} file units fits no unit (pass --units)",
                           clip.path)
    return UNITS[name], name


def _unit(v: np.ndarray, what: str, source) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n < 1e-9):
        raise MotioncError(f"degenerate geometry: {what} has zero length", source)
    return v / n


def _frame_from_axes(x: np.ndarray, y_hint: np.ndarray, what: str, source) -> np.ndarray:
    """Right-handed rotation with x along `x` and y in the (x, y_hint) plane; columns are axes."""
    x = _unit(x, what, source)
    y = y_hint - np.sum(y_hint * x, axis=-1, keepdims=True) * x
    y = _unit(y, what + " (side direction parallel to it)", source)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def _reference_pose(clip: Clip, k: int | None, scale: float, J: dict[str, int]):
    """World rotations (J, 3, 3) and positions (J, 3, m) of a reference pose: the rest pose (all
    channels zero; rotations None) for k None, else frame k (rigs whose rest pose is no body pose)."""
    if k is None:
        return None, rest_positions(clip.skeleton, scale)
    k = int(k)
    if not 0 <= k < clip.n_frames:
        raise MotioncError(f"reference frame {k} is not in the clip ({clip.n_frames} frames)", clip.path)
    g = forward_kinematics(replace(clip, motion=clip.motion[k:k + 1]), scale, joints=list(J.values()))
    return g.R_joint[:, 0], g.p_joint[:, 0]


def _pelvis_axes(X: np.ndarray, J: dict[str, int], source) -> np.ndarray:
    """Anatomical pelvis axes (world, columns x, y, z) of a pose with joint positions X."""
    y = X[J["left_hip"]] - X[J["right_hip"]]
    up = X[J["neck"]] - X[J["pelvis"]]
    R = _frame_from_axes(y, up, "reference-pose hip line", source)  # columns: y_anat, z_anat, x_anat
    y_a, z_a = R[:, 0], R[:, 1]
    return np.stack([np.cross(y_a, z_a), y_a, z_a], axis=-1)


def pelvis_rest_axes(clip: Clip, jmap: JointMap) -> np.ndarray:
    """Anatomical pelvis axes in the rest pose (world), as a rotation matrix (columns x, y, z)."""
    j = clip.skeleton.index
    return _pelvis_axes(rest_positions(clip.skeleton), {r: j(jmap.joints[r]) for r in REQUIRED[:4]}, clip.path)


def check_sides(shoulder_pos: dict[str, np.ndarray], names: dict[str, str], source, above: bool = True) -> None:
    """Each shoulder (pelvis frame, m) sits on its own side of the pelvis (+y: the left) in most frames;
    a map whose left and right roles are swapped for the arms, or for the body frame, puts it on the
    other side. `above`: the shoulders are also above the origin (a pelvis frame's, not a thorax's,
    whose origin may sit at shoulder height). `names[side]` says which map entry to blame."""
    for s, sign in (("left", 1.0), ("right", -1.0)):
        if above and s in shoulder_pos and median(shoulder_pos[s][:, 2]) <= 0:
            raise MotioncError(f"{names[s]} is below the pelvis (z points from the pelvis to the neck: is the "
                               "neck, or the body frame's up direction, mapped to the right joints?)", source)
        if s in shoulder_pos and sign * median(shoulder_pos[s][:, 1]) <= 0:
            other = SIDES[1 - SIDES.index(s)]
            raise MotioncError(f"{names[s]} is on the {other} side of the pelvis (left and right roles "
                               "swapped for the arms or for the hips?)", source)


def _local(R_ref: np.ndarray | None, j: int, A: np.ndarray) -> np.ndarray:
    """Axes A (world, reference pose) expressed in joint j's frame (the rest pose: world = local)."""
    return A if R_ref is None else R_ref[j].T @ A


def _hand_axes(clip: Clip, J: dict[str, int], s: str, ref: tuple, nat: tuple, notes: list[str]) -> np.ndarray:
    """The hand frame in the `*_hand` joint's frame (constant: virtual markers rigid on the palm).

    With finger geometry: x from the wrist to the tip, y towards the radial point (minus the ulnar
    one, default the wrist; without a radial point: the body's forward direction), all in the
    reference pose. Without it (no tip, or a tip at the wrist such as a zero-length End Site): the
    frame the hand has when its own rotation and those of any twist joints between it and the elbow
    are zero, i.e. the elbow joint's: x along the forearm (elbow to wrist), y the body's forward
    direction (the thumb side of a palm facing the thigh or the floor) made orthogonal to x, both
    taken in the elbow's frame in the hand reference pose (`nat`; `ref` for the finger geometry).
    `ref`, `nat`: (world rotations or None for the rest pose, positions, body forward direction)."""
    R_ref, X, fwd = ref
    wr = X[J[f"{s}_wrist"]]
    tip = J.get(f"{s}_hand_tip")
    if tip is not None and np.linalg.norm(X[tip] - wr) > 1e-9:
        rad = J.get(f"{s}_hand_radial")
        y = X[rad] - X[J.get(f"{s}_hand_ulnar", J[f"{s}_wrist"])] if rad is not None else fwd
        return _local(R_ref, J[f"{s}_hand"], _frame_from_axes(X[tip] - wr, y, f"{s} hand (wrist to hand tip)",
                                                            clip.path))
    notes.append(f"{s} hand: no finger geometry, hand frame from the forearm and the body's forward direction")
    R_ref, X, fwd = nat
    A = _frame_from_axes(X[J[f"{s}_wrist"]] - X[J[f"{s}_elbow"]], fwd, f"{s} forearm", clip.path)
    if R_ref is None:
        return A
    return R_ref[J[f"{s}_elbow"]].T @ A  # the hand's frame if it and any twist joints below the elbow were zero


FEET_FRAMES = 256  # frames (evenly spread) the feet are checked on: a median, not per-frame work


def _feet(clip: Clip, scale: float, J: dict[str, int], A_pel: np.ndarray, absolute) -> dict[str, np.ndarray]:
    """Per side (M, 3), toe end minus ankle (`feet_joints`) in the pelvis frame, on up to FEET_FRAMES
    frames; {} where the map gives no legs."""
    fj = feet_joints(clip.skeleton.parents, clip.skeleton.offsets, J)
    if not fj or clip.n_frames == 0:
        return {}
    idx = unique(np.linspace(0, clip.n_frames - 1, min(clip.n_frames, FEET_FRAMES)).astype(int))
    rows = [J["pelvis"], *(j for s in SIDES for j in fj[s])]
    g = joint_poses(replace(clip, motion=clip.motion[idx]), scale, rows, absolute)
    R_wp = g.R_joint[0] @ A_pel
    return {s: np.einsum("fba,fb->fa", R_wp, g.p_joint[2 + 2 * i] - g.p_joint[1 + 2 * i]) for i, s in enumerate(SIDES)}


KEYPOINT_CHUNK = 1 << 15  # frames whose joint poses are held at a time in `operator_keypoints`


def operator_keypoints(clip: Clip, jmap: JointMap, scale: float, drop_rest_frame: bool = True,
                       frames: slice | None = None) -> tuple[OperatorKeypoints, list[str]]:
    """Keypoints of every frame (of `frames`, default all) in the pelvis frame, and notes on what was
    done (for the summary). The reference pose is taken from the whole clip.

    If the first frame is a discontinuity (a converter-added rest pose, as in CMU conversions: the
    arms jump by more than 5 cm and 10x the largest later per-frame step), it is dropped.
    """
    check_joint_map(clip, jmap)
    if clip.n_frames < 1:
        raise MotioncError("clip has no frames", clip.path)
    j = clip.skeleton.index
    J = {role: j(name) for role, name in jmap.joints.items()}
    notes: list[str] = []
    R_ref, X = _reference_pose(clip, jmap.reference, scale, J)
    A_pel = _pelvis_axes(X if R_ref is not None else rest_positions(clip.skeleton), J, clip.path)
    ref = (R_ref, X, A_pel[:, 0])
    A_pel = _local(R_ref, J["pelvis"], A_pel)
    nat = ref
    if jmap.hand_reference != jmap.reference:
        R_n, X_n = _reference_pose(clip, jmap.hand_reference, scale, J)
        nat = (R_n, X_n, (A_pel if R_n is None else R_n[J["pelvis"]] @ A_pel)[:, 0])
    hand_axes = {s: _hand_axes(clip, J, s, ref, nat, notes) for s in SIDES}
    sub = clip if frames is None else replace(clip, motion=clip.motion[frames])
    # the roles each frame needs (hips, neck and the hand's points are read off the reference pose only)
    per_frame = ["pelvis"] + [f"{s}_{k}" for s in SIDES for k in ("hand", "wrist", "elbow", "shoulder")]
    uniq = list(dict.fromkeys(J[r] for r in per_frame))
    Jg = {role: uniq.index(J[role]) for role in per_frame}  # role -> row of the poses
    F = sub.n_frames
    wrist_pos, elbow_pos, shoulder_pos = ({s: np.empty((F, 3)) for s in SIDES} for _ in range(3))
    wrist_rot = {s: np.empty((F, 3, 3)) for s in SIDES}
    absolute = position_channels_absolute(sub, scale)  # from the first frame, for every chunk
    for a in range(0, F, KEYPOINT_CHUNK):  # poses of a chunk of frames at a time: memory O(chunk), not O(F)
        b = min(F, a + KEYPOINT_CHUNK)
        g = joint_poses(replace(sub, motion=sub.motion[a:b]), scale, uniq, absolute)
        R_wp = g.R_joint[Jg["pelvis"]] @ A_pel  # (F, 3, 3) world <- pelvis
        p_wp = g.p_joint[Jg["pelvis"]]
        for s in SIDES:
            R_wh = g.R_joint[Jg[f"{s}_hand"]] @ hand_axes[s]
            wrist_rot[s][a:b] = np.einsum("fba,fbc->fac", R_wp, R_wh)
            for k, out in (("wrist", wrist_pos), ("elbow", elbow_pos), ("shoulder", shoulder_pos)):
                out[s][a:b] = np.einsum("fba,fb->fa", R_wp, g.p_joint[Jg[f"{s}_{k}"]] - p_wp)
        del g
    upper, fore = {}, {}
    rest = rest_positions(clip.skeleton, scale)
    for s in SIDES:
        upper[s] = float(np.linalg.norm(rest[J[f"{s}_elbow"]] - rest[J[f"{s}_shoulder"]]))
        fore[s] = float(np.linalg.norm(rest[J[f"{s}_wrist"]] - rest[J[f"{s}_elbow"]]))
        if upper[s] < 1e-6 or fore[s] < 1e-6:
            raise MotioncError(f"{s} arm has a zero-length segment in the rest pose", clip.path)
    check_sides(shoulder_pos, {s: f"joint map '{jmap.name}': {s}_shoulder={jmap.joints[f'{s}_shoulder']}"
                               for s in SIDES}, clip.path)
    check_handedness(_feet(sub, scale, J, A_pel, absolute), jmap, clip.path)  # after: a partial swap is named so
    clip = sub

    frames = np.arange(clip.n_frames)
    if drop_rest_frame and clip.n_frames >= 3:
        pts = np.concatenate([wrist_pos[s] for s in SIDES] + [elbow_pos[s] for s in SIDES], axis=1)
        steps = np.linalg.norm(np.diff(pts.reshape(len(frames), -1, 3), axis=0), axis=2).max(axis=1)
        if steps[0] > 0.05 and steps[0] > 10 * steps[1:].max():
            frames = frames[1:]
            notes.append(f"dropped frame 0: a rest pose added by the converter (arms jump {steps[0]*100:.0f} cm)")
    keep = slice(int(frames[0]), None) if len(frames) else slice(0, 0)  # frames are consecutive: views, no copy
    sel = lambda d: {s: d[s][keep] for s in SIDES}  # noqa: E731
    kp = OperatorKeypoints(
        frames=frames, time=(frames - frames[0]) * clip.frame_time,
        wrist_pos=sel(wrist_pos), wrist_rot=sel(wrist_rot), elbow_pos=sel(elbow_pos),
        shoulder_pos=sel(shoulder_pos), upper_arm=upper, forearm=fore)
    return kp, notes
