"""Automatic role detection: one motion in many conventions gives the same keypoints and targets."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from motionc import mocapgen, so3
from motionc.errors import MotioncError
from motionc.retarget import retarget, robot_workspace
from motionc.sources.bvh import format_bvh, read_bvh
from motionc.sources.keypoints import SIDES, detect_joint_map, infer_scale, load_joint_map, operator_keypoints
from motionc.sources.roles import classify_names, detect_roles, load_vocabulary, tokens

from conftest import SHARED_CLIPS


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("conv")
    p = d / "motionc.bvh"
    p.write_text(mocapgen.generate("box_lift", fps=30.0))
    c = read_bvh(p)
    m = detect_joint_map(c)
    assert m.name == "motionc"
    kp, _ = operator_keypoints(c, m, infer_scale(c, m)[0])
    return d, c, kp


def _variant(d, clip, name):
    p = d / f"{name}.bvh"
    p.write_text(mocapgen.convention_variant(clip, **mocapgen.VARIANTS[name]))
    return read_bvh(p)


def _diff(kp, ref):
    pos = max(float(np.abs(getattr(kp, k)[s] - getattr(ref, k)[s]).max()) for s in SIDES
              for k in ("wrist_pos", "elbow_pos"))
    rot = max(float(so3.angle_between(kp.wrist_rot[s], ref.wrist_rot[s]).max()) for s in SIDES)
    return pos, rot


@pytest.mark.parametrize("name", [v for v in mocapgen.VARIANTS if v != "motionc"])
def test_variant_detected_same_keypoints(reference, name):
    d, clip, ref = reference
    c = _variant(d, clip, name)
    m = detect_joint_map(c)
    assert m.name == "auto" and m.why  # no built-in map fits: detected, with reasons
    scale, unit = infer_scale(c, m)
    assert unit == ("mm" if mocapgen.VARIANTS[name].get("unit_scale") == 10.0 else "cm")
    kp, _ = operator_keypoints(c, m, scale)
    np.testing.assert_array_equal(kp.frames, ref.frames)
    pos, rot = _diff(kp, ref)
    assert pos < 1e-6 and rot < 1e-6, (name, pos, rot)


def test_variants_give_same_targets(reference, ruina):
    d, clip, ref = reference
    ws = robot_workspace(ruina)
    t0 = retarget(ref, ruina, ws)
    for name in ("lafan1", "studio", "twist", "z_up"):
        c = _variant(d, clip, name)
        m = detect_joint_map(c)
        t = retarget(operator_keypoints(c, m, infer_scale(c, m)[0])[0], ruina, ws)
        for s in SIDES:
            assert np.abs(t.wrist_pos[s] - t0.wrist_pos[s]).max() < 1e-6
            assert np.abs(t.elbow_pos[s] - t0.elbow_pos[s]).max() < 1e-6
            assert so3.angle_between(t.wrist_rot[s], t0.wrist_rot[s]).max() < 1e-6


def test_variant_rest_poses_are_what_they_claim(reference):
    """The studio variant's rest pose really is degenerate (all bones along x) and its root static."""
    d, clip, _ = reference
    c = _variant(d, clip, "studio")
    sk = c.skeleton
    assert sk.names[0] == "Reference" and np.all(c.motion[:, :6] == 0)
    assert all(len(ch) == 6 for ch in sk.channels if ch)
    inner = [j for j in range(1, len(sk.names)) if sk.parents[j] > 0 and np.linalg.norm(sk.offsets[j]) > 1e-9
             and not sk.names[j].endswith(".end")]
    assert all(abs(sk.offsets[j][1]) < 1e-9 and abs(sk.offsets[j][2]) < 1e-9 for j in inner
               if len([k for k in range(len(sk.names)) if sk.parents[k] == sk.parents[j]]) == 1)
    m = detect_joint_map(c)
    # the rest pose is a line: sides and finger-less hands from frame 0; its pelvis geometry (hip
    # offsets, the spine straight along the bones) agrees with frame 0's, so it defines the pelvis frame
    assert (m.reference, m.hand_reference, m.joints["pelvis"]) == (None, 0, "Hips")


def test_rest_pose_spine_that_disagrees_with_the_motion(reference):
    d, clip, _ = reference
    m = detect_joint_map(_variant(d, clip, "first_child_x"))
    assert (m.reference, m.hand_reference) == (0, 0)
    assert any("does not agree" in w for w in m.why)


