"""Generated code: same answers as the interpreter, a safe cache, an embeddable bundle that builds."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motionc.compiler import compile_clip
from motionc.robot import load_robot
from motionc.solver.backends import CompiledStepper, InterpretedStepper
from motionc.solver.build import build_key, cached_build
from motionc.solver.options import SolverOptions

from conftest import SHARED_CLIPS

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
@pytest.mark.parametrize("name", SHARED_CLIPS)
def test_compiled_equals_interpreted_on_shared_clips(shared, ruina, name):
    opts = SolverOptions.from_robot(ruina)
    a = compile_clip(shared / "mocap" / name, ruina, opts, backend="interpreted")
    b = compile_clip(shared / "mocap" / name, ruina, opts, backend="compiled")
    assert b.codegen["backend"] == "compiled"
    assert np.abs(a.solution.q - b.solution.q).max() < 1e-9  # every frame, every joint
    for s in ("left", "right"):
        assert np.abs(a.targets.wrist_pos[s] - b.targets.wrist_pos[s]).max() < 1e-9


@pytest.mark.slow
def test_compiled_equals_interpreted_h1_2(shared):
    robot = load_robot(ROOT / "tests" / "robots" / "unitree_h1_2_mjcf.toml")
    opts = SolverOptions.from_robot(robot)
    a = compile_clip(shared / "mocap" / "cmu_max_131_03.bvh", robot, opts, backend="interpreted")
    b = compile_clip(shared / "mocap" / "cmu_max_131_03.bvh", robot, opts, backend="compiled")
    assert np.abs(a.solution.q - b.solution.q).max() < 1e-9


def test_step_and_fk_match(ruina):
    opts = SolverOptions.from_robot(ruina)
    i, c = InterpretedStepper(ruina, opts), CompiledStepper(ruina, opts)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(ruina.limits.lower, ruina.limits.upper)
        for x, y in zip(i.fk(q), c.fk(q), strict=True):
            assert np.abs(np.asarray(x) - np.asarray(y)).max() < 1e-12
        fk = i.fk(rng.uniform(ruina.limits.lower, ruina.limits.upper))
        t = np.concatenate([np.asarray(fk[0]).ravel(), np.asarray(fk[2]).T.ravel(), np.asarray(fk[1]).ravel(),
                            np.asarray(fk[3]).T.ravel(), np.asarray(fk[4]).ravel(), np.asarray(fk[5]).ravel()])
        a = np.asarray(i.step(q, t, 0.01, 1.0)[0]).ravel()
        b = np.asarray(c.step(q, t, 0.01, 1.0)[0]).ravel()
        assert np.abs(a - b).max() < 1e-9


def test_cache_key_and_reuse(ruina, tmp_path, monkeypatch):
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path))
    opts = SolverOptions.from_robot(ruina)
    assert cached_build(ruina, opts) is None
    s1 = CompiledStepper(ruina, opts)
    assert not s1.build.cached
    s2 = CompiledStepper(ruina, opts)
    assert s2.build.cached and s2.build.library == s1.build.library
    assert build_key(ruina, SolverOptions.from_robot(ruina, gain=0.9)) != s1.build.key
    assert build_key(ruina, SolverOptions.from_robot(ruina, qpsol="qrqp")) != s1.build.key
    entries = [p for p in (tmp_path / "codegen").iterdir()]
    assert [p.name for p in entries] == [s1.build.key]


def test_concurrent_builds_do_not_corrupt_the_cache(tmp_path):
    """Three processes start the same build at once: one builds it, the others wait for it and load it."""
    code = ("from motionc.robot import load_robot; from motionc.solver.options import SolverOptions; "
            "from motionc.solver.backends import CompiledStepper; import numpy as np; r = load_robot('ruina'); "
            "s = CompiledStepper(r, SolverOptions.from_robot(r, gain=0.95)); "
            "print(s.build.key, s.build.cached, float(np.asarray(s.fk(r.q_calibration)[0])[2, 0]))")
    env = {**os.environ, "MOTIONC_CACHE": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(3)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    lines = [o[0].split() for o in outs]
    assert len({ln[0] for ln in lines}) == 1 and len({ln[2] for ln in lines}) == 1
    assert sorted(ln[1] for ln in lines) == ["False", "True", "True"]  # built once: the others waited for it
    entries = sorted(p.name for p in (tmp_path / "codegen").iterdir())
    assert entries == [lines[0][0]]  # one entry, no leftover temporary folders


def test_compile_reports_the_build(tmp_path):
    env = {**os.environ, "MOTIONC_CACHE": str(tmp_path / "cache")}
    args = [sys.executable, "-m", "motionc.cli", "compile", str(ROOT / "mocap" / "ellipse.bvh"), "--frames", "0:50",
            "-o", str(tmp_path / "o.h5"), "--force"]
    r1 = subprocess.run(args, capture_output=True, text=True, env=env, cwd=ROOT)
    r2 = subprocess.run(args, capture_output=True, text=True, env=env, cwd=ROOT)
    assert "generated and compiled" in r1.stdout, r1.stdout + r1.stderr
    assert "cached build" in r2.stdout


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is not installed")
@pytest.mark.parametrize("qp, scene", [("daqp", False), ("qrqp", False), ("daqp", True)])
def test_bundle_builds_with_cmake_and_matches_python(tmp_path, qp, scene):
    """The bundle, built outside Python, equals the Python path; also with avoidance and a scene."""
    clip = ROOT / "mocap" / "box_lift.bvh"
    out = tmp_path / "bundle"
    scene_file = ROOT / "mocap" / "box_lift.scene.toml"
    extra = ["--avoid-collisions", "--scene", str(scene_file)] if scene else []
    r = subprocess.run([sys.executable, "-m", "motionc.cli", "codegen", "--robot", "ruina", "--qp", qp, "-o", str(out),
                        "--clip", str(clip), *extra], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert ("scene:lamp" in (out / "README.md").read_text()) == scene
    for f in ("motionc_step.c", "motionc_step.h", "motionc_clip.c", "motionc_clip.h", "example.c",
              "CMakeLists.txt", "README.md"):
        assert (out / f).is_file(), f
    if qp == "daqp":
        assert (out / "third_party" / "daqp" / "LICENSE").is_file()
    build = tmp_path / "build"  # built outside the bundle, with no Python on the path
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    subprocess.run(["cmake", "-S", str(out), "-B", str(build)], check=True, capture_output=True, env=env)
    subprocess.run(["cmake", "--build", str(build)], check=True, capture_output=True, env=env)
    from motionc.sources.bvh import read_bvh

    dt = read_bvh(clip).frame_time
    res = subprocess.run([str(build / "motionc_example"), str(out / "targets.csv"), str(out / "q0.csv"), repr(dt),
                          str(tmp_path / "q.csv"), "3"], capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr
    assert "time per frame" in res.stderr
    q_c = np.loadtxt(tmp_path / "q.csv", delimiter=",", skiprows=1)
    q_py = np.loadtxt(out / "expected_q.csv", delimiter=",", skiprows=1)
    assert q_c.shape == q_py.shape == (540, 14)
    assert np.abs(q_c - q_py).max() < 1e-9
    # and CasADi's interpreter, from the bundle's own inputs, agrees too
    from motionc.solver.backends import InterpretedStepper

    robot = load_robot("ruina")
    opts = SolverOptions.from_robot(robot, qpsol=qp, collision=scene or None, scene=str(scene_file) if scene else None)
    T = np.loadtxt(out / "targets.csv", delimiter=",", skiprows=1)
    q0 = np.loadtxt(out / "q0.csv", delimiter=",", skiprows=1)
    q_i = InterpretedStepper(robot, opts).run(q0, T, dt)
    assert np.abs(q_i - q_c).max() < 1e-9


GENERATED_C = ROOT / "tests" / "data" / "generated_c.json"
_MODES = {"none": dict(collision=False), "self": dict(collision=True), "self+scene": dict(collision=True, scene=True),
          "scene": dict(collision=False, scene=True)}


def test_generated_c_is_pinned(ruina, tmp_path):
    """The generated step C (every solver x collision mode, and qrqp) is byte-identical to the pinned
    hashes: a refactoring of the solver must not change the code it generates. The hashes belong to
    one casadi version; with another installed, the test skips and says so."""
    import hashlib
    import json

    import casadi

    from motionc.solver.build import write_sources
    from motionc.solver.hqp import HQP

    pinned = json.loads(GENERATED_C.read_text())
    if casadi.__version__ != pinned["casadi"]:
        pytest.skip(f"the pinned hashes are of casadi {pinned['casadi']}, {casadi.__version__} is installed")
    scene = str(ROOT / pinned["scene"])
    cases = {f"{s}/{m}": dict(solver=s, **{k: (scene if k == "scene" else v) for k, v in kw.items()})
             for s in ("qp", "wqp", "hqp-original", "hqp-nullspace") for m, kw in _MODES.items()}
    cases["hqp-nullspace/qrqp"] = dict(qpsol="qrqp", collision=False)
    three = (("wrist_position",), ("wrist_orientation",), ("elbow_position",))
    for s in ("hqp-original", "hqp-nullspace"):  # N levels (pinned when they were added)
        cases[f"{s}/levels3"] = dict(solver=s, collision=False, levels=three)
        cases[f"{s}/levels3+self"] = dict(solver=s, collision=True, levels=three)
    assert set(cases) == set(pinned["hashes"])
    changed = []
    for name, kw in cases.items():
        d = tmp_path / name.replace("/", "_")
        write_sources(HQP(ruina, SolverOptions.from_robot(ruina, **kw)), d)
        got = {f: hashlib.sha256((d / f).read_bytes()).hexdigest() for f in ("motionc_step.c", "motionc_step.h")}
        if got != pinned["hashes"][name]:
            changed.append(name)
    assert not changed, f"generated C changed for {changed}"


def _ruina_with(tmp_path: Path, solver_lines: str) -> Path:
    """A copy of Ruina's robot.toml (model path made absolute) with extra `[solver]` lines."""
    from importlib.resources import files

    src = Path(str(files("motionc.robot") / "bundled" / "ruina" / "robot.toml"))
    txt = src.read_text().replace('model = "ruina.xml"', f'model = "{src.parent / "ruina.xml"}"')
    assert "[solver]\n" in txt
    (tmp_path / "robot.toml").write_text(txt.replace("[solver]\n", "[solver]\n" + solver_lines + "\n"))
    return tmp_path / "robot.toml"


