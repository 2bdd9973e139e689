"""Self-collision avoidance: symbolic distances are right, and the constraint bites both ways."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from motionc.compiler import compile_clip, to_trajectory
from motionc.export.trajectory import write_trajectory
from motionc.robot.collision import segment_distance
from motionc.solver.hqp import HQP
from motionc.solver.options import SolverOptions
from motionc.validate import validate

ROOT = Path(__file__).resolve().parent.parent


def _brute(A, B, C, D, n=301, rounds=3):
    """Least distance between segments AB and CD by grid search over (s, t) in [0, 1]^2, coarse to fine:
    each round grids a window of +-4 cells around the previous round's minimum (final cell ~1e-7)."""
    lo_s, hi_s, lo_t, hi_t = 0.0, 1.0, 0.0, 1.0
    for _ in range(rounds):
        s, t = np.linspace(lo_s, hi_s, n), np.linspace(lo_t, hi_t, n)
        P = A + s[:, None] * (B - A)
        Q = C + t[:, None] * (D - C)
        d = np.linalg.norm(P[:, None] - Q[None], axis=2)
        i, j = np.unravel_index(np.argmin(d), d.shape)
        hs, ht = 4 * (hi_s - lo_s) / (n - 1), 4 * (hi_t - lo_t) / (n - 1)
        lo_s, hi_s = max(0.0, s[i] - hs), min(1.0, s[i] + hs)
        lo_t, hi_t = max(0.0, t[j] - ht), min(1.0, t[j] + ht)
    return d.min()


def test_segment_distance_against_brute_force():
    x = ca.SX.sym("x", 12)
    f = ca.Function("f", [x], [segment_distance(x[0:3], x[3:6], x[6:9], x[9:12])])
    rng = np.random.default_rng(0)
    for k in range(60):
        v = rng.normal(size=12)
        if k % 4 == 0:
            v[9:12] = v[6:9] + (v[3:6] - v[0:3]) * rng.normal()  # parallel segments
        if k % 7 == 0:
            v[3:6] = v[0:3]  # a sphere against a segment
        assert abs(float(f(v)) - _brute(v[0:3], v[3:6], v[6:9], v[9:12])) < 2e-5


def test_distances_match_mujoco(ruina):
    import mujoco

    h = HQP(ruina, SolverOptions.from_robot(ruina, collision=True))
    m = mujoco.MjModel.from_xml_path(str(ruina.model_file))
    d = mujoco.MjData(m)
    adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in ruina.joint_names]
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(ruina.limits.lower, ruina.limits.upper)
        d.qpos[:] = 0
        d.qpos[adr] = q
        mujoco.mj_forward(m, d)
        ours = np.asarray(h.distance_fun(q)).ravel()
        for (a, b, _), v in zip(h.collision.pairs, ours, strict=True):
            g1, g2 = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, x.name) for x in (a, b))
            ref = mujoco.mj_geomDistance(m, d, g1, g2, 1.0, None)
            if ref < 1.0:  # MuJoCo reports distances up to the given cutoff
                assert abs(v - ref) < 1e-6, (a.name, b.name, v, ref)


@pytest.mark.slow
def test_avoidance_removes_the_collisions_of_a_shared_clip(shared, ruina, tmp_path):
    """cmu_max_131_03 drives the hands into the pelvis and torso without avoidance; with it the MuJoCo
    playback is clean and the wrists still track."""
    clip = shared / "mocap" / "cmu_max_131_03.bvh"
    found = {}
    for on in (False, True):
        c = compile_clip(clip, ruina, SolverOptions.from_robot(ruina, collision=on))
        p = write_trajectory(tmp_path / f"{on}.h5", to_trajectory(c))
        s = validate(p)
        found[on] = next(ch for ch in s["checks"] if ch["name"] == "self_collision")
        if on:
            w = np.concatenate([c.errors[f"{x}_wrist_pos"] for x in ("left", "right")])
            assert w.mean() < 1e-3 and np.percentile(w, 99) < 5e-3
    assert not found[False]["passed"] and found[True]["passed"], found


