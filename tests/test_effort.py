"""robot/effort.py: the C RNEA against Pinocchio's, and MuJoCo's effort limits through the cache."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

from motionc.robot import load_robot
from motionc.robot.effort import _c_rnea, _tree, effort_limits, robot_dynamics

ROOT = Path(__file__).resolve().parent.parent


def _robots(shared):
    specs = ["ruina", str(ROOT / "tests" / "robots" / "mini_float")]
    if shared is not None:
        specs += [str(ROOT / "tests" / "robots" / f"unitree_h1_2_{k}.toml") for k in ("mjcf", "urdf")]
    return specs


def test_c_rnea_equals_pinocchio_rnea():
    """Every robot at hand takes the C path (no silent fallback) and agrees with pin.rnea (plus
    damping) at random states far from the self-check's, to 1e-9 of the force scale."""
    rng = np.random.default_rng(7)
    for spec in _robots(os.environ.get("MOTIONC_SHARED")):
        r = load_robot(spec)
        assert _c_rnea(r.model) is not None, spec
        fast, slow = robot_dynamics(r), robot_dynamics(r, native=False)
        lo, hi = r.limits.lower, r.limits.upper
        Q = rng.uniform(lo, hi, (200, r.nq))
        Qd, Qdd = rng.uniform(-6, 6, (200, r.nq)), rng.uniform(-60, 60, (200, r.nq))
        a, b = fast.inverse(Q, Qd, Qdd), slow.inverse(Q, Qd, Qdd)
        assert np.abs(b).max() > 1.0  # forces that are not all zero
        assert np.abs(a - b).max() < 1e-9 * np.abs(b).max(), spec
        data = r.model.createData()
        ref = np.array([pin.rnea(r.model, data, Q[i], Qd[i], Qdd[i]) for i in range(len(Q))])
        assert np.allclose(fast.inverse(Q[:3], Qd[:3], Qdd[:3]) - r.model.damping * Qd[:3], ref[:3], atol=1e-9)
        assert np.abs(b - r.model.damping * Qd - ref).max() < 1e-12  # the fallback (Pinocchio's batch) too
        assert np.allclose(fast.gravity(Q[:5]), slow.gravity(Q[:5]), atol=1e-9)


def test_c_rnea_declines_joints_it_does_not_model():
    """A floating base (a 7/6-DoF joint) and a spherical joint: no C path; pin.rnea per sample."""
    m = pin.buildSampleModelHumanoid()  # free flyer + spherical-free chains
    assert _tree(m) is None and _c_rnea(m) is None
    m2 = pin.Model()
    j = m2.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "s")
    m2.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    assert _tree(m2) is None


def test_c_rnea_handles_unaligned_and_prismatic_axes():
    """A chain with an unaligned revolute axis, a prismatic joint and offsets: equal to pin.rnea."""
    m = pin.Model()
    rng = np.random.default_rng(3)
    parent = 0
    joints = [pin.JointModelRevoluteUnaligned(0.3, -0.8, 0.52), pin.JointModelPZ(), pin.JointModelRX(),
              pin.JointModelPrismaticUnaligned(0.6, 0.0, 0.8), pin.JointModelRY()]
    for k, jm in enumerate(joints):
        X = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.2)
        parent = m.addJoint(parent if k != 3 else 1, jm, X, f"j{k}")  # a branch at joint 1
        m.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    m.armature = np.full(m.nv, 0.02)
    f = _c_rnea(m)
    assert f is not None
    data = m.createData()
    Q, Qd, Qdd = (rng.uniform(-2, 2, (20, m.nv)) for _ in range(3))
    ref = np.array([pin.rnea(m, data, Q[i], Qd[i], Qdd[i]) for i in range(20)])
    assert np.abs(f(Q, Qd, Qdd) - ref).max() < 1e-10 * max(1.0, np.abs(ref).max())


def test_mjcf_limits_are_cached_and_follow_the_file(tmp_path, ruina):
    """The first call computes with MuJoCo and writes the entry; a process without MuJoCo then gets
    the same limits from the cache; an edited model (a new forcerange) is a new entry."""
    cache = tmp_path / "cache"
    env = {**os.environ, "MOTIONC_CACHE": str(cache), "PYTHONPATH": str(ROOT)}
    folder = tmp_path / "robot"
    shutil.copytree(Path(ruina.model_file).parent, folder)
    xml = folder / Path(ruina.model_file).name
    names = list(ruina.joint_names)
    code = ("import json, sys\nfrom motionc.robot.effort import effort_limits\n"
            f"e = effort_limits({str(xml)!r}, {names!r})\n"
            "print(json.dumps([e.lower.tolist(), e.upper.tolist(), e.sources, sys.modules.get('mujoco') is not None]))")
    run = [sys.executable, "-c", code]
    first = json.loads(subprocess.run(run, env=env, capture_output=True, text=True, check=True).stdout)
    assert first[3] is True and list((cache / "effort").glob("*.json"))
    blocked = [sys.executable, "-c", "import sys; sys.modules['mujoco'] = None\n" + code]
    second = json.loads(subprocess.run(blocked, env=env, capture_output=True, text=True, check=True).stdout)
    assert second[:3] == first[:3] and second[3] is False
    assert first[:3] == [effort_limits(ruina.model_file, names).lower.tolist(),
                         effort_limits(ruina.model_file, names).upper.tolist(),
                         effort_limits(ruina.model_file, names).sources]
    text = xml.read_text()
    assert 'forcerange="-12 12"' in text
    xml.write_text(text.replace('forcerange="-12 12"', 'forcerange="-7 7"'))
    third = json.loads(subprocess.run(run, env=env, capture_output=True, text=True, check=True).stdout)
    assert third[3] is True and len(list((cache / "effort").glob("*.json"))) == 2
    assert min(third[1]) == 7.0 and min(first[1]) == 12.0


