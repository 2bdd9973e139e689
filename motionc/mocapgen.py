"""Generator of motionc's own sample BVH clips: a plausible operator performing the paper's motions.

Two motions (METHOD.md): `box_lift` - both hands take a box in front of the hips and lift it to the
chest with the elbows flared out, then put it down - and `ellipse` - the right hand draws an ellipse
in a plane in front of the body while the left arm hangs. Hand paths are smooth (minimum-jerk
blends), elbows come from analytic two-link IK with a swivel direction, the pelvis sways a little.

The skeleton (convention "motionc", joint map `motionc/sources/skeletons/motionc.toml`) is Y-up, facing +Z,
left = +X, in centimetres, with its rest pose standing with the arms hanging. Rotation channels are
written in the order `Zrotation Xrotation Yrotation` (pelvis, arms) and `Zrotation Yrotation
Xrotation` (the rest), so the reader's per-joint orders are exercised.

`convention_variant` re-expresses a clip's world motion in other skeleton conventions (renamed,
finger-less, bones along local x, static root, 6 channels, Z-up, twist joints, other units): the
test bed of automatic role detection. Over 400 lines because both halves are one generator of
synthetic clips (the samples and their conventions), kept together so a test needs one module.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionc import fsio
from motionc.errors import MotioncError
from motionc.so3 import euler

# name, parent, offset (cm, Y-up, facing +Z, left = +X), channel order ("" = End Site only)
_SKELETON = [
    ("pelvis", None, (0.0, 95.0, 0.0), "ZXY"),
    ("l_thigh", "pelvis", (9.0, -6.0, 0.0), "ZYX"),
    ("l_shin", "l_thigh", (0.0, -42.0, 0.0), "ZYX"),
    ("l_foot", "l_shin", (0.0, -41.0, 0.0), "ZYX"),
    ("r_thigh", "pelvis", (-9.0, -6.0, 0.0), "ZYX"),
    ("r_shin", "r_thigh", (0.0, -42.0, 0.0), "ZYX"),
    ("r_foot", "r_shin", (0.0, -41.0, 0.0), "ZYX"),
    ("spine", "pelvis", (0.0, 10.0, 0.0), "ZYX"),
    ("chest", "spine", (0.0, 22.0, 0.0), "ZYX"),
    ("neck", "chest", (0.0, 20.0, 0.0), "ZYX"),
    ("head", "neck", (0.0, 9.0, 0.0), "ZYX"),
    ("l_clavicle", "chest", (3.0, 15.0, 0.0), "ZYX"),
    ("l_upperarm", "l_clavicle", (15.0, 0.0, 0.0), "ZXY"),
    ("l_forearm", "l_upperarm", (0.0, -28.5, 0.0), "ZXY"),
    ("l_hand", "l_forearm", (0.0, -25.0, 0.0), "ZXY"),
    ("l_hand_tip", "l_hand", (0.0, -8.0, 0.0), "ZXY"),
    ("l_thumb", "l_hand", (0.0, -3.0, 3.5), "ZXY"),
    ("r_clavicle", "chest", (-3.0, 15.0, 0.0), "ZYX"),
    ("r_upperarm", "r_clavicle", (-15.0, 0.0, 0.0), "ZXY"),
    ("r_forearm", "r_upperarm", (0.0, -28.0, 0.0), "ZXY"),
    ("r_hand", "r_forearm", (0.0, -25.5, 0.0), "ZXY"),
    ("r_hand_tip", "r_hand", (0.0, -8.0, 0.0), "ZXY"),
    ("r_thumb", "r_hand", (0.0, -3.0, 3.5), "ZXY"),
]
_END = {"l_foot": (0, -5, 12), "r_foot": (0, -5, 12), "head": (0, 15, 0), "l_hand_tip": (0, -8, 0),
        "r_hand_tip": (0, -8, 0), "l_thumb": (0, -3, 2), "r_thumb": (0, -3, 2)}

MOTIONS = ("box_lift", "ellipse", "cross_chest")


@dataclass(frozen=True)
class ArmPath:
    """World (BVH frame, cm) targets of one arm per frame."""

    wrist: np.ndarray  # (F, 3)
    swivel: np.ndarray  # (F, 3) direction the elbow points to
    hand_x: np.ndarray  # (F, 3) direction wrist -> fingers
    hand_y: np.ndarray  # (F, 3) direction to the thumb side


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _smooth(s):
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)  # minimum-jerk blend


def _frame(x, y_hint):
    x = _unit(x)
    y = _unit(y_hint - np.sum(y_hint * x, -1, keepdims=True) * x)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _bone_rotation(rest_dir, d, twist_hint, rest_hint):
    """World rotation taking a bone's rest direction to d, its rest side axis towards twist_hint."""
    A = _frame(np.broadcast_to(rest_dir, d.shape), np.broadcast_to(rest_hint, d.shape))
    B = _frame(d, twist_hint)
    return B @ np.swapaxes(A, -1, -2)