def test_mirrored_names_lose_to_geometry(reference):
    """Side comes from the body: swapping every Left/Right in the names changes nothing."""
    d, clip, ref = reference
    text = mocapgen.convention_variant(clip, **mocapgen.VARIANTS["lafan1"])
    text = text.replace("Left", "TMP").replace("Right", "Left").replace("TMP", "Right")
    p = d / "mirrored.bvh"
    p.write_text(text)
    c = read_bvh(p)
    m = detect_joint_map(c)
    assert m.joints["left_wrist"] == "RightHand"
    assert any("geometry wins" in w for w in m.why)
    pos, rot = _diff(operator_keypoints(c, m, infer_scale(c, m)[0])[0], ref)
    assert pos < 1e-6 and rot < 1e-6


@pytest.mark.parametrize("name", SHARED_CLIPS)
def test_detection_agrees_with_builtin_maps(shared, name):
    """On the shared clips the detector, without the maps, finds every arm, leg, pelvis and neck joint
    the hand-written maps name."""
    c = read_bvh(shared / "mocap" / name)
    m = detect_joint_map(c)
    joints, reference, hand_reference, why = detect_roles(c)
    for role in ("pelvis", "neck", "left_hip", "right_hip") + tuple(
            f"{s}_{k}" for s in SIDES for k in ("shoulder", "elbow", "wrist", "hand", "hand_tip")):
        assert joints[role] == m.joints[role], role
    # and the same keypoints (the thumb side may be another point of the same line)
    auto = replace(m, name="auto", joints=joints, reference=reference, hand_reference=hand_reference)
    c = replace(c, motion=c.motion[:300])
    scale = infer_scale(c, m)[0]
    pos, rot = _diff(operator_keypoints(c, auto, scale)[0], operator_keypoints(c, m, scale)[0])
    assert pos < 1e-9 and rot < 1e-9, (pos, rot)


def test_cmu_2010_finger_names(shared, tmp_path):
    """The MotionBuilder-friendly file with `LeftHandIndex1` for `LFingers` (the 2010 conversion): no
    built-in map fits, the detector finds the same joints, the keypoints are the same."""
    c = read_bvh(shared / "mocap" / "cmu_mb_01_01.bvh")
    ren = {"LFingers": "LeftHandIndex1", "RFingers": "RightHandIndex1", "LFingers.end": "LeftHandIndex1.end",
           "RFingers.end": "RightHandIndex1.end"}
    sk = replace(c.skeleton, names=tuple(ren.get(n, n) for n in c.skeleton.names))
    p = tmp_path / "mb2010.bvh"
    p.write_text(format_bvh(sk, c.motion[:200], c.frame_time))
    c2 = read_bvh(p)
    m2 = detect_joint_map(c2)
    assert m2.name == "auto"
    m = detect_joint_map(c)
    s = infer_scale(c, m)[0]
    assert infer_scale(c2, m2)[0] == s
    ref = operator_keypoints(replace(c, motion=c.motion[:200]), m, s)[0]
    pos, rot = _diff(operator_keypoints(c2, m2, s)[0], ref)
    assert pos < 1e-9 and rot < 1e-9


def test_zero_length_hand_tip_in_a_joint_map(reference, tmp_path):
    """A hand-written map whose hand tip is a zero-length End Site: the forearm gives the hand frame
    (was: 'degenerate geometry')."""
    d, clip, ref = reference
    c = _variant(d, clip, "lafan1")
    lines = ['name = "studio"', "[joints]", 'pelvis = "Hips"', 'left_hip = "LeftUpLeg"', 'right_hip = "RightUpLeg"',
             'neck = "Neck"']
    for s, S in (("left", "Left"), ("right", "Right")):
        lines += [f'{s}_shoulder = "{S}Arm"', f'{s}_elbow = "{S}ForeArm"', f'{s}_wrist = "{S}Hand"',
                  f'{s}_hand = "{S}Hand"', f'{s}_hand_tip = "{S}Hand.end"', f'{s}_hand_radial = "{S}Hand.end"']
    p = tmp_path / "studio.toml"
    p.write_text("\n".join(lines) + "\n")
    m = load_joint_map(p)
    kp, notes = operator_keypoints(c, m, infer_scale(c, m)[0])
    assert any("no finger geometry" in n for n in notes)
    pos, rot = _diff(kp, ref)
    assert pos < 1e-6 and rot < 1e-6