def test_our_colliding_clip_is_clean_with_avoidance(ruina, tmp_path):
    """mocap/cross_chest.bvh sweeps both hands through the chest: it collides without avoidance and
    plays back clean with it."""
    clip = ROOT / "mocap" / "cross_chest.bvh"
    passed = {}
    for on in (False, True):
        c = compile_clip(clip, ruina, SolverOptions.from_robot(ruina, collision=on))
        s = validate(write_trajectory(tmp_path / f"{on}.h5", to_trajectory(c)))
        passed[on] = next(ch for ch in s["checks"] if ch["name"] == "self_collision")["passed"]
        if on:
            assert c.summary["collision_avoidance"] and np.isfinite(c.solution.q).all()
    assert passed == {False: False, True: True}


def _ruina_variant(tmp_path, ruina, key: str, value: str):
    """Ruina with one setting of its [collision] section changed."""
    import re
    import shutil

    from motionc.robot import load_robot

    shutil.copy(ruina.model_file, tmp_path / ruina.model_file.name)
    text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", ruina.config_file.read_text(), count=1, flags=re.M)
    assert n == 1
    (tmp_path / "robot.toml").write_text(text)
    return load_robot(tmp_path / "robot.toml")


@pytest.mark.slow
def test_rows_within_influence_only_give_the_all_rows_solution(shared, ruina, tmp_path):
    """The iteration carries only the rows of pairs within influence, per arm (or none while the
    bounding spheres are far): the same solution as with every row in one QP (max_rows = 0), to the
    QP solver's tolerance; compiled and interpreted agree exactly."""
    from motionc.solver.backends import CompiledStepper, InterpretedStepper

    every = _ruina_variant(tmp_path, ruina, "max_rows", "0")
    for clip, tol in ((ROOT / "mocap" / "box_lift.bvh", 1e-9), (shared / "mocap" / "cmu_max_131_03.bvh", 1e-5)):
        c = compile_clip(clip, ruina, SolverOptions.from_robot(ruina, collision=True))
        T, q0, dt = c.targets.packed(), c.solution.q_start, c.clip.frame_time
        Q = CompiledStepper(ruina, SolverOptions.from_robot(ruina, collision=True)).run(q0, T, dt)
        Q_all = CompiledStepper(every, SolverOptions.from_robot(every, collision=True)).run(q0, T, dt)
        assert np.abs(Q - Q_all).max() < tol, (clip.name, np.abs(Q - Q_all).max())
    clip = ROOT / "mocap" / "cross_chest.bvh"  # every branch: free, a few rows, more rows, all rows
    c = compile_clip(clip, ruina, SolverOptions.from_robot(ruina, collision=True))
    T, q0, dt = c.targets.packed(), c.solution.q_start, c.clip.frame_time
    Q = CompiledStepper(ruina, SolverOptions.from_robot(ruina, collision=True)).run(q0, T, dt)
    Qi = InterpretedStepper(ruina, SolverOptions.from_robot(ruina, collision=True)).run(q0, T, dt)
    assert np.abs(Q - Qi).max() < 1e-9


def test_distance_gradients_match_differentiation(ruina):
    """The envelope-theorem gradient against CasADi's own derivative of the distance."""
    from motionc.robot.collision import distance_rows, load_collision
    from motionc.robot.kinematics import SymbolicKinematics

    k = SymbolicKinematics(ruina.model)
    d, J, bound = distance_rows(k, load_collision(ruina))
    f = ca.Function("f", [k.q], [d, J, ca.jacobian(d, k.q), bound])
    rng = np.random.default_rng(3)
    for _ in range(50):
        dd, J1, J2, b = (np.asarray(x) for x in f(rng.uniform(ruina.limits.lower, ruina.limits.upper)))
        assert np.abs(J1 - J2).max() < 1e-6
        assert np.all(b <= dd + 1e-12)  # the bounding-sphere bound is a lower bound


SCENE = ROOT / "mocap" / "box_lift.scene.toml"


@pytest.mark.parametrize("text, what", [
    ("", "at least one"), ("[[obstacle]]\ntype = 'box'\nradius = 0.1\n", "type' must be"),
    ("[[obstacle]]\ntype = 'sphere'\ncentre = [0, 0]\nradius = 0.1\n", "3 finite numbers"),
    ("[[obstacle]]\ntype = 'capsule'\nfrom = [0, 0, 0]\nto = [1, 0, 0]\nradius = -1\n", "positive"),
    ("d_safe = 'x'\n[[obstacle]]\ntype = 'sphere'\ncentre = [0, 0, 0]\nradius = 0.1\n", "d_safe"),
    ("[[obstacle\n", "TOML"),
])
def test_bad_scene_files_are_one_line_errors(tmp_path, text, what):
    import subprocess
    import sys

    from motionc.errors import MotioncError
    from motionc.robot.scene import load_scene

    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(MotioncError, match=what):
        load_scene(p)
    r = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(ROOT / "mocap" / "ellipse.bvh"),
                        "-o", str(tmp_path / "o.h5"), "--scene", str(p)], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and str(p) in r.stderr
    assert not (tmp_path / "o.h5").exists()