def _two_link_elbow(S, W, L1, L2, swivel):
    v = W - S
    d = np.linalg.norm(v, axis=-1, keepdims=True)
    d = np.clip(d, abs(L1 - L2) + 1e-3, 0.985 * (L1 + L2))
    u = _unit(v)
    W = S + u * d
    a = (L1**2 - L2**2 + d**2) / (2 * d)
    rc = np.sqrt(np.maximum(L1**2 - a**2, 0.0))
    h = _unit(swivel - np.sum(swivel * u, -1, keepdims=True) * u)
    return S + u * a + h * rc, W


def _paths(motion: str, t: np.ndarray, shoulder: dict) -> dict[str, ArmPath]:
    F = t.size
    down = np.array([0.0, -1.0, 0.0])
    fwd = np.array([0.0, 0.0, 1.0])
    out = {}
    if motion == "box_lift":
        # phases (s): hang 0-1, reach 1-2.5, lift 2.5-4.5, hold 4.5-5.5, lower 5.5-7.5, release 7.5-9
        reach = _smooth((t - 1.0) / 1.5) - _smooth((t - 7.5) / 1.5)
        lift = _smooth((t - 2.5) / 2.0) - _smooth((t - 5.5) / 2.0)
        for side, sx in (("left", 1.0), ("right", -1.0)):
            S = shoulder[side]
            hang = S + np.array([0.0, -52.0, 3.0])
            grip = np.array([sx * 19.0, S[1] - 45.0, 38.0])  # box sides, in front of the hips
            top = np.array([sx * 19.0, S[1] - 12.0, 34.0])  # at the chest
            box = grip[None] + lift[:, None] * (top - grip)[None]
            wrist = hang[None] + reach[:, None] * (box - hang[None])
            swivel = _unit(np.array([sx * 1.0, -0.35, -0.25]))  # elbows flared out
            swivel = np.broadcast_to(swivel, (F, 3)) * reach[:, None] + down * (1 - reach[:, None])
            hand_x = _unit(fwd * reach[:, None] + down * (1 - reach[:, None]) + np.array([-sx * 0.25, 0, 0]))
            hand_y = np.broadcast_to(fwd * (1 - reach[:, None]) + np.array([0.0, 1.0, 0.0]) * reach[:, None], (F, 3))
            out[side] = ArmPath(wrist, _unit(swivel), hand_x, hand_y)
    elif motion == "ellipse":
        raise_ = _smooth((t - 0.5) / 1.5) - _smooth((t - (t[-1] - 1.5)) / 1.2)
        for side, sx in (("left", 1.0), ("right", -1.0)):
            S = shoulder[side]
            hang = S + np.array([0.0, -52.0, 3.0])
            if side == "right":
                phase = 2 * np.pi * 0.4 * np.clip(t - 2.0, 0.0, None)
                centre = np.array([S[0] + 4.0, S[1] - 12.0, 40.0])
                # 36 cm wide, 22 cm tall, in a frontal plane; the hand is raised onto its top point
                ell = centre[None] + np.stack([-18.0 * np.sin(phase), 11.0 * np.cos(phase), np.zeros(F)], -1)
                wrist = hang[None] + raise_[:, None] * (ell - hang[None])
                swivel = _unit(np.broadcast_to(np.array([sx * 0.9, -1.0, -0.2]), (F, 3)))
                hand_x = _unit(fwd * raise_[:, None] + down * (1 - raise_[:, None]) + np.array([0, 0.15, 0]))
                hand_y = np.array([0.0, 1.0, 0.2]) * raise_[:, None] + fwd * (1 - raise_[:, None])
            else:
                sway = 2.0 * np.sin(2 * np.pi * 0.25 * t)
                wrist = np.broadcast_to(hang, (F, 3)) + np.stack([np.zeros(F), np.zeros(F), sway], -1)
                swivel = np.broadcast_to(np.array([0.3, 0.0, -1.0]), (F, 3))
                hand_x = np.broadcast_to(down, (F, 3))
                hand_y = np.broadcast_to(fwd, (F, 3))
            out[side] = ArmPath(wrist, _unit(swivel), hand_x, hand_y)
    elif motion == "cross_chest":
        # both hands sweep across the front of the chest, closer to it than a robot's torso allows
        # (a clip made to collide: the test of self-collision avoidance)
        go = _smooth((t - 1.0) / 1.5) - _smooth((t - 3.5) / 1.5)
        for side, sx, dz in (("left", 1.0, 12.0), ("right", -1.0, 24.0)):
            S = shoulder[side]
            hang = S + np.array([0.0, -52.0, 3.0])
            start = np.array([sx * 24.0, S[1] - dz, 10.0])
            end = np.array([-sx * 14.0, S[1] - dz, 7.0])
            reach = _smooth((t - 0.3) / 0.7)
            path = start[None] + go[:, None] * (end - start)[None]
            wrist = hang[None] + reach[:, None] * (path - hang[None])
            swivel = _unit(np.broadcast_to(np.array([sx * 1.0, -0.2, -0.3]), (F, 3)))
            hand_x = _unit(np.broadcast_to(np.array([-sx * 1.0, 0.0, 0.3]), (F, 3)) * reach[:, None]
                           + down * (1 - reach[:, None]))
            hand_y = np.broadcast_to(np.array([0.0, 1.0, 0.0]), (F, 3)) * reach[:, None] + fwd * (1 - reach[:, None])
            out[side] = ArmPath(wrist, swivel, hand_x, hand_y)
    else:
        raise ValueError(f"unknown motion {motion!r} (one of {', '.join(MOTIONS)})")
    return out