@pytest.mark.slow
def test_three_level_robot_config_compiles_and_matches_the_interpreter(tmp_path):
    """`[solver] levels` in robot.toml: [wrist position] > [wrist orientation] > [elbow], code-generated;
    the generated step equals the interpreter on a clip (1e-9), and the file records the levels."""
    from motionc.compiler import to_trajectory
    from motionc.export.trajectory import read_trajectory, write_trajectory

    cfg = _ruina_with(tmp_path, 'levels = [["wrist_position"], ["wrist_orientation"], ["elbow_position"]]')
    robot = load_robot(cfg)
    opts = SolverOptions.from_robot(robot)
    assert opts.levels == (("wrist_position",), ("wrist_orientation",), ("elbow_position",))
    assert build_key(robot, opts) != build_key(robot, SolverOptions.from_robot(robot, levels=opts.levels[:2]))
    clip = ROOT / "mocap" / "box_lift.bvh"
    a = compile_clip(clip, robot, opts, frames="0:150", backend="interpreted")
    b = compile_clip(clip, robot, opts, frames="0:150", backend="compiled")
    assert b.codegen["backend"] == "compiled"
    assert np.abs(a.solution.q - b.solution.q).max() < 1e-9
    assert b.summary["wrist_pos_err_max"] < 1e-3
    t = read_trajectory(write_trajectory(tmp_path / "t.h5", to_trajectory(b)))
    assert "wrist_orientation" in str(t.attrs["solver_options"])


