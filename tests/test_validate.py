"""MuJoCo validation: figures equal an independent Pinocchio recomputation, faults are caught."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from recompute import SIDES, recompute

ROOT = Path(__file__).resolve().parent.parent


def cli(*args, cwd=ROOT):
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}  # as a user runs it
    return subprocess.run([sys.executable, "-m", "motionc.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=600)


@pytest.fixture(scope="module")
def compiled_shared(shared, tmp_path_factory):
    d = tmp_path_factory.mktemp("val")
    out = d / "max.h5"
    r = cli("compile", str(shared / "mocap" / "cmu_max_131_03.bvh"), "-o", str(out), "--frames", "0:400")
    assert r.returncode == 0, r.stderr
    return out


def test_kinematic_errors_equal_pinocchio(compiled_shared, tmp_path):
    r = cli("validate", str(compiled_shared), "-o", str(tmp_path / "rep"), "--no-video")
    assert r.returncode in (0, 1), r.stderr
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    e = recompute(compiled_shared)
    for s in SIDES:
        for k in ("wrist_pos", "elbow_pos"):
            got = summary["kinematic"]["ik"][f"{s}_{k}"]
            assert abs(got["mean"] - e[f"{s}_{k}"].mean()) < 1e-6
            assert abs(got["max"] - e[f"{s}_{k}"].max()) < 1e-6
    names = {c["name"] for c in summary["checks"]}
    assert names == {"joint_limits", "self_collision", "environment_collision", "task_error", "force_limits",
                     "tracking_error"}


def _edited(src: Path, dst: Path, edit) -> Path:
    shutil.copyfile(src, dst)
    with h5py.File(dst, "r+") as f:
        q = f["q"][()]
        edit(q)
        f["q"][...] = q
    return dst


def test_joint_limit_violation_is_caught(compiled_shared, tmp_path):
    def edit(q):
        q[100:140, 3] = 0.3  # the left elbow bent backwards, past its 0 rad limit
    p = _edited(compiled_shared, tmp_path / "lim.h5", edit)
    r = cli("validate", str(p), "--no-video", "-o", str(tmp_path / "r1"))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "FAIL  joint_limits" in r.stdout and "left_elbow" in r.stdout
    assert "validation FAILED" in r.stdout


def _arm_through_torso():
    """A configuration (within the joint limits) whose left arm passes through the torso."""
    import mujoco

    from motionc.robot import load_robot

    r = load_robot("ruina")
    m = mujoco.MjModel.from_xml_path(str(r.model_file))
    d = mujoco.MjData(m)
    adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in r.joint_names]
    torso = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("torso_geom", "chest_geom")}
    arm = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("left_upper_arm_geom", "left_forearm_geom")}
    q = r.q_calibration.copy()
    # swing the left arm inwards, across the chest, with the elbow folded
    for roll in np.linspace(0.0, -0.5, 11):
        for pitch in np.linspace(-0.2, -1.6, 15):
            q[:4] = [pitch, roll, 0.0, -2.4]
            d.qpos[:] = 0
            d.qpos[adr] = q
            mujoco.mj_forward(m, d)
            for c in d.contact[: d.ncon]:
                if c.dist < -0.01 and {c.geom1, c.geom2} & torso and {c.geom1, c.geom2} & arm:
                    return q.copy()
    raise AssertionError("no configuration drives the arm through the torso")


def test_arm_through_torso_is_caught(compiled_shared, tmp_path):
    bad = _arm_through_torso()

    def edit(q):
        q[200:230] = bad
    p = _edited(compiled_shared, tmp_path / "col.h5", edit)
    r = cli("validate", str(p), "--no-video", "-o", str(tmp_path / "r2"))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "FAIL  self_collision" in r.stdout
    line = next(ln for ln in r.stdout.splitlines() if "self_collision" in ln)
    assert "left_" in line and ("torso" in line or "chest" in line)
    assert "PASS  joint_limits" in r.stdout


def test_report_plots_and_video(tmp_path):
    import imageio.v2 as iio

    out = tmp_path / "box.h5"
    r = cli("compile", str(ROOT / "mocap" / "box_lift.bvh"), "-o", str(out), "--frames", "0:90", "--validate")
    assert r.returncode == 0, r.stdout + r.stderr
    rep = tmp_path / "box.report"
    summary = json.loads((rep / "summary.json").read_text())
    assert summary["passed"]
    with h5py.File(out) as f:
        duration = f["time"][-1]
    expected = int(np.floor(duration * 30.0 + 1e-9)) + 1
    reader = iio.get_reader(str(rep / "video.mp4"))
    frames = [reader.get_data(i) for i in range(reader.count_frames())]
    assert len(frames) == expected == summary["video"]["frames"]
    assert np.var(frames[0]) > 0 and np.var(frames[-1]) > 0
    for png in ("joints.png", "tasks.png"):
        img = iio.imread(rep / png)
        assert img.shape[0] > 100 and img.shape[1] > 100 and np.var(img) > 0


def test_view_without_display(tmp_path):
    env_display = os.environ.pop("DISPLAY", None)
    try:
        r = cli("view", str(ROOT / "mocap" / "box_lift.bvh"))  # not a trajectory: one line, exit 2
        assert r.returncode == 2 and "box_lift.bvh" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    finally:
        if env_display is not None:
            os.environ["DISPLAY"] = env_display


# --- every check can fail, on every kind of robot, and none passes vacuously --------------------------
# Robot kinds: Ruina (bundled: fixed base, position servos, actuator forcerange), mini_float
# (tests/robots: floating base, torque motors, joint actuatorfrcrange, menagerie-style contact bits
# and geom groups) and, with the shared data, Unitree H1-2 (floating base, <general> actuators,
# capsules from [[validation.geoms]]).

ROBOT_KINDS = {
    "ruina": ("ruina", "box_lift.bvh", "0:90"),
    "mini_float": (str(ROOT / "tests" / "robots" / "mini_float"), "box_lift.bvh", "0:90"),
    "h1_2": (str(ROOT / "tests" / "robots" / "unitree_h1_2_mjcf.toml"), "box_lift.bvh", "0:90"),
}
CHECKS = ["joint_limits", "self_collision", "environment_collision", "task_error", "force_limits", "tracking_error"]


@pytest.fixture(scope="module", params=list(ROBOT_KINDS))
def kind_file(request, tmp_path_factory):
    robot, clip, frames = ROBOT_KINDS[request.param]
    if request.param == "h1_2":
        request.getfixturevalue("shared")
    out = tmp_path_factory.mktemp(request.param) / "base.h5"
    r = cli("compile", str(ROOT / "mocap" / clip), "--robot", robot, "-o", str(out), "--frames", frames,
            "--backend", "interpreted", "--no-avoid-collisions")
    assert r.returncode == 0, r.stderr
    return request.param, out


def _checks(summary) -> dict:
    return {c["name"]: c for c in summary["checks"]}


def test_unedited_file_passes_every_check(kind_file):
    from motionc.validate import validate

    name, path = kind_file
    s = validate(path, None, video=False)
    failed = {k: c["detail"] for k, c in _checks(s).items() if not c["passed"]}
    assert not failed, failed
    assert not s["warnings"], s["warnings"]
    assert s["model"]["collision_geoms"] > 0 and s["dynamic"]["joint_tracking_max_rad"] < 0.01
    assert all(s["forces"]["sources"].values())  # every joint has a force limit from the files
    if name != "ruina":
        assert any("root" in j or "floating" in j for j in s["model"]["welded_joints"])  # the base is held


def _edit(src: Path, dst: Path, **edits) -> Path:
    """A copy of src with datasets replaced by edits[name](array) (names with '/' as '__')."""
    shutil.copyfile(src, dst)
    with h5py.File(dst, "r+") as f:
        for k, fn in edits.items():
            k = k.replace("__", "/")
            new = fn(f[k][()].copy())
            del f[k]
            f[k] = new
    return dst


def _collision_config(path: Path):
    """A configuration (within the joint limits) whose left arm penetrates the rest of the robot by
    more than 1 cm, found on the validation's own collision model."""
    import mujoco

    from motionc.export.trajectory import read_trajectory
    from motionc.validate import Playback
    from motionc.validate.model import arm_bodies

    pb = Playback(read_trajectory(path))
    m, d = pb.mc, pb.dc
    left = arm_bodies(m, pb.body["left_shoulder_frame"])
    right = arm_bodies(m, pb.body["right_shoulder_frame"])
    rng = np.random.default_rng(1)
    q0 = read_trajectory(path)["q"][0]
    li = [i for i, n in enumerate(pb.names) if n.startswith("left")]
    for _ in range(20000):
        q = q0.copy()
        q[li] = rng.uniform(pb.lower[li], pb.upper[li])
        pb.set(q, d)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        for c in d.contact[: d.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if c.dist < -0.01 and (left[b1] != left[b2]) and not (right[b1] or right[b2]) \
                    and not (pb.env_body[b1] or pb.env_body[b2]):
                return q
    raise AssertionError("no configuration drives the left arm into the body")


def _planted(check: str, src: Path, tmp: Path):
    """(file, scene or None) with a violation of `check` planted in src."""
    from motionc.export.trajectory import read_trajectory

    tr = read_trajectory(src)
    names = [str(n) for n in tr["joint_names"]]
    k = names.index(next(n for n in names if "elbow" in n and n.startswith("left")))
    lower, upper = tr["limits/lower"], tr["limits/upper"]
    M = len(tr["q"])
    if check == "joint_limits":
        def f(q):
            q[M // 3:M // 3 + 20, k] = upper[k] + 0.2
            return q
        return _edit(src, tmp / "lim.h5", q=f), None
    if check == "self_collision":
        bad = _collision_config(src)

        def f(q):
            q[M // 2:M // 2 + 20] = bad
            return q
        return _edit(src, tmp / "col.h5", q=f), None
    if check == "environment_collision":  # an obstacle where the left wrist is at one sample
        from motionc.validate import Playback

        pb = Playback(tr)
        w = pb.poses(tr["q"][M // 2:M // 2 + 1])["left_wrist_pos"][0]
        scene = tmp / "scene.toml"
        scene.write_text(f'[[obstacle]]\nname = "post"\ntype = "sphere"\ncentre = {list(map(float, w))}\n'
                         "radius = 0.05\n")
        return src, scene
    if check == "task_error":
        return _edit(src, tmp / "task.h5", targets__left_wrist_pos=lambda p: p + 0.2), None
    if check == "force_limits":  # the same motion 20x faster
        return _edit(src, tmp / "fast.h5", time=lambda t: t / 20, qd=lambda v: v * 20, qdd=lambda a: a * 400,
                     ik__time=lambda t: t / 20, ik__time_in_output=lambda t: t / 20), None
    if check == "tracking_error":  # a 0.3 rad step no actuator can follow (qd, qdd left smooth)
        def f(q):
            j = q[M // 2:M // 2 + 40, k]
            q[M // 2:M // 2 + 40, k] = np.where(j - 0.3 > lower[k], j - 0.3, j + 0.3)
            return q
        return _edit(src, tmp / "step.h5", q=f), None
    raise AssertionError(check)


@pytest.mark.parametrize("check", CHECKS)
def test_planted_violation_fails_its_check(kind_file, check, tmp_path):
    from motionc.validate import validate

    name, src = kind_file
    path, scene = _planted(check, src, tmp_path)
    s = validate(path, None, video=False, scene=scene)
    c = _checks(s)[check]
    assert not c["passed"], (name, c)
    assert not s["passed"]
    assert "vacuous" not in c["detail"] and "cannot be checked" not in c["detail"]


def _variant(kind_file, tmp_path, edit_xml) -> Path:
    """kind_file's trajectory pointed at an edited copy of mini_float (same kinematics)."""
    name, src = kind_file
    folder = ROOT / "tests" / "robots" / "mini_float"
    xml = tmp_path / "mini_float.xml"
    xml.write_text(edit_xml((folder / "mini_float.xml").read_text()))
    import re

    # no avoidance pairs: the variant may drop the geoms they name
    toml = re.sub(r"\npairs = \[.*?\n\]", "\npairs = []", (folder / "robot.toml").read_text(), flags=re.S)
    (tmp_path / "robot.toml").write_text(toml)
    dst = tmp_path / "variant.h5"
    shutil.copyfile(src, dst)
    with h5py.File(dst, "r+") as f:
        f.attrs["model_file"] = str(xml)
        f.attrs["robot_config"] = str(tmp_path / "robot.toml")
    return dst


def test_arm_without_collision_geometry_is_not_a_pass(kind_file, tmp_path):
    import re

    from motionc.validate import validate

    if kind_file[0] != "mini_float":
        pytest.skip("one robot suffices: the variant edits mini_float's model")
    # the arms keep only their visual copies (no contact bits, group 2)
    arm = r'<geom name="left_(upper_arm|forearm|hand)_geom"[^>]*/>'
    p = _variant(kind_file, tmp_path, lambda s: re.sub(arm, "", s))
    s = validate(p, None, video=False, allow_model_change=True, on_warning=lambda m: None)
    c = _checks(s)["self_collision"]
    assert not c["passed"] and "vacuous" in c["detail"] and "left" in c["detail"]
    assert any("vacuous" in w for w in s["warnings"])


def test_model_without_force_limits_is_not_a_pass(kind_file, tmp_path):
    import re

    from motionc.validate import validate

    if kind_file[0] != "mini_float":
        pytest.skip("one robot suffices: the variant edits mini_float's model")
    p = _variant(kind_file, tmp_path, lambda s: re.sub(r' actuatorfrcrange="[^"]*"', "", s))
    c = _checks(validate(p, None, video=False, allow_model_change=True, on_warning=lambda m: None))["force_limits"]
    assert not c["passed"] and "cannot be checked" in c["detail"]


def test_file_tau_equals_mujoco_inverse_dynamics(kind_file):
    """/tau (Pinocchio RNEA + damping, from the compile) against mj_inverse on the validation model
    (MuJoCo, locked joints welded; frictionloss off: /tau leaves Coulomb friction to the controller)."""
    import mujoco

    from motionc.export.trajectory import read_trajectory
    from motionc.validate import Playback
    from motionc.validate.dynamics import inverse_dynamics

    tr = read_trajectory(kind_file[1])
    pb = Playback(tr)
    pb.m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    idx = np.linspace(0, len(tr["q"]) - 1, 50).astype(int)
    need = inverse_dynamics(mujoco, pb.m, pb.d, pb.q_base, pb.qadr, pb.dadr, tr["q"][idx], tr["qd"][idx],
                            tr["qdd"][idx])
    assert np.abs(tr["tau"][idx] - need).max() < 1e-6 * max(1.0, np.abs(need).max())


@pytest.fixture(scope="module")
def h1_default(shared, tmp_path_factory):
    out = tmp_path_factory.mktemp("h1") / "h1.h5"
    r = cli("compile", str(shared / "mocap" / "cmu_mb_01_01.bvh"), "--robot",
            str(ROOT / "tests" / "robots" / "unitree_h1_2_mjcf.toml"), "-o", str(out))
    assert r.returncode == 0, r.stderr
    return out


@pytest.mark.slow
def test_h1_2_default_compile_passes(h1_default):
    """Issue 13 on H1-2: the default compile of cmu_mb_01_01 (avoidance on, wrist position first)
    passes validation, collision-free, with the wrists on their tracked targets and few frames far
    from the mapped ones (issue 18's figures)."""
    from motionc.export.trajectory import read_trajectory
    from motionc.validate import validate

    s = validate(h1_default, None, video=False)
    assert s["passed"], [c for c in s["checks"] if not c["passed"]]
    assert _checks(s)["self_collision"]["passed"]
    tr = read_trajectory(h1_default)
    w = np.concatenate([tr[f"ik/errors/{k}_wrist_pos"] for k in ("left", "right")])
    assert np.percentile(w, 99) < 5e-3 and w.max() < 20e-3
    far = np.maximum(tr["ik/errors/left_wrist_pos_mapped"], tr["ik/errors/right_wrist_pos_mapped"]) > 0.05
    assert far.mean() <= 0.10


@pytest.mark.slow
def test_h1_2_fast_copy_and_arm_through_torso_fail(h1_default, tmp_path):
    """Issue 13 on H1-2 (tests/robots/unitree_h1_2_mjcf.toml): the default compile of cmu_mb_01_01
    played 20x faster fails on force_limits; an arm driven through the torso fails on self_collision."""
    from motionc.validate import validate

    out = h1_default
    fast, _ = _planted("force_limits", out, tmp_path)
    c = _checks(validate(fast, None, video=False))
    assert not c["force_limits"]["passed"] and c["force_limits"]["value"] > 5
    col, _ = _planted("self_collision", out, tmp_path)
    c = _checks(validate(col, None, video=False))
    assert not c["self_collision"]["passed"]
    assert any(k in c["self_collision"]["detail"] for k in ("torso", "chest", "pelvis"))


@pytest.mark.slow
@pytest.mark.parametrize("clip", ["cmu_mb_01_01.bvh", "cmu_max_131_03.bvh", "cmu_iclone_006_15.bvh", "box_lift.bvh",
                                  "cross_chest.bvh", "ellipse.bvh"])
def test_ruina_default_compile_passes(clip, tmp_path):
    """Issue 13 on Ruina: `motionc compile CLIP` (no options), then `motionc validate`: PASS."""
    from conftest import SHARED

    src = (ROOT / "mocap" / clip) if (ROOT / "mocap" / clip).is_file() else (SHARED / "mocap" / clip if SHARED
                                                                               else None)
    if src is None:
        pytest.skip("../shared is not present")
    out = tmp_path / "x.h5"
    r = cli("compile", str(src), "-o", str(out))
    assert r.returncode == 0, r.stderr
    r = cli("validate", str(out), "--no-video", "-o", str(tmp_path / "report"))
    assert r.returncode == 0, r.stdout + r.stderr
    # with room to spare: the replay tracks a feasible file within a few mrad (49.9 of 50 mrad before,
    # from the wrist servos' set-point range applied to their feed-forward)
    c = _checks(json.loads((tmp_path / "report" / "summary.json").read_text()))["tracking_error"]
    assert c["value"] < 0.5 * c["threshold"], c


# --- pairs the self-collision check leaves out: adjacent in the tree, or always in contact -----------

SHOULDER_BALL = ('<joint name="left_shoulder_pitch" ',
                 '<geom name="left_shoulder_ball" type="sphere" size="0.12"/>\n'
                 '                  <joint name="left_shoulder_pitch" ')


def test_excluded_pairs_are_said_and_the_check_still_sees(kind_file, tmp_path):
    """A ball on mini_float's left shoulder link overlaps the chest (the link's parent, welded to the
    world in the validation model: MuJoCo's parent filter no longer applies) and the upper arm (about
    the same joint centre: in contact whatever the joints do). Both pairs are excluded and said so in
    the report; the check still fails on an arm driven through the torso."""
    from motionc.validate import validate

    if kind_file[0] != "mini_float":
        pytest.skip("one robot suffices: the variant edits mini_float's model")
    p = _variant(kind_file, tmp_path, lambda s: s.replace(*SHOULDER_BALL))
    s = validate(p, None, video=False, allow_model_change=True, on_warning=lambda m: None)
    ex = {tuple(e["bodies"]): e["reason"] for e in s["model"]["excluded_pairs"]}
    assert "parent and child" in ex[("torso", "left_shoulder_pitch_link")]
    assert "in all 100 random poses" in ex[("left_shoulder_pitch_link", "left_upper_arm")]
    assert len(ex) == 2, ex  # nothing else: the chest and the right arm are not always in contact
    c = _checks(s)["self_collision"]
    assert c["passed"], c
    assert "torso/left_shoulder_pitch_link (parent and child" in c["detail"]
    assert "left_shoulder_pitch_link/left_upper_arm (in contact" in c["detail"]
    col, _ = _planted("self_collision", p, tmp_path)
    c = _checks(validate(col, None, video=False, allow_model_change=True, on_warning=lambda m: None))
    assert not c["self_collision"]["passed"] and "vacuous" not in c["self_collision"]["detail"]


def test_arm_whose_every_pair_is_excluded_is_vacuous(kind_file, tmp_path):
    import mujoco

    from motionc.export.trajectory import read_trajectory
    from motionc.validate import Playback, validate
    from motionc.validate.model import arm_bodies

    if kind_file[0] != "mini_float":
        pytest.skip("one robot suffices: the variant edits mini_float's model")
    p = _variant(kind_file, tmp_path, lambda s: s)
    pb = Playback(read_trajectory(p))
    m = pb.mc
    left = arm_bodies(m, pb.body["left_shoulder_frame"])
    bodies = sorted({int(b) for b in m.geom_bodyid[pb.models.collision_geoms]})
    name = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody)]
    pairs = [[name[a], name[b]] for a in bodies if left[a] for b in bodies if b != a and not (left[b] and b < a)]
    assert len(pairs) > 5
    toml = tmp_path / "robot.toml"
    base = toml.read_text()
    toml.write_text(base.replace("[validation]\n", f"[validation]\nexclude = {json.dumps(pairs)}\n"))
    s = validate(p, None, video=False, allow_model_change=True, on_warning=lambda m: None)
    c = _checks(s)["self_collision"]
    assert not c["passed"] and "vacuous: every collision pair excluded on the left arm" in c["detail"], c
    assert "right arm" not in c["detail"]
    assert any("vacuous" in w for w in s["warnings"])
    # one pair fewer excluded (the left hand against the torso): the arm is seen again
    fewer = [q for q in pairs if set(q) != {"torso", "left_hand"}]
    assert len(fewer) == len(pairs) - 1
    toml.write_text(base.replace("[validation]\n", f"[validation]\nexclude = {json.dumps(fewer)}\n"))
    c = _checks(validate(p, None, video=False, allow_model_change=True, on_warning=lambda m: None))["self_collision"]
    assert c["passed"] and "vacuous" not in c["detail"], c


def test_stiff_servos_on_light_joints_are_tracked(kind_file, tmp_path):
    """mini_float with RB-Y1's kind of drives: position servos (kp 4000 N m/rad, kv 400 N m s/rad) on
    every joint, explicit Euler in the file. kv dt / I is 16 on the wrists (explicit Euler needs < 2):
    the replay diverged before (MuJoCo clamping the start-of-step force as well); the replay integrates
    the servo's damping implicitly and tracks the unedited file."""
    import re

    from motionc.validate import validate

    if kind_file[0] != "mini_float":
        pytest.skip("one robot suffices: the variant edits mini_float's model")

    def servos(s):
        s = s.replace('integrator="implicitfast"', 'integrator="Euler"')
        return re.sub(r'<motor name="(\w+)" joint="(\w+)" gear="1"/>',
                      r'<general name="\1" joint="\2" gainprm="4000" biastype="affine" biasprm="0 -4000 -400"/>', s)

    p = _variant(kind_file, tmp_path, servos)
    s = validate(p, None, video=False, allow_model_change=True, on_warning=lambda m: None)
    c = _checks(s)
    assert set(s["model"]["kd"].values()) == {400.0}  # the servos' own gains
    assert c["tracking_error"]["passed"] and c["tracking_error"]["value"] < 0.01, c["tracking_error"]
    assert s["model"]["integrator"] == "implicitfast"
    step, _ = _planted("tracking_error", p, tmp_path)  # and a step no servo can follow still fails
    c = _checks(validate(step, None, video=False, allow_model_change=True, on_warning=lambda m: None))
    assert not c["tracking_error"]["passed"]


@pytest.mark.slow
def test_rby1_default_compile_verdicts_mean_something(shared, tmp_path):
    """Rainbow RB-Y1 onboarded by `motionc robot init`, default compile of cmu_mb_01_01. Before: every
    sample 'collided' (the shoulders against their parent link_torso_5, 16 mm: the model's own
    geometry, the parent filter lost by welding the torso to the world) and the replay lost the arms
    (2.3 rad; the contacts pushing the shoulders, servo damping kv 400 on 0.011 kg m^2 wrists under
    explicit Euler). Now those pairs are excluded and said so, the servos track; force_limits is
    checked against the file's own /tau (Pinocchio) and the model's forcerange, independently."""
    import mujoco

    from motionc.export.trajectory import read_trajectory
    from motionc.validate import validate

    model = shared / "robots" / "rainbow_rby1" / "rby1a_1.2_nomesh.xml"
    r = cli("robot", "init", str(model), "-o", str(tmp_path / "rby1"))
    assert r.returncode == 0, r.stderr
    out = tmp_path / "mb.h5"
    r = cli("compile", str(shared / "mocap" / "cmu_mb_01_01.bvh"), "--robot", str(tmp_path / "rby1"), "-o", str(out))
    assert r.returncode == 0, r.stderr
    s = validate(out, None, video=False)
    c = _checks(s)
    assert c["self_collision"]["passed"], c["self_collision"]
    for side in ("left", "right"):
        assert f"link_torso_5/link_{side}_arm_0 (parent and child" in c["self_collision"]["detail"]
    assert c["tracking_error"]["passed"] and c["tracking_error"]["value"] < 0.05, c["tracking_error"]
    assert c["joint_limits"]["passed"] and c["task_error"]["passed"]
    env = c["environment_collision"]  # RB-Y1's model has no floor: nothing to collide with, said, not PASS
    assert not env["passed"] and env["detail"].startswith("vacuous: no environment geometry"), env
    assert any(w.startswith("vacuous: no environment geometry") for w in s["warnings"]), s["warnings"]
    tr = read_trajectory(out)
    m = mujoco.MjModel.from_xml_path(str(model))
    names = [str(n) for n in tr["joint_names"]]
    lim = np.array([next(m.actuator_forcerange[a][1] for a in range(m.nu) if m.actuator_trnid[a][0] ==
                         mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)) for n in names])
    ratio = float((np.abs(tr["tau"]) / lim).max())
    assert c["force_limits"]["value"] == pytest.approx(ratio, rel=1e-6)
    assert c["force_limits"]["passed"] == (ratio <= 1.0)


@pytest.mark.slow
def test_an_environment_without_geometry_is_vacuous_not_pass(tmp_path):
    """Ruina without its floor (and its platform not counted as environment): environment_collision has
    nothing to test, so it fails as vacuous and says so (Ruina as bundled passes it)."""
    import shutil

    folder = tmp_path / "ruina_nofloor"
    shutil.copytree(ROOT / "motionc" / "robot" / "bundled" / "ruina", folder)
    xml = folder / "ruina.xml"
    text = xml.read_text()
    floor = '<geom name="floor" type="plane" size="3 3 0.05" material="grid" contype="2" conaffinity="2"/>'
    assert floor in text
    xml.write_text(text.replace(floor, ""))
    toml = folder / "robot.toml"
    env = 'environment_bodies = ["world", "base"]'
    assert env in toml.read_text()
    toml.write_text(toml.read_text().replace(env, 'environment_bodies = ["world"]'))  # the platform is not either
    for robot, vacuous in ((str(folder), True), ("ruina", False)):
        out = tmp_path / f"{vacuous}.h5"
        r = cli("compile", str(ROOT / "mocap" / "box_lift.bvh"), "--robot", robot, "-o", str(out), "--frames", "0:60")
        assert r.returncode == 0, r.stderr
        from motionc.validate import validate

        env = _checks(validate(out, None, video=False))["environment_collision"]
        assert env["passed"] is not vacuous, env
        assert env["detail"].startswith("vacuous: no environment geometry") is vacuous, env