def generate(motion: str, fps: float = 60.0, duration: float | None = None) -> str:
    """BVH text of a sample clip."""
    duration = duration or {"box_lift": 9.0, "ellipse": 10.0, "cross_chest": 6.0}[motion]
    F = int(round(duration * fps))
    t = np.arange(F) / fps
    names = [s[0] for s in _SKELETON]
    parent = {s[0]: s[1] for s in _SKELETON}
    offset = {s[0]: np.array(s[2]) for s in _SKELETON}
    rest = {}
    for n in names:
        rest[n] = offset[n] + (rest[parent[n]] if parent[n] else 0.0)
    # Pelvis: a slow sway (translation and a few degrees of yaw), spine fixed.
    yaw = np.radians(3.0) * np.sin(2 * np.pi * 0.15 * t)
    R_world = {n: np.broadcast_to(np.eye(3), (F, 3, 3)).copy() for n in names}
    c, s = np.cos(yaw), np.sin(yaw)
    R_world["pelvis"][:, 0, 0], R_world["pelvis"][:, 0, 2] = c, s
    R_world["pelvis"][:, 2, 0], R_world["pelvis"][:, 2, 2] = -s, c
    for n in ("l_thigh", "l_shin", "l_foot", "r_thigh", "r_shin", "r_foot", "spine", "chest", "neck", "head",
              "l_clavicle", "r_clavicle"):
        R_world[n] = R_world["pelvis"].copy()
    root_pos = rest["pelvis"][None] + np.stack([1.5 * np.sin(2 * np.pi * 0.1 * t), 0.8 * np.sin(2 * np.pi * 0.2 * t),
                                                np.zeros(F)], -1)
    # Arm paths are authored in the (yawing) pelvis frame, then rotated into the world.
    shoulder = {"left": rest["l_upperarm"] - rest["pelvis"], "right": rest["r_upperarm"] - rest["pelvis"]}
    paths = _paths(motion, t, shoulder)
    Rp = R_world["pelvis"]
    to_world = lambda v: np.einsum("fab,fb->fa", Rp, v)  # noqa: E731
    down = np.array([0.0, -1.0, 0.0])
    side_axis = np.array([0.0, 0.0, 1.0])
    for side, p in (("left", "l"), ("right", "r")):
        a = paths[side]
        S = shoulder[side][None]
        L1 = -offset[f"{p}_forearm"][1]
        L2 = -offset[f"{p}_hand"][1]
        E, W = _two_link_elbow(S, a.wrist, L1, L2, a.swivel)
        d_up, d_fore = to_world(_unit(E - S)), to_world(_unit(W - E))
        # upper arm: its rest x axis along the elbow's hinge axis (fallback: forward, arm straight)
        hinge = np.cross(_unit(E - S), _unit(W - E)) + 1e-3 * np.array([1.0, 0.0, 0.0])
        R_world[f"{p}_upperarm"] = _bone_rotation(down, d_up, to_world(hinge), np.array([1.0, 0.0, 0.0]))
        R_world[f"{p}_forearm"] = _bone_rotation(down, d_fore, to_world(a.hand_y), side_axis)
        R_world[f"{p}_hand"] = _bone_rotation(down, to_world(_unit(a.hand_x)), to_world(a.hand_y), side_axis)
        R_world[f"{p}_hand_tip"] = R_world[f"{p}_hand"].copy()
        R_world[f"{p}_thumb"] = R_world[f"{p}_hand"].copy()
    # Local rotations and channels.
    cols = [root_pos]
    order = {s[0]: s[3] for s in _SKELETON}
    for n in names:
        Rl = R_world[n] if parent[n] is None else np.swapaxes(R_world[parent[n]], -1, -2) @ R_world[n]
        cols.append(euler(Rl, order[n]))
    motion_m = np.concatenate(cols, axis=1)

    lines = ["HIERARCHY"]

    def emit(n, depth):
        ind = "\t" * depth
        kw = "ROOT" if parent[n] is None else "JOINT"
        lines.append(f"{ind}{kw} {n}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET {offset[n][0]:.6f} {offset[n][1]:.6f} {offset[n][2]:.6f}")
        rot = " ".join(f"{c}rotation" for c in order[n])
        pos = "Xposition Yposition Zposition " if parent[n] is None else ""
        lines.append(f"{ind}\tCHANNELS {6 if parent[n] is None else 3} {pos}{rot}")
        kids = [m for m in names if parent[m] == n]
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            e = _END[n]
            lines.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}",
                          f"{ind}\t}}"])
        lines.append(f"{ind}}}")

    emit("pelvis", 0)
    lines.extend(["MOTION", f"Frames: {F}", f"Frame Time: {1.0 / fps:.9f}"])
    lines.extend(" ".join(f"{v:.5f}" for v in row) for row in motion_m)
    return "\n".join(lines) + "\n"