def test_bad_levels_in_robot_config_exit_2_naming_file_and_key(tmp_path):
    cfg = _ruina_with(tmp_path, 'levels = [["wrist_position", "elbow"]]')
    r = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(ROOT / "mocap" / "box_lift.bvh"),
                        "--robot", str(cfg), "-o", str(tmp_path / "x.h5")], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and str(cfg) in err and "'solver.levels'" in err and "'elbow'" in err, err
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["hqp-nullspace", "hqp-original"])
def test_three_levels_with_collision_rows_compiled_equals_interpreted(ruina, solver):
    """N levels compose with the collision rows (per-arm and all-rows variants): the generated step
    equals the interpreter over cross_chest's frames 100-220, where the arms come within influence,
    with [wrist position] > [wrist orientation] > [elbow]. (The step over fixed targets: the passes'
    threshold decisions, e.g. which frame is unreachable, may flip on a last-bit difference.)"""
    levels = (("wrist_position",), ("wrist_orientation",), ("elbow_position",))
    opts = SolverOptions.from_robot(ruina, solver=solver, collision=True, levels=levels)
    c = compile_clip(ROOT / "mocap" / "cross_chest.bvh", ruina, opts, frames="100:220", backend="compiled")
    assert c.summary["frames_collision_slack"] > 0  # the collision rows were active
    T, q0, dt = c.targets.packed(), c.solution.q_start, c.clip.frame_time
    a = InterpretedStepper(ruina, opts).run(q0, T, dt)
    b = CompiledStepper(ruina, opts).run(q0, T, dt)
    assert np.abs(a - b).max() < 1e-9



