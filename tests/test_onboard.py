"""`motionc robot init`: configs from the model alone (shared robots and our own test humanoid)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from motionc.robot import load_robot
from motionc.robot.onboard import init_robot, words

HERE = Path(__file__).resolve().parent
TINY = HERE / "robots" / "tiny_humanoid" / "tiny_humanoid.xml"

# what ../shared/robots/README.md documents for each model: arm joints, elbow body, wrist body
SHARED_MODELS = {
    "unitree_h1_2/h1_2_handless_nomesh.xml": (
        [f"{{s}}_shoulder_{j}_joint" for j in ("pitch", "roll", "yaw")] + ["{s}_elbow_joint"]
        + [f"{{s}}_wrist_{j}_joint" for j in ("roll", "pitch", "yaw")], "{s}_elbow_link", "{s}_wrist_yaw_link"),
    "unitree_h1_2/h1_2_handless.urdf": (
        [f"{{s}}_shoulder_{j}_joint" for j in ("pitch", "roll", "yaw")] + ["{s}_elbow_joint"]
        + [f"{{s}}_wrist_{j}_joint" for j in ("roll", "pitch", "yaw")], "{s}_elbow_link", "{s}_wrist_yaw_link"),
    "rainbow_rby1/rby1a_1.2_nomesh.xml": ([f"{{s}}_arm_{i}" for i in range(7)], "link_{s}_arm_3", "link_{s}_arm_6"),
}


def _root_poses(robot, q):
    """Per side (shoulder, elbow, wrist) positions in the root frame, from Pinocchio."""
    m, d = robot.model, robot.model.createData()
    pin.framesForwardKinematics(m, d, q)
    oMr = d.oMf[m.getFrameId(robot.root_frame)]
    out = {}
    for s, a in robot.arms.items():
        out[s] = [oMr.actInv(d.oMf[m.getFrameId(f)]).translation
                  for f in (a.shoulder_frame, a.elbow_frame, a.wrist_frame)]
    return out


def _check_hanging(robot):
    """The calibration pose is inside the limits, elbows and wrists hang below the shoulders, the
    forearm points forward of down (the elbow flexes forward), left arm at +y."""
    q = robot.q_calibration
    assert np.all(q >= robot.limits.lower) and np.all(q <= robot.limits.upper)
    poses = _root_poses(robot, q)
    for s, (sh, el, wr) in poses.items():
        ue, fw = (el - sh) / np.linalg.norm(el - sh), (wr - el) / np.linalg.norm(wr - el)
        assert ue[2] < -0.9, (s, ue)  # within 26 degrees of straight down
        assert fw[2] < -0.9 and fw[0] > 0.0, (s, fw)
    assert poses["left"][0][1] > 0 > poses["right"][0][1]


def _check_collision(robot, cfg):
    """robot init's [collision]: on, pairs of written geoms, each pair an arm's distal geom against a
    fixed geom or the other arm's, all clear of d_safe in the calibration pose; the HQP builds them."""
    from motionc.robot.collision import clearance_function, load_collision

    col = cfg["collision"]
    assert col["enabled"] is True and col["pairs"]
    bodies = {g["name"]: g["body"] for g in col["geoms"]}
    assert {n for p in col["pairs"] for n in p} == set(bodies)
    moved = {s: {robot.model.frames[robot.model.getFrameId(bodies[n])].name for n in bodies
                 if any(robot.model.existJointName(j) and _moves(robot, j, bodies[n]) for j in robot.arms[s].joints)}
             for s in robot.arms}
    for a, b in col["pairs"]:
        ba, bb = bodies[a], bodies[b]
        assert ba in moved["left"] | moved["right"]  # the first of a pair is on an arm
        assert not (ba in moved["left"] and bb in moved["left"]) and not (ba in moved["right"] and bb in moved["right"])
    cc = load_collision(robot)
    assert clearance_function(robot, cc)(robot.q_calibration[None])[0] > 0