def test_mjcf_cache_follows_included_files(tmp_path, monkeypatch):
    """The cache key covers the files an MJCF includes: editing an included actuator's forcerange is a
    new entry with the new limit, not the cached old one."""
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path / "cache"))
    (tmp_path / "main.xml").write_text(
        '<mujoco><worldbody><body name="b"><joint name="j" type="hinge"/><geom size="0.1" mass="1"/></body>'
        '</worldbody><include file="act.xml"/></mujoco>')
    act = tmp_path / "act.xml"
    act.write_text('<mujoco><actuator><motor joint="j" gear="2" forcerange="-5 5" forcelimited="true"/>'
                   '</actuator></mujoco>')
    first = effort_limits(tmp_path / "main.xml", ["j"])
    assert first.upper.tolist() == [10.0] and first.sources == [["actuator forcerange"]]
    assert effort_limits(tmp_path / "main.xml", ["j"]).upper.tolist() == [10.0]  # from the cache
    act.write_text(act.read_text().replace('"-5 5"', '"-3 3"'))
    assert effort_limits(tmp_path / "main.xml", ["j"]).upper.tolist() == [6.0]
    assert len(list((tmp_path / "cache" / "effort").glob("*.json"))) == 2


def test_mjcf_limits_without_a_cache_folder_or_with_a_damaged_entry(tmp_path, monkeypatch, ruina):
    """A cache path that cannot be a folder: the limits come from MuJoCo (no error); a damaged entry
    is recomputed and rewritten."""
    names = list(ruina.joint_names)
    ref = effort_limits(ruina.model_file, names)
    (tmp_path / "file").write_text("x")
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path / "file"))
    e = effort_limits(ruina.model_file, names)
    assert e.upper.tolist() == ref.upper.tolist() and e.sources == ref.sources
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path / "cache"))
    effort_limits(ruina.model_file, names)
    (entry,) = (tmp_path / "cache" / "effort").glob("*.json")
    entry.write_text('{"lower": [1], "upper": "x", "sources": 3}')
    e = effort_limits(ruina.model_file, names)
    assert e.lower.tolist() == ref.lower.tolist() and e.sources == ref.sources
    assert json.loads(entry.read_text())["upper"] == ref.upper.tolist()


def _ruina_with(tmp_path: Path, actuator: str) -> Path:
    """A copy of Ruina whose left_elbow servo is `actuator` (an MJCF <position> element)."""
    src = Path(load_robot("ruina").folder)
    dst = tmp_path / "ruina_servo"
    shutil.copytree(src, dst)
    xml = dst / "ruina.xml"
    old = '<position name="left_elbow" joint="left_elbow" kp="300" kv="12" forcerange="-40 40"/>'
    text = xml.read_text()
    assert old in text
    xml.write_text(text.replace(old, actuator))
    return dst


def test_position_limits_narrowed_to_what_the_servo_can_be_commanded_to(tmp_path, monkeypatch):
    """A position servo whose ctrlrange (over its gear) is narrower than the joint's range bounds the
    trajectory: load_robot's limits are the intersection; the other joints keep the model's range."""
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path / "cache"))
    base = load_robot("ruina")
    i = base.joint_names.index("left_elbow")
    assert (base.limits.lower[i], base.limits.upper[i]) == (-2.6, 0.0)
    folder = _ruina_with(tmp_path, '<position name="left_elbow" joint="left_elbow" kp="300" kv="12" gear="2" '
                                   'inheritrange="0" ctrllimited="true" ctrlrange="-3.0 -0.2" forcerange="-40 40"/>')
    r = load_robot(folder)
    np.testing.assert_allclose([r.limits.lower[i], r.limits.upper[i]], [-1.5, -0.1])  # ctrlrange / gear
    others = np.arange(r.nq) != i
    np.testing.assert_array_equal(r.limits.lower[others], base.limits.lower[others])
    np.testing.assert_array_equal(r.limits.upper[others], base.limits.upper[others])
    assert (r.model.lowerPositionLimit[i], r.model.upperPositionLimit[i]) == (r.limits.lower[i], r.limits.upper[i])


def test_a_servo_range_outside_the_joint_range_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path / "cache"))
    folder = _ruina_with(tmp_path, '<position name="left_elbow" joint="left_elbow" kp="300" kv="12" '
                                   'inheritrange="0" ctrllimited="true" ctrlrange="0.5 1.0" forcerange="-40 40"/>')
    out = tmp_path / "x.h5"
    p = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(ROOT / "mocap" / "box_lift.bvh"),
                        "--robot", str(folder), "-o", str(out)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2, p.stderr
    assert "ruina.xml" in p.stderr and "left_elbow" in p.stderr and "ctrlrange" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not out.exists(), p.stderr