def test_not_a_humanoid(tmp_path):
    text = """HIERARCHY
ROOT base
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT link1
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT gripper
    {
      OFFSET 0 10 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 5 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.01
0 0 0 0 0 0 0 0 0 0 0 0
0 0 0 0 0 0 0 0 0 0 0 0
"""
    p = tmp_path / "arm.bvh"
    p.write_text(text)
    with pytest.raises(MotioncError, match="missing roles left_wrist, right_wrist"):
        detect_joint_map(read_bvh(p))


@pytest.mark.parametrize("name, want", [
    ("mixamorig:LeftForeArm", ["mixamorig", "left", "fore", "arm"]),
    ("CC_Base_L_Upperarm", ["cc", "base", "l", "upperarm"]),
    ("hand.L", ["hand", "l"]), ("lhand", ["l", "hand"]), ("LThumb", ["l", "thumb"]),
    ("RightHandIndex1", ["right", "hand", "index", "1"]), ("Lft_Elbow", ["lft", "elbow"]),
])
def test_tokens(name, want):
    assert tokens(name, load_vocabulary()) == want


def test_classes_drop_namespaces():
    v = load_vocabulary()
    names = ("mixamorig:Hips", "mixamorig:LeftArm", "mixamorig:LeftForeArm", "mixamorig:LeftForeArmTwist",
             "mixamorig:LeftShoulder", "mixamorig:RightHand")
    info = classify_names(names, v)
    assert [i.cls for i in info] == ["pelvis", "upper_arm", "forearm", "twist", "shoulder", "hand"]
    assert [i.side for i in info] == [None, "left", "left", "left", "left", "right"]


def _cli(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "motionc.cli", *map(str, args)], capture_output=True, text=True)


def test_skeleton_command(reference, tmp_path):
    d, clip, _ = reference
    _variant(d, clip, "studio")
    r = _cli("skeleton", d / "studio.bvh")
    assert r.returncode == 0, r.stderr
    for want in ("auto (detected", "mm (0.001 m per unit", "30 fps", "left_wrist        LeftHand",
                 "frame 0 (left/right", "why: left/right from the body", "no finger geometry"):
        assert want in r.stdout, want
    p = tmp_path / "robot_arm.bvh"
    p.write_text(mocapgen.generate("box_lift", fps=30.0, duration=1.0).replace("_hand", "_paw"))
    r = _cli("skeleton", p)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "missing roles left_wrist, right_wrist" in r.stderr


def test_random_skeletons_fail_cleanly(reference):
    """Random trees and damaged humanoids: detection either works or raises MotioncError, never
    anything else (seeded)."""
    import random

    from motionc.sources.bvh import Clip, Skeleton

    _, base, _ = reference
    words = ["Left", "Right", "Hand", "Arm", "ForeArm", "Hips", "UpLeg", "Neck", "Spine", "Twist", "Thumb", "L_",
             "_R", "Foot", "x"]
    rng = random.Random(1)
    outcomes = {"ok": 0, "refused": 0}
    for it in range(300):
        if it % 2:
            J = rng.randint(1, 40)
            parents = np.array([-1] + [rng.randrange(0, j) for j in range(1, J)])
            names = tuple(f"{''.join(rng.choice(words) for _ in range(rng.randint(1, 3)))}{j}" for j in range(J))
            off = np.array([[rng.choice([0, rng.uniform(-30, 30)]) for _ in range(3)] for _ in range(J)])
            sk = Skeleton(names, parents, off, tuple(("Zrotation", "Xrotation", "Yrotation") for _ in range(J)),
                          np.arange(J) * 3)
            motion = np.array([[rng.uniform(-90, 90) for _ in range(3 * J)] for _ in range(3)])
        else:
            s0 = base.skeleton
            names, off = list(s0.names), s0.offsets.copy()
            for _ in range(rng.randint(1, 4)):
                k, op = rng.randrange(len(names)), rng.random()
                if op < 0.4:
                    names[k] = rng.choice(words) + str(k)
                elif op < 0.7:
                    off[k] = 0
                else:
                    off[k] = -off[k]
            sk = replace(s0, names=tuple(names), offsets=off)
            motion = base.motion[:5]
        c = Clip(base.path, "", sk, motion, 0.01, 1)
        try:
            m = detect_joint_map(c)
            operator_keypoints(c, m, infer_scale(c, m)[0])
            outcomes["ok"] += 1
        except MotioncError:
            outcomes["refused"] += 1
    assert outcomes["ok"] > 50 and outcomes["refused"] > 50, outcomes