def _moves(robot, joint: str, body: str) -> bool:
    """Does `joint` move the frame `body` (Pinocchio: the joint is on the frame's path to the root)?"""
    m = robot.model
    j, target = m.getJointId(joint), m.frames[m.getFrameId(body)].parentJoint
    while target > 0:
        if target == j:
            return True
        target = m.parents[target]
    return False


@pytest.mark.parametrize("rel", sorted(SHARED_MODELS))
def test_init_shared_models(shared, tmp_path, rel):
    joints, elbow, wrist = SHARED_MODELS[rel]
    init_robot(shared / "robots" / rel, tmp_path)
    r = load_robot(tmp_path)
    for s in ("left", "right"):
        a = r.arms[s]
        assert list(a.joints) == [j.format(s=s) for j in joints]
        assert a.elbow_frame == elbow.format(s=s) and a.wrist_frame == wrist.format(s=s)
    _check_hanging(r)
    cfg = tomllib.loads((tmp_path / "robot.toml").read_text())
    # everything else is locked: the model's joints = arm joints + locked joints
    names = set(r.full_model.names[1:])
    assert names == set(r.joint_names) | set(cfg["locked"])
    # H1-2's wrist pitch ranges over 0.93 rad: wrist position first; RB-Y1's wrists: the paper's order
    assert cfg["retarget"]["project_orientation"] is True and r.config.retarget.project_orientation
    assert cfg["retarget"]["wrist_first"] is False and r.config.retarget.wrist_first is False
    levels = cfg.get("solver", {}).get("levels")
    assert levels == ([["wrist_position"], ["wrist_orientation", "elbow_position"]] if "h1_2" in rel else None)
    if rel.endswith(".urdf"):  # URDF velocity/effort limits are taken from the file
        assert cfg["limits"]["left_shoulder_pitch_joint"]["velocity"] == 9.0
        assert cfg["limits"]["left_wrist_roll_joint"]["velocity"] == 31.4
        assert cfg["limits"]["left_elbow_joint"]["effort"] == 18.0
    elif "h1_2" in rel:  # MJCF: actuatorfrcrange; the free joint at the body's standing height
        assert cfg["limits"]["left_shoulder_yaw_joint"]["effort"] == 18.0
        assert cfg["locked"]["floating_base_joint"][2] == pytest.approx(1.03)
    else:  # RB-Y1: the actuators' forcerange
        assert cfg["limits"]["left_arm_0"]["effort"] == 70.0 and cfg["limits"]["left_arm_6"]["effort"] == 8.0
    if "rby1" in rel:  # spheres on every link: pairs from them, avoidance on
        _check_collision(r, cfg)
    else:  # H1-2: no capsule or sphere on its arms (mesh-free MJCF), or a URDF: none, and said so
        assert "collision" not in cfg and not r.config.collision.enabled


def test_init_own_humanoid(tmp_path):
    """A humanoid unlike the shared ones: camelCase names, a 3-DOF spine, T-pose at q = 0, fingers,
    a motor with gear 2; the arms come from topology, the calibration from optimisation."""
    init_robot(TINY, tmp_path)
    r = load_robot(tmp_path)
    assert list(r.arms["left"].joints) == [f"LArm{i}" for i in range(1, 8)]
    assert list(r.arms["right"].joints) == [f"RArm{i}" for i in range(1, 8)]
    assert r.arms["left"].elbow_frame == "LForeArm" and r.arms["left"].wrist_frame == "LPalm"
    assert r.root_frame == "TrunkBase"
    assert {"SpineZ", "SpineY", "SpineX", "LThumbJ", "root"} <= set(r.locked) | {"root"}
    cfg = tomllib.loads((tmp_path / "robot.toml").read_text())
    assert cfg["locked"]["root"][2] == pytest.approx(0.92)
    assert cfg["limits"]["LArm1"]["effort"] == 80.0  # forcerange 40 x gear 2
    assert cfg["limits"]["LArm4"]["effort"] == 30.0  # actuatorfrcrange
    assert "effort" not in cfg["limits"]["LArm5"]
    assert "solver" not in cfg  # wrist ranges 4, 2 and 1.6 rad: the paper's priority order
    _check_hanging(r)  # at q = 0 the arms stick out sideways: the optimiser had to lower them
    _check_collision(r, cfg)  # capsules and spheres on its links (its torso is a box: not paired)
    assert any("LThigh" in g["body"] for g in cfg["collision"]["geoms"])  # a fixed geom: the legs are locked