def write_samples(folder: str | Path, fps: float = 60.0, force: bool = False) -> list[Path]:
    """Write every sample motion as `<folder>/<motion>.bvh`. An existing file with other content is
    refused before anything is written, unless `force` (a file that already holds the sample is fine)."""
    folder = Path(folder)
    texts = {folder / f"{m}.bvh": generate(m, fps).encode() for m in MOTIONS}
    for p, data in texts.items():
        if not force and p.is_file() and not p.is_symlink() and p.read_bytes() != data:
            raise MotioncError("exists and is not this sample (use --force to replace it)", p)
    folder.mkdir(parents=True, exist_ok=True)
    for p, data in texts.items():
        fsio.write_bytes(p, data, force=True)  # atomic; never over a non-regular file
    return list(texts)


if __name__ == "__main__":
    import sys

    for p in write_samples(sys.argv[1] if len(sys.argv) > 1 else "mocap"):
        print(p)


# ---- the same motion in other skeleton conventions (tests of automatic role detection) ----------

def _names(table: str) -> dict[str, str]:
    """'motionc_name=new_name ...' (left side; right derived by the swap pairs below)."""
    return dict(kv.split("=") for kv in table.split())


_NAMINGS = {
    "mixamo": "pelvis=mixamorig:Hips l_thigh=mixamorig:LeftUpLeg l_shin=mixamorig:LeftLeg "
              "l_foot=mixamorig:LeftFoot spine=mixamorig:Spine chest=mixamorig:Spine1 neck=mixamorig:Neck "
              "head=mixamorig:Head l_clavicle=mixamorig:LeftShoulder l_upperarm=mixamorig:LeftArm "
              "l_forearm=mixamorig:LeftForeArm l_hand=mixamorig:LeftHand l_hand_tip=mixamorig:LeftHandMiddle1 "
              "l_thumb=mixamorig:LeftHandThumb1 l_uptwist=mixamorig:LeftArmTwist "
              "l_foretwist=mixamorig:LeftForeArmTwist",
    "xsens": "pelvis=Pelvis l_thigh=LeftUpperLeg l_shin=LeftLowerLeg l_foot=LeftFoot spine=L5 chest=T8 "
             "neck=Neck head=Head l_clavicle=LeftShoulder l_upperarm=LeftUpperArm l_forearm=LeftForeArm "
             "l_hand=LeftHand l_hand_tip=LeftFingers l_thumb=LeftThumb l_uptwist=LeftUpperArmRoll "
             "l_foretwist=LeftForeArmRoll",
    "lafan1": "pelvis=Hips l_thigh=LeftUpLeg l_shin=LeftLeg l_foot=LeftFoot spine=Spine chest=Spine1 neck=Neck "
              "head=Head l_clavicle=LeftShoulder l_upperarm=LeftArm l_forearm=LeftForeArm l_hand=LeftHand "
              "l_hand_tip=LeftHandMiddle1 l_thumb=LeftHandThumb1 l_uptwist=LeftArmTwist l_foretwist=LeftForeArmTwist",
    "suffix": "pelvis=pelvis l_thigh=thigh_L l_shin=calf_L l_foot=foot_L spine=spine_01 chest=spine_02 "
              "neck=neck_01 head=head l_clavicle=clavicle_L l_upperarm=upperarm_L l_forearm=lowerarm_L "
              "l_hand=hand_L l_hand_tip=middle_01_L l_thumb=thumb_01_L l_uptwist=upperarm_twist_01_L "
              "l_foretwist=lowerarm_twist_01_L",
    "dotted": "pelvis=Root l_thigh=Thigh.L l_shin=Shin.L l_foot=Foot.L spine=Spine chest=Chest neck=Neck head=Head "
              "l_clavicle=Clavicle.L l_upperarm=Humerus.L l_forearm=Elbow.L l_hand=Wrist.L l_hand_tip=Finger.L "
              "l_thumb=Thumb.L l_uptwist=HumerusTwist.L l_foretwist=ForearmTwist.L",
    # OptiTrack Motive (LUArm / LFArm: no side word a name parser could split off safely)
    "motive": "pelvis=Hips l_thigh=LThigh l_shin=LShin l_foot=LFoot spine=Ab chest=Chest neck=Neck head=Head "
              "l_clavicle=LShoulder l_upperarm=LUArm l_forearm=LFArm l_hand=LHand l_hand_tip=LHandMiddle1 "
              "l_thumb=LThumb1 l_uptwist=LUArmTwist l_foretwist=LFArmTwist",
    # 3ds Max Biped: a rig prefix on every joint, Finger0 is the thumb (no name says so)
    "biped": "pelvis=Bip01_Pelvis l_thigh=Bip01_L_Thigh l_shin=Bip01_L_Calf l_foot=Bip01_L_Foot spine=Bip01_Spine "
             "chest=Bip01_Spine1 neck=Bip01_Neck head=Bip01_Head l_clavicle=Bip01_L_Clavicle "
             "l_upperarm=Bip01_L_UpperArm l_forearm=Bip01_L_Forearm l_hand=Bip01_L_Hand "
             "l_hand_tip=Bip01_L_Finger2 l_thumb=Bip01_L_Finger0 l_uptwist=Bip01_L_UpArmTwist "
             "l_foretwist=Bip01_L_ForeTwist",
    # no name says upper arm or elbow: geometry must find them
    "numbered": "pelvis=Hips l_thigh=LeftUpLeg l_shin=LeftLeg l_foot=LeftFoot spine=Spine chest=Chest neck=Neck "
                "head=Head l_clavicle=LeftCollar l_upperarm=LeftJ1 l_forearm=LeftJ2 l_hand=LeftHand "
                "l_hand_tip=LeftFingers l_thumb=LeftThumb l_uptwist=LeftJ1Twist l_foretwist=LeftJ2Twist",
}
_SWAPS = [("Left", "Right"), ("_L", "_R"), (".L", ".R"), ("l_", "r_"), ("L", "R")]