@pytest.mark.slow
def test_a_qp_ending_without_success_fails_the_frame_in_both_backends(ruina):
    """A QP that stops without success (here: daqp's iteration limit at 8, on cross_chest's frames
    where the arms come within influence, 3-level hqp-original with collision rows) fails its step in
    both backends: the frame holds its configuration and is flagged. The interpreter used to go on with
    the QP's last iterate (0.66 rad from the generated step, which held 111 of the 120 frames)."""
    levels = (("wrist_position",), ("wrist_orientation",), ("elbow_position",))
    base = SolverOptions.from_robot(ruina, solver="hqp-original", collision=True, levels=levels)
    c = compile_clip(ROOT / "mocap" / "cross_chest.bvh", ruina, base, frames="100:220", backend="compiled")
    T, q0, dt = c.targets.packed(), c.solution.q_start, c.clip.frame_time
    opts = SolverOptions.from_robot(ruina, solver="hqp-original", collision=True, levels=levels,
                                    qpsol_options={"daqp": {"iter_limit": 8}})
    ia, cb = InterpretedStepper(ruina, opts), CompiledStepper(ruina, opts)
    a, b = ia.run(q0, T, dt), cb.run(q0, T, dt)
    assert 0 < cb.last_failed.sum() < len(T)  # some QPs stopped short, not all
    np.testing.assert_array_equal(ia.last_failed, cb.last_failed)
    np.testing.assert_array_equal(ia.last_slack == 0, cb.last_slack == 0)
    assert np.abs(a - b).max() < 1e-9
    held = np.flatnonzero(cb.last_failed)
    held = held[held > 0]
    np.testing.assert_array_equal(b[held], b[held - 1])  # a failed frame keeps the configuration


def test_generated_clearance_and_batch_runs_match_the_interpreter(ruina):
    """The library's search helpers (runtime/motionc_search.c): the generated clearance equals
    `robot.collision.clearance_function` (CasADi's VM) over random configurations, colliding ones
    included; a batch of short runs (`run_last`, one C call) equals the interpreter's run by run;
    a library built without collision pairs has no clearance."""
    from motionc.robot.collision import clearance_function, load_collision

    opts = SolverOptions.from_robot(ruina, collision=True)
    c = CompiledStepper(ruina, opts)
    assert c.has_clearance
    rng = np.random.default_rng(5)
    Q = rng.uniform(ruina.limits.lower, ruina.limits.upper, (600, ruina.nq))
    ref = clearance_function(ruina, load_collision(ruina))(Q)
    assert (ref < 0).sum() > 50 and (ref > 0).sum() > 50  # both sides of d_safe are exercised
    assert np.abs(c.clearance(Q) - ref).max() < 1e-12
    assert c.clearance(Q[:0]).shape == (0,)
    i = InterpretedStepper(ruina, opts)
    T = np.empty((6, 30))  # reachable targets: the poses of 6 configurations, in the target layout
    assert c.lib.motionc_fk_frames(6, np.ascontiguousarray(Q[:6]).ctypes.data, T.ctypes.data) == 0
    Tm = np.repeat(T[:, None], 5, axis=1)
    Q0 = Q[6:12]
    a, b = i.run_last(Q0, Tm, 1.0, 1e6), c.run_last(Q0, Tm, 1.0, 1e6)
    assert np.abs(a - b).max() < 1e-9 and np.abs(a - Q0).max() > 1e-3  # the runs moved
    # sweeps: the generated one equals the interpreter's, both with starts that meet
    S = np.stack([Q0[0], Q0[0] + 1e-9, Q0[1]])
    sw_c, sw_i = c.sweep(S, T, 4, 1.0, 1e6, 1e-9, 1e-6), i.sweep(S, T, 4, 1.0, 1e6, 1e-9, 1e-6)
    assert sw_c.shape == (6, 3, ruina.nq) and np.abs(sw_c - sw_i).max() < 1e-9
    assert c.last_sweep_steps == i.last_sweep_steps < 3 * 6 * 4
    assert not CompiledStepper(ruina, SolverOptions.from_robot(ruina, collision=False)).has_clearance