def test_cli_and_refusals(tmp_path):
    run = [sys.executable, "-m", "motionc.cli", "robot", "init"]
    p = subprocess.run(run + [str(TINY), "-o", str(tmp_path / "r")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "LArm1 .. LArm7" in p.stdout and "root frame   TrunkBase" in p.stdout
    before = (tmp_path / "r" / "robot.toml").read_bytes()
    p = subprocess.run(run + [str(TINY), "-o", str(tmp_path / "r")], capture_output=True, text=True)
    assert p.returncode == 2 and "exists" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert (tmp_path / "r" / "robot.toml").read_bytes() == before
    # a model with one arm: no mirrored pair of chains, one line saying what to write
    one_arm = tmp_path / "one_arm.xml"
    text = TINY.read_text()
    a, b = text.index('<body name="RClavicle"'), text.index("<actuator>")
    cut = text[a:b]
    depth, end = 0, 0
    for i in range(len(cut)):
        if cut.startswith("<body", i):
            depth += 1
        elif cut.startswith("</body>", i):
            depth -= 1
            if depth == 0:
                end = i + len("</body>")
                break
    one_arm.write_text(text[:a] + cut[end:] + text[b:]
                       .replace('<motor joint="RArm1" forcelimited="true" forcerange="-40 40" gear="2"/>', "")
                       .replace('<position joint="RArm2" kp="100" forcelimited="true" forcerange="-60 60"/>', ""))
    p = subprocess.run(run + [str(one_arm), "-o", str(tmp_path / "one")], capture_output=True, text=True)
    assert p.returncode == 2 and "[arms.left]" in p.stderr and str(one_arm) in p.stderr, p.stderr
    assert not (tmp_path / "one" / "robot.toml").exists()


def test_words():
    assert words("LArm_2") == {"l", "arm"}
    assert words("left_shoulder_pitch_joint") == {"left", "shoulder", "pitch", "joint"}
    assert words("EE_BODY_R") == {"ee", "body", "r"}


HAND = HERE / "robots" / "hand_humanoid" / "hand_humanoid.urdf"


def test_hand_joints_do_not_extend_the_arm(tmp_path):
    """Fingers branch at the wrist, one of them (a hand-closing joint) named like no finger: the arm
    ends at the wrist, not in the hand (pattern of URDF humanoids with articulated hands)."""
    ob = init_robot(HAND, tmp_path)
    r = load_robot(tmp_path)
    for s, S in (("left", "L"), ("right", "R")):
        names = ["ShoulderPitch", "ShoulderRoll", "ShoulderYaw", "Elbow", "WristYaw", "WristRoll", "WristPitch"]
        assert list(r.arms[s].joints) == [S + n for n in names]
        assert r.arms[s].wrist_frame == f"{S}WristPitchLink" and r.arms[s].elbow_frame == f"{S}ElbowLink"
        assert {f"{S}Hand", f"{S}Thumb1", f"{S}Finger12"} <= set(r.locked)
    assert r.root_frame == "base_link"
    _check_hanging(r)
    # a reference value outside an arm joint's limits is the calibration's business: no "locked" note
    assert not any("locked joint" in n for n in ob.notes), ob.notes


def _face_backwards(text: str) -> str:
    """The model turned half a turn about z inside its root link: the robot faces the link's -x."""
    for child, y, z in (("LHipYawLink", "0.1", "-0.05"), ("RHipYawLink", "-0.1", "-0.05"), ("TorsoLink", "0", "0.1")):
        old = f'<child link="{child}"/><origin xyz="0 {y} {z}" rpy="0 0 0"/>'
        assert old in text
        my = y if y == "0" else str(-float(y))
        text = text.replace(old, f'<child link="{child}"/><origin xyz="0 {my} {z}" rpy="0 0 3.141592653589793"/>')
    return text


def test_root_frame_not_facing_forward(tmp_path):
    """A root link that is not x forward, y left (the arm named left at its -y): with no frame fixed to
    it that is, one line and exit 2, nothing written; with one (a link fixed to it), that one is taken."""
    back = tmp_path / "back.urdf"
    back.write_text(_face_backwards(HAND.read_text()))
    run = [sys.executable, "-m", "motionc.cli", "robot", "init", str(back), "-o", str(tmp_path / "b")]
    p = subprocess.run(run, capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "not x forward, y left, z up" in p.stderr and "'LShoulderPitch'" in p.stderr and str(back) in p.stderr
    assert not (tmp_path / "b" / "robot.toml").exists()
    # the same model with a forward-facing link fixed to its root: chosen, arms sided by it
    text = _face_backwards(HAND.read_text()).replace(
        "</robot>", '  <link name="front"/>\n  <joint name="front_fixed" type="fixed"><parent link="base_link"/>'
        '<child link="front"/><origin xyz="0 0 0" rpy="0 0 3.141592653589793"/></joint>\n</robot>')
    fixed = tmp_path / "fixed.urdf"
    fixed.write_text(text)
    ob = init_robot(fixed, tmp_path / "f")
    r = load_robot(tmp_path / "f")
    assert r.root_frame == "front" and any("'front'" in n for n in ob.notes)
    assert r.arms["left"].joints[0] == "LShoulderPitch"
    _check_hanging(r)  # left arm at +y of the new root, forearm forward


def test_slow_arms_get_a_velocity_scale(tmp_path):
    """Arm joints at 1.5 rad/s (REFERENCE_VELOCITY / 1.5 = 6.7): the IK's bounds are scaled by 7 and the
    note says so; at 6 rad/s (under a factor 2) the config keeps the paper's bounds."""
    cfg = tomllib.loads((init_robot(HAND, tmp_path / "a") and tmp_path / "a" / "robot.toml").read_text())
    assert "velocity_scale" not in cfg.get("solver", {})
    slow = tmp_path / "slow.urdf"
    text = HAND.read_text()
    assert 'velocity="6.0"' in text
    slow.write_text(text.replace('velocity="6.0"', 'velocity="1.5"'))
    ob = init_robot(slow, tmp_path / "s")
    cfg = tomllib.loads((tmp_path / "s" / "robot.toml").read_text())
    assert cfg["solver"]["velocity_scale"] == 7.0 and cfg["limits"]["LElbow"]["velocity"] == 1.5
    assert any("7x slower" in n for n in ob.notes)
    assert load_robot(tmp_path / "s").config.solver.velocity_scale == 7.0


def test_arms_too_short_are_out_of_scope(tmp_path):
    """6-joint arms (the wrist's last joint fixed): found, and refused in one line naming the model, exit 2,
    no folder made (not an error about a temporary draft config)."""
    text = HAND.read_text()
    for S in "LR":
        a = text.index(f'<joint name="{S}WristPitch" type="revolute">')
        b = text.index("</joint>", a)
        joint = text[a:b].replace('type="revolute"', 'type="fixed"')
        text = text[:a] + joint[:joint.index("<limit")] + text[b:]
    six = tmp_path / "six.urdf"
    six.write_text(text)
    p = subprocess.run([sys.executable, "-m", "motionc.cli", "robot", "init", str(six), "-o", str(tmp_path / "s")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert f"{six}: the arms found ('LShoulderPitch' .. 'LWristRoll') have 6 revolute joints" in p.stderr, p.stderr
    assert not (tmp_path / "s").exists()