@pytest.mark.slow
def test_scene_obstacles_bite_both_ways(ruina, tmp_path):
    """box_lift's right arm swings through the scene's lamp; with the scene it keeps clear (the wrist
    still tracks, the elbow gives way), and validation against the scene tells the two apart."""
    clip = ROOT / "mocap" / "box_lift.bvh"
    c = compile_clip(clip, ruina, SolverOptions.from_robot(ruina))
    plain = write_trajectory(tmp_path / "plain.h5", to_trajectory(c))
    s = validate(plain, tmp_path / "plain.report", video=False, scene=SCENE)
    env = next(ch for ch in s["checks"] if ch["name"] == "environment_collision")
    assert not env["passed"] and "scene:lamp" in env["detail"]
    c = compile_clip(clip, ruina, SolverOptions.from_robot(ruina, scene=str(SCENE)))
    p = write_trajectory(tmp_path / "scene.h5", to_trajectory(c))
    s = validate(p, tmp_path / "scene.report", video=False)  # the file's own scene
    assert s["scene"] == str(SCENE) and s["passed"], s["checks"]
    w = np.concatenate([c.errors[f"{x}_wrist_pos"] for x in ("left", "right")])
    assert w.max() < 1e-3 and c.summary["elbow_pos_err_max"] > 0.03  # the elbow went round the lamp


def test_clearance_function_matches_mujoco(ruina):
    """`clearance_function` (what the global IK checks candidates with) against MuJoCo's own geom
    distances minus each pair's d_safe, over random configurations (more than one chunk)."""
    import mujoco

    from motionc.robot.collision import CLEARANCE_CHUNK, clearance_function, load_collision

    cc = load_collision(ruina)
    clear = clearance_function(ruina, cc)
    m = mujoco.MjModel.from_xml_path(str(ruina.model_file))
    d = mujoco.MjData(m)
    adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in ruina.joint_names]
    rng = np.random.default_rng(2)
    Q = rng.uniform(ruina.limits.lower, ruina.limits.upper, (CLEARANCE_CHUNK + 7, ruina.nq))
    ours = clear(Q)
    assert ours.shape == (len(Q),)
    for k in rng.choice(len(Q), 25, replace=False):
        d.qpos[:] = 0
        d.qpos[adr] = Q[k]
        mujoco.mj_forward(m, d)
        ref = min(mujoco.mj_geomDistance(m, d, *(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, x.name)
                                                  for x in (a, b)), 10.0, None) - ds for a, b, ds in cc.pairs)
        assert abs(ours[k] - ref) < 1e-6, (k, ours[k], ref)


def test_global_ik_with_avoidance_stays_clear_and_within_velocity(ruina):
    """With avoidance on, the global pass runs (Ruina's default) and every frame of the IK solution
    keeps each pair at d_safe (within the tolerance), every step within the velocity limits; the
    frames it could not reach are clamped to the poses reached (their tracked error is ~0)."""
    from motionc.robot.collision import clearance_function, load_collision
    from motionc.solver.global_ik import CLEARANCE_TOL

    c = compile_clip(ROOT / "mocap" / "cross_chest.bvh", ruina, SolverOptions.from_robot(ruina, collision=True))
    Q = c.solution.q
    assert c.summary["frames_solved_globally"] > 0  # the pass ran on this clip
    clear = clearance_function(ruina, load_collision(ruina))(Q)
    assert clear.min() >= -CLEARANCE_TOL - 1e-6, clear.min()
    dt = float(np.diff(c.keypoints.time).mean())
    assert np.all(np.abs(np.diff(Q, axis=0)) <= ruina.limits.velocity * dt * (1 + 1e-6))
    w = np.max([c.errors[f"{s}_wrist_pos"] for s in ("left", "right")], axis=0)
    assert w.max() < 2e-3
    assert c.summary["frames_unreachable_collision"] <= c.summary["frames_unreachable"]