def _rename(naming: str | None):
    if naming is None:
        return lambda n: n
    left = _names(_NAMINGS[naming])

    def f(n: str) -> str:
        if n in left:
            return left[n]
        if n.startswith("r_") and "l_" + n[2:] in left:
            out = left["l_" + n[2:]]
            for a, b in _SWAPS:
                if a in out:
                    return out.replace(a, b, 1) if a != "l_" else "r_" + out[2:]
            return out
        return n
    return f


VARIANTS = {  # name -> keyword arguments of `convention_variant`
    "motionc": {},
    "mixamo": {"naming": "mixamo"},
    "xsens": {"naming": "xsens"},
    "lafan1": {"naming": "lafan1", "fingers": False},
    "suffix": {"naming": "suffix"},
    "dotted": {"naming": "dotted"},
    "local_x": {"naming": "lafan1", "local_x": True, "static_root": True, "six_channels": True},
    "z_up": {"naming": "xsens", "z_up": True},
    "twist": {"naming": "mixamo", "twist": True},
    "mm": {"naming": "suffix", "unit_scale": 10.0},
    "motive": {"naming": "motive"},
    "biped": {"naming": "biped", "twist": True},
    "numbered": {"naming": "numbered", "twist": True},
    "upper_body": {"naming": "mixamo", "legs": False},
    # bones along x towards each joint's first child: the pelvis's x points down a thigh, so the rest
    # pose's spine disagrees with the motion and the pelvis frame must come from frame 0
    "first_child_x": {"naming": "lafan1", "local_x": "first", "six_channels": True},
    "studio": {"naming": "lafan1", "fingers": False, "local_x": True, "static_root": True, "six_channels": True,
               "z_up": True, "twist": True, "unit_scale": 10.0},
}


