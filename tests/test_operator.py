"""Keypoints: joint maps as data, units, convention independence, the CMU rest-pose frame."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from motionc import so3
from motionc.errors import MotioncError
from motionc.retarget import retarget, robot_workspace
from motionc.sources.bvh import Clip, Skeleton, format_bvh, forward_kinematics, read_bvh
from motionc.sources.keypoints import SIDES, detect_joint_map, infer_scale, load_joint_map, operator_keypoints

from conftest import SHARED_CLIPS

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("name, convention, unit", [
    ("cmu_mb_01_01.bvh", "cmu-motionbuilder", "cmu"), ("cmu_max_131_03.bvh", "cmu-3dsmax", "cmu"),
    ("cmu_iclone_006_15.bvh", "cc-base", "cm"),
])
def test_detects_convention_and_units(shared, name, convention, unit):
    c = read_bvh(shared / "mocap" / name)
    m = detect_joint_map(c)
    assert m.name == convention
    assert infer_scale(c, m)[1] == unit


def test_sample_clip_convention():
    c = read_bvh(ROOT / "mocap" / "box_lift.bvh")
    m = detect_joint_map(c)
    assert (m.name, infer_scale(c, m)[1]) == ("motionc", "cm")


def _rewrite_scaled(clip: Clip, scale: float) -> tuple[Skeleton, np.ndarray]:
    sk = clip.skeleton
    motion = clip.motion.copy()
    for j, ch in enumerate(sk.channels):
        for k, c in enumerate(ch):
            if c.endswith("position"):
                motion[:, sk.channel_start[j] + k] *= scale
    return replace(sk, offsets=sk.offsets * scale), motion


@pytest.mark.parametrize("name", SHARED_CLIPS)
def test_same_clip_in_metres_gives_same_targets(shared, ruina, tmp_path, name):
    c = read_bvh(shared / "mocap" / name)
    m = detect_joint_map(c)
    scale, _ = infer_scale(c, m)
    sk, motion = _rewrite_scaled(c, scale)
    p = tmp_path / "metres.bvh"
    p.write_text(format_bvh(sk, motion, c.frame_time))
    c2 = read_bvh(p)
    m2 = detect_joint_map(c2)
    s2, unit2 = infer_scale(c2, m2)
    assert unit2 == "m" and s2 == 1.0
    ws = robot_workspace(ruina)
    k1, _ = operator_keypoints(c, m, scale)
    k2, _ = operator_keypoints(c2, m2, s2)
    t1, t2 = retarget(k1, ruina, ws), retarget(k2, ruina, ws)
    for s in SIDES:
        assert np.abs(t1.wrist_pos[s] - t2.wrist_pos[s]).max() < 1e-6
        assert np.abs(t1.elbow_pos[s] - t2.elbow_pos[s]).max() < 1e-6
        assert np.abs(t1.wrist_rot[s] - t2.wrist_rot[s]).max() < 1e-6


def _reexpress(clip: Clip, jmap, rng) -> tuple[Skeleton, np.ndarray]:
    """The same physical motion in another convention: every joint gets new local axes (so a new
    rest pose for the arms), new rotation orders, and the world is turned Y-up -> Z-up.

    With a constant rotation C_j per joint, R'_world = R_world C_j, OFFSET'_j = C_parent^T OFFSET_j and
    R'_local = C_parent^T R_local C_j keep every joint's world position. The torso chain shares one C
    (a convention's rest pose stands upright), and so does each hand with its fingers (the hand's
    rest geometry is rigid); upper arms, forearms and clavicles each get their own.
    """
    sk = clip.skeleton
    g = forward_kinematics(clip)
    J = len(sk.names)
    names = sk.names
    arm_roles = [f"{s}_{r}" for s in SIDES for r in ("shoulder", "elbow")]
    arm_joints = {jmap.joints[r] for r in arm_roles}
    hand_root = {jmap.joints[f"{s}_wrist"]: s for s in SIDES}

    def rand_rot():
        return so3.exp(rng.normal(size=3) * 1.2)

    C_torso = rand_rot()
    C = [C_torso] * J
    hand_C = {s: rand_rot() for s in SIDES}
    for j in range(J):
        p = sk.parents[j]
        if names[j] in hand_root:
            C[j] = hand_C[hand_root[names[j]]]
        elif p >= 0 and any(C[p] is hand_C[s] for s in SIDES):
            C[j] = C[p]
        elif names[j] in arm_joints or (p >= 0 and sk.parents[p] >= 0 and "Collar" in names[j]):
            C[j] = rand_rot()
        elif p >= 0 and C[p] is not C_torso and not names[j].endswith(".end"):
            C[j] = C[p]
    W = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # Y-up -> Z-up
    offsets = sk.offsets.copy()
    orders = ["XYZ", "YZX", "ZYX", "XZY", "YXZ", "ZXY"]
    channels, cols = [], []
    for j in range(J):
        p = sk.parents[j]
        offsets[j] = (C[p].T if p >= 0 else W) @ sk.offsets[j] if p >= 0 else np.zeros(3)
        if names[j].endswith(".end"):
            channels.append(())
            continue
        Rw = (W @ g.R[:, j]) @ C[j]
        if p < 0:
            Rl = Rw
            order = orders[j % 6]
            channels.append(("Xposition", "Yposition", "Zposition") + tuple(f"{a}rotation" for a in order))
            cols += [(W @ g.p[:, j].T).T, so3.euler(Rl, order)]
        else:
            Rl = np.swapaxes((W @ g.R[:, p]) @ C[p], -1, -2) @ Rw
            order = orders[j % 6]
            channels.append(tuple(f"{a}rotation" for a in order))
            cols.append(so3.euler(Rl, order))
    starts = np.cumsum([0] + [len(c) for c in channels])[:-1]
    return Skeleton(sk.names, sk.parents, offsets, tuple(channels), starts), np.concatenate(cols, axis=1)


@pytest.mark.parametrize("name", ["cmu_mb_01_01.bvh", "cmu_iclone_006_15.bvh"])
def test_same_motion_in_another_convention_gives_same_keypoints(shared, tmp_path, name):
    c = read_bvh(shared / "mocap" / name)
    c = replace(c, motion=c.motion[1:400])
    m = detect_joint_map(c)
    scale, _ = infer_scale(c, m)
    sk2, motion2 = _reexpress(c, m, np.random.default_rng(7))
    p = tmp_path / "other.bvh"
    p.write_text(format_bvh(sk2, motion2, c.frame_time))
    c2 = read_bvh(p)
    # the re-expressed clip must really differ in its local data
    assert np.abs(c2.motion[:, 6:] - c.motion[:, 6:]).max() > 10
    k1, _ = operator_keypoints(c, m, scale)
    k2, _ = operator_keypoints(c2, m, scale)
    for s in SIDES:
        for a, b in ((k1.wrist_pos[s], k2.wrist_pos[s]), (k1.elbow_pos[s], k2.elbow_pos[s]),
                     (k1.wrist_rot[s], k2.wrist_rot[s])):
            assert np.abs(a - b).max() < 1e-9


def test_rest_pose_frame_is_dropped(shared):
    c = read_bvh(shared / "mocap" / "cmu_mb_01_01.bvh")
    m = detect_joint_map(c)
    k, notes = operator_keypoints(c, m, infer_scale(c, m)[0])
    assert k.frames[0] == 1 and len(k.frames) == c.n_frames - 1
    assert any("frame 0" in n for n in notes)
    # the 3dsMax-friendly conversion starts with captured data: nothing is dropped
    c = read_bvh(shared / "mocap" / "cmu_max_131_03.bvh")
    m = detect_joint_map(c)
    k, notes = operator_keypoints(c, m, infer_scale(c, m)[0])
    assert k.frames[0] == 0 and not notes


def test_units_option():
    c = read_bvh(ROOT / "mocap" / "box_lift.bvh")
    m = detect_joint_map(c)
    assert infer_scale(c, m, "cm") == (0.01, "cm")
    assert infer_scale(c, m, "0.02")[0] == 0.02
    for bad in ("furlong", "-1", "0", "nan", "mm", "1000"):  # the last two: absurd arm lengths
        with pytest.raises(MotioncError):
            infer_scale(c, m, bad)


def test_skeleton_without_arms(tmp_path):
    """An unknown upper-arm name is found from the chain (the elbow's parent, not the clavicle); a
    skeleton with no hand or wrist joints is no humanoid: the missing roles are named."""
    text = (ROOT / "mocap" / "box_lift.bvh").read_text()
    p = tmp_path / "renamed.bvh"
    p.write_text(text.replace("l_upperarm", "l_something").replace("r_upperarm", "r_something"))
    m = detect_joint_map(read_bvh(p))
    assert (m.name, m.joints["left_shoulder"], m.joints["right_shoulder"]) == ("auto", "l_something", "r_something")
    p.write_text(text.replace("l_hand", "l_paw").replace("r_hand", "r_paw"))
    with pytest.raises(MotioncError, match="missing roles left_wrist, right_wrist"):
        detect_joint_map(read_bvh(p))


def test_user_joint_map(tmp_path):
    text = (ROOT / "mocap" / "box_lift.bvh").read_text().replace("l_forearm", "LeftLowerArm")
    p = tmp_path / "renamed.bvh"
    p.write_text(text)
    src = (ROOT / "motionc" / "sources" / "skeletons" / "motionc.toml").read_text()
    jm = tmp_path / "map.toml"
    jm.write_text(src.replace('left_elbow = "l_forearm"', 'left_elbow = "LeftLowerArm"').replace("detect", "# detect"))
    c = read_bvh(p)
    m = load_joint_map(jm)
    k, _ = operator_keypoints(c, m, 0.01)
    ref = read_bvh(ROOT / "mocap" / "box_lift.bvh")
    k0, _ = operator_keypoints(ref, detect_joint_map(ref), 0.01)
    np.testing.assert_allclose(k.elbow_pos["left"], k0.elbow_pos["left"])
    bad = tmp_path / "bad.toml"
    bad.write_text("[joints]\npelvis = 'x'\n")
    with pytest.raises(MotioncError, match="lacks"):
        load_joint_map(bad)


BASELINE = Path(__file__).parent / "data" / "main_keypoints_baseline.json"


def _baseline_cases():
    import json

    return sorted(json.loads(BASELINE.read_text()).items())


@pytest.mark.parametrize("name, want", _baseline_cases(), ids=lambda x: x if isinstance(x, str) else "")
def test_keypoints_and_targets_unchanged(shared, ruina, name, want):
    """Clips that compiled before automatic detection give the same keypoints and targets: samples
    and means computed with the code of main before issue 14 (tests/data, derived numbers only)."""
    path = (shared / "mocap" / name) if name.startswith("cmu_") else ROOT / "mocap" / name
    c = read_bvh(path)
    assert c.sha256 == want["sha256"]
    m = detect_joint_map(c)
    scale, unit = infer_scale(c, m)
    assert (m.name, unit, scale) == (want["joint_map"], want["units"], want["scale"])
    kp, notes = operator_keypoints(c, m, scale)
    assert [int(kp.frames[0]), len(kp.frames)] == want["frames"] and notes == want["notes"]
    # the baseline predates issue 18: compare with the paper's box clamp and scales (no reachable volume, no fit)
    from dataclasses import replace

    box = replace(ruina, config=replace(ruina.config, retarget=replace(ruina.config.retarget, reachable_volume=False,
                                                                   fit_scales=False)))
    t = retarget(kp, box, robot_workspace(box))
    idx = want["samples"]
    for s in SIDES:
        assert kp.upper_arm[s] == want[f"{s}_upper_arm"] and kp.forearm[s] == want[f"{s}_forearm"]
        for k, arr in (("kp_wrist_pos", kp.wrist_pos), ("kp_elbow_pos", kp.elbow_pos), ("kp_wrist_rot", kp.wrist_rot),
                       ("kp_shoulder_pos", kp.shoulder_pos), ("t_wrist_pos", t.wrist_pos),
                       ("t_elbow_pos", t.elbow_pos), ("t_wrist_rot", t.wrist_rot)):
            a = arr[s].reshape(len(kp.frames), -1)
            np.testing.assert_allclose(a[idx], want[f"{s}_{k}"], rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.mean(axis=0), want[f"{s}_{k}_mean"], rtol=0, atol=1e-12)
    assert [int(t.clamped.sum()), int(t.rate_limited.sum()), int(t.bend_limited.sum())] == \
        [want["t_clamped"], want["t_rate_limited"], want["t_bend_limited"]]


@pytest.mark.parametrize("edits, match", [
    ([('left_elbow = "l_forearm"', 'left_elbow = "l_forarm"')], "lacks joints.*left_elbow=l_forarm"),
    ([('left_elbow = "l_forearm"', 'left_elbow = "X"'), ('left_wrist = "l_hand"', 'left_wrist = "l_forearm"'),
      ('left_hand = "l_hand"', 'left_hand = "l_forearm"'), ('left_elbow = "X"', 'left_elbow = "l_hand"')],
     "left_wrist=l_forearm is not below left_elbow=l_hand"),
])
def test_a_joint_map_with_a_typo_or_roles_out_of_order_is_one_line(tmp_path, edits, match):
    """An arm role naming no joint of the skeleton, or an elbow below its wrist: one line naming the
    clip, exit 2 - before the units are inferred (which used to crash on the missing name)."""
    src = (ROOT / "motionc" / "sources" / "skeletons" / "motionc.toml").read_text()
    for old, new in edits:
        assert old in src
        src = src.replace(old, new)
    jm = tmp_path / "map.toml"
    jm.write_text(src.replace("detect", "# detect"))
    c = read_bvh(ROOT / "mocap" / "box_lift.bvh")
    with pytest.raises(MotioncError, match=match):
        infer_scale(c, load_joint_map(jm))
    out = tmp_path / "x.h5"
    p = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(ROOT / "mocap" / "box_lift.bvh"),
                        "--joint-map", str(jm), "-o", str(out)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "box_lift.bvh" in p.stderr, p.stderr
    assert not out.exists()


@pytest.mark.parametrize("swap", ["arms", "hips"])
def test_a_joint_map_with_left_and_right_swapped_is_one_line(tmp_path, swap):
    """Left and right roles swapped for the arms only (or the hips only) put each shoulder on the other
    hip's side: refused in one line naming the clip, exit 2, no output (it used to retarget the left arm
    onto the robot's right from behind)."""
    src = (ROOT / "motionc" / "sources" / "skeletons" / "motionc.toml").read_text()
    lines = []
    for line in src.splitlines():
        key = line.split("=")[0].strip()
        is_arm = key.startswith(("left_", "right_")) and not key.endswith("_hip")
        if (swap == "arms" and is_arm) or (swap == "hips" and key.endswith("_hip")):
            a, b = line.split("=")
            b = b.replace('"l_', '"X_').replace('"r_', '"l_').replace('"X_', '"r_')
            line = f"{a}={b}"
        lines.append(line)
    jm = tmp_path / "map.toml"
    jm.write_text("\n".join(lines).replace("detect", "# detect"))
    assert jm.read_text() != src.replace("detect", "# detect")
    c = read_bvh(ROOT / "mocap" / "box_lift.bvh")
    m = load_joint_map(jm)
    with pytest.raises(MotioncError, match="left_shoulder=.* right side of the pelvis .*swapped"):
        operator_keypoints(c, m, infer_scale(c, m)[0])
    out = tmp_path / "x.h5"
    p = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(ROOT / "mocap" / "box_lift.bvh"),
                        "--joint-map", str(jm), "-o", str(out)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "box_lift.bvh" in p.stderr, p.stderr
    assert "swapped" in p.stderr and not out.exists()


@pytest.mark.parametrize("name", ["box_lift.bvh", *SHARED_CLIPS])
def test_keypoints_in_frame_chunks_equal_the_whole_clip(request, monkeypatch, name):
    """`operator_keypoints` computes joint poses a chunk of frames at a time (memory O(chunk)): every
    keypoint is bit for bit what one chunk covering the whole clip gives, with a dropped rest frame
    (cmu_mb_01_01)."""
    from motionc.sources import keypoints as kpm

    root = Path(__file__).resolve().parent.parent
    path = root / "mocap" / name if name == "box_lift.bvh" else request.getfixturevalue("shared") / "mocap" / name
    c = read_bvh(path)
    m = detect_joint_map(c)
    scale = infer_scale(c, m)[0]
    monkeypatch.setattr(kpm, "KEYPOINT_CHUNK", 1 << 30)
    whole, n_whole = operator_keypoints(c, m, scale)
    monkeypatch.setattr(kpm, "KEYPOINT_CHUNK", 61)  # not a divisor of anything
    assert c.n_frames > 3 * 61
    part, n_part = operator_keypoints(c, m, scale)
    assert n_whole == n_part and np.array_equal(whole.frames, part.frames) and np.array_equal(whole.time, part.time)
    for k in ("wrist_pos", "wrist_rot", "elbow_pos", "shoulder_pos"):
        for s in SIDES:
            a, b = getattr(whole, k)[s], getattr(part, k)[s]
            assert a.shape == b.shape == (len(whole.frames),) + a.shape[1:] and np.array_equal(a, b), (k, s)
    if name == "cmu_mb_01_01.bvh":
        assert whole.frames[0] == 1


def test_a_joint_map_whose_neck_is_below_the_pelvis_is_one_line(tmp_path):
    """The neck mapped to a leg joint turns the pelvis frame upside down (shoulders below the pelvis):
    refused in one line naming the clip (it compiled the operator upside down)."""
    src = (ROOT / "motionc" / "sources" / "skeletons" / "motionc.toml").read_text()
    assert 'neck = "neck"' in src
    jm = tmp_path / "map.toml"
    jm.write_text(src.replace('neck = "neck"', 'neck = "l_shin"').replace("detect", "# detect"))
    c = read_bvh(ROOT / "mocap" / "box_lift.bvh")
    m = load_joint_map(jm)
    with pytest.raises(MotioncError, match="below the pelvis"):
        operator_keypoints(c, m, infer_scale(c, m)[0])


MIRROR_CASES = [("cmu_mb_01_01.bvh", "cmu_motionbuilder"), ("cmu_max_131_03.bvh", "cmu_3dsmax"),
                ("cmu_iclone_006_15.bvh", "cc_base"), ("box_lift.bvh", "motionc"), ("cross_chest.bvh", "motionc"),
                ("ellipse.bvh", "motionc")]


def _mirrored_map(tmp_path: Path, skeleton: str) -> Path:
    """The convention's joint map with every left_* and right_* role key swapped (a consistently
    mirrored skeleton: hips, shoulders, arms and hands all on the other side)."""
    src = (ROOT / "motionc" / "sources" / "skeletons" / f"{skeleton}.toml").read_text()
    out = []
    for line in src.splitlines():
        for a, b in (("left_", "right_"), ("right_", "left_")):
            if line.startswith(a):
                line = b + line[len(a):]
                break
        out.append(line)
    jm = tmp_path / f"{skeleton}.mirrored.toml"
    jm.write_text("\n".join(out).replace("detect", "# detect"))
    return jm


@pytest.mark.parametrize("name, skeleton", MIRROR_CASES)
def test_a_fully_mirrored_joint_map_is_one_line(request, tmp_path, name, skeleton):
    """Every left/right role swapped keeps the skeleton consistent (the shoulders on their own side of
    the hip line, `check_sides` passes) but turns the pelvis frame around (forward backwards): the
    feet show it (toes behind the ankles in that frame). The convention's own map is decided (not
    skipped) and passes; the mirrored one is refused in one line naming the clip, exit 2, no output."""
    from motionc.sources import keypoints as kpm

    path = ROOT / "mocap" / name if not name.startswith("cmu") else request.getfixturevalue("shared") / "mocap" / name
    c = read_bvh(path)
    good = load_joint_map(ROOT / "motionc" / "sources" / "skeletons" / f"{skeleton}.toml")
    decided = []
    orig = kpm.check_handedness

    def spy(*a):
        decided.append(orig(*a))
        return decided[-1]

    request.getfixturevalue("monkeypatch").setattr(kpm, "check_handedness", spy)
    operator_keypoints(c, good, infer_scale(c, good)[0])
    assert decided == [True]
    jm = _mirrored_map(tmp_path, skeleton)
    bad = load_joint_map(jm)
    assert bad.joints["left_hip"] == good.joints["right_hip"] and bad.joints["left_wrist"] == good.joints["right_wrist"]
    with pytest.raises(MotioncError, match="left and right are mirrored"):
        operator_keypoints(c, bad, infer_scale(c, bad)[0])
    out = tmp_path / "x.h5"
    p = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(path), "--joint-map", str(jm), "-o",
                        str(out)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and name in p.stderr, p.stderr
    assert "mirrored" in p.stderr and not out.exists()


def test_feet_undecidable_without_legs():
    """An upper-body map (the shoulders standing in for the hips) gives no feet: no decision."""
    from motionc.sources.keypoints import feet_joints

    c = read_bvh(ROOT / "mocap" / "box_lift.bvh")
    m = detect_joint_map(c)
    J = {r: c.skeleton.index(n) for r, n in m.joints.items()}
    assert feet_joints(c.skeleton.parents, c.skeleton.offsets, J) is not None
    J2 = {**J, "left_hip": J["left_shoulder"], "right_hip": J["right_shoulder"]}
    assert feet_joints(c.skeleton.parents, c.skeleton.offsets, J2) is None
