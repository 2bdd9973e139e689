"""Self-collision avoidance: symbolic distances are right, and the constraint bites both ways."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from motionc.collision import segment_distance
from motionc.hqp import HQP, SolverOptions
from motionc.pipeline import compile_clip, to_trajectory
from motionc.trajectory import write_trajectory
from motionc.validate import validate

ROOT = Path(__file__).resolve().parent.parent


def _brute(A, B, C, D, n=3001):
    s = np.linspace(0, 1, n)
    P = A + s[:, None] * (B - A)
    Q = C + s[:, None] * (D - C)
    d = np.linalg.norm(P[:, None] - Q[None], axis=2)
    i, j = np.unravel_index(np.argmin(d), d.shape)
    # refine around the grid minimum
    ss = np.clip(s[i] + np.linspace(-1, 1, 201) / n, 0, 1)
    tt = np.clip(s[j] + np.linspace(-1, 1, 201) / n, 0, 1)
    P = A + ss[:, None] * (B - A)
    Q = C + tt[:, None] * (D - C)
    return np.linalg.norm(P[:, None] - Q[None], axis=2).min()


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