def _axis_frame(d: np.ndarray) -> np.ndarray:
    """A rotation whose x axis is along d (y: the component of a fixed hint orthogonal to it)."""
    x = d / np.linalg.norm(d)
    hint = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    return _frame(x[None], hint[None])[0]


def convention_variant(clip, naming: str | None = None, fingers: bool = True, local_x: bool | str = False,
                       static_root: bool = False, six_channels: bool = False, z_up: bool = False,
                       twist: bool = False, unit_scale: float = 1.0, legs: bool = True) -> str:
    """BVH text of the same world motion as `clip` (a parsed motionc-convention clip) in another
    convention: renamed joints, no finger joints (the hands end in zero-length End Sites), bones
    along each joint's local x axis (the rest pose is then a straight line), a static root above the
    pelvis, 6 channels on every joint (positions = the OFFSET), Z-up, twist joints inside the upper
    arm and forearm (rotating about the bone, so positions stay), another length unit, no legs."""
    from motionc.sources.bvh import Skeleton, format_bvh, forward_kinematics

    sk = clip.skeleton
    g = forward_kinematics(clip, 1.0)
    F = clip.n_frames
    t = np.arange(F) * clip.frame_time
    name = _rename(naming)
    W = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]) if z_up else np.eye(3)
    finger = {"l_hand_tip", "l_thumb", "r_hand_tip", "r_thumb"}
    nodes: list[dict] = []  # name, parent (node index), R (F,3,3) and p (F,3) world, original units
    if static_root:
        nodes.append({"name": "Reference", "parent": -1, "R": np.broadcast_to(np.eye(3), (F, 3, 3)),
                      "p": np.zeros((F, 3)), "static": True})
    index: dict[int, int] = {}
    for j, n in enumerate(sk.names):
        base = n[:-4] if n.endswith(".end") else n
        par = int(sk.parents[j])
        if not fingers and (base in finger or (par >= 0 and sk.names[par] in finger)):
            continue
        if not legs and base[2:] in ("thigh", "shin", "foot"):
            continue
        pn = index.get(par, 0 if static_root else -1) if par >= 0 else (0 if static_root else -1)
        if twist and base in ("l_hand", "r_hand", "l_forearm", "r_forearm") and not n.endswith(".end"):
            seg = base.replace("hand", "forearm") if "hand" in base else base.replace("forearm", "upperarm")
            tw = f"{base[:2]}{'foretwist' if 'hand' in base else 'uptwist'}"
            Rp, pp = g.R_joint[par], g.p_joint[par]
            axis = sk.offsets[j] / np.linalg.norm(sk.offsets[j])
            ang = 0.3 + 0.4 * np.sin(2 * np.pi * 0.3 * t)
            assert sk.names[par] == seg
            nodes.append({"name": name(tw), "parent": pn, "R": Rp @ so3_exp(axis[None] * ang[:, None]),
                          "p": pp + 0.5 * (g.p_joint[j] - pp)})
            pn = len(nodes) - 1
        nodes.append({"name": name(base) + (".end" if n.endswith(".end") else ""), "parent": pn,
                      "R": g.R_joint[j], "p": g.p_joint[j], "end": n.endswith(".end")})
        index[j] = len(nodes) - 1
        if not fingers and base in ("l_hand", "r_hand") and not n.endswith(".end"):
            nodes.append({"name": name(base) + ".end", "parent": len(nodes) - 1, "R": g.R_joint[j],
                          "p": g.p_joint[j], "end": True})
    kids = [[k for k, m in enumerate(nodes) if m["parent"] == i] for i in range(len(nodes))]

    def count(i):
        return 1 + sum(count(k) for k in kids[i])

    C = []
    for i, m in enumerate(nodes):
        main = (kids[i][0] if local_x == "first" else max(kids[i], key=count)) if kids[i] else None
        if local_x and main is not None and not m.get("static"):
            d = m["R"][0].T @ (nodes[main]["p"][0] - m["p"][0])
            C.append(_axis_frame(d) if np.linalg.norm(d) > 1e-9 else C[m["parent"]])
        elif local_x and m["parent"] >= 0:
            C.append(C[m["parent"]])
        else:
            C.append(np.eye(3) if m.get("static") else W.T)
    Rn = [W @ m["R"] @ C[i] for i, m in enumerate(nodes)]
    pn_ = [(m["p"] @ W.T) * unit_scale for m in nodes]
    offsets, channels, cols = [], [], []
    for i, m in enumerate(nodes):
        par = m["parent"]
        if par < 0:
            offsets.append(pn_[i][0].copy())
            Rl = Rn[i] if not m.get("static") else np.broadcast_to(np.eye(3), (F, 3, 3))
            order = _order(Rl)
            ch = ("Xposition", "Yposition", "Zposition") + tuple(f"{a}rotation" for a in order)
            cols += [pn_[i], euler(np.ascontiguousarray(Rl), order)]
        else:
            off = np.einsum("fba,fb->fa", Rn[par], pn_[i] - pn_[par])
            offsets.append(off[0])
            if m.get("end"):
                channels.append(())
                continue
            Rl = np.swapaxes(Rn[par], -1, -2) @ Rn[i]
            order = _order(Rl)
            rot = tuple(f"{a}rotation" for a in order)
            if six_channels:
                ch = ("Xposition", "Yposition", "Zposition") + rot
                cols += [np.broadcast_to(off[0], (F, 3)), euler(Rl, order)]
            else:
                ch = rot
                cols.append(euler(Rl, order))
        channels.append(ch)
    starts = np.cumsum([0] + [len(c) for c in channels])[:-1]
    skel = Skeleton(tuple(m["name"] for m in nodes), np.array([m["parent"] for m in nodes]), np.array(offsets),
                    tuple(channels), starts.astype(int))
    return format_bvh(skel, np.concatenate(cols, axis=1), clip.frame_time)


def _order(R: np.ndarray) -> str:
    """The Euler order whose middle angle stays furthest from +-90 degrees (gimbal lock) over all
    frames of the local rotations R (F, 3, 3)."""
    best, margin = "ZXY", -1.0
    for order in ("ZXY", "ZYX", "XYZ", "XZY", "YXZ", "YZX"):
        i, k = "XYZ".index(order[0]), "XYZ".index(order[2])
        m = float(1.0 - np.abs(R[..., i, k]).max())
        if m > margin + 1e-9:
            best, margin = order, m
    return best


def so3_exp(w: np.ndarray) -> np.ndarray:
    from motionc import so3

    return so3.exp(w)
