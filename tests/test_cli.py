"""The command line as a user drives it: a real subprocess, real files, exit codes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

ROOT = Path(__file__).resolve().parent.parent
BOX = ROOT / "mocap" / "box_lift.bvh"


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "motionc.cli", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, env=os.environ.copy(), timeout=300)


def test_version_and_help():
    r = run("--version")
    assert r.returncode == 0 and "motionc" in r.stdout
    for cmd in ([], ["compile"], ["inspect"], ["robots"], ["samples"]):
        r = run(*cmd, "--help")
        assert r.returncode == 0 and "Usage" in r.stdout, cmd


def test_robots_lists_ruina():
    r = run("robots")
    assert r.returncode == 0 and "ruina" in r.stdout and "14 active joints" in r.stdout


def test_compile_and_inspect(tmp_path):
    out = tmp_path / "box.h5"
    r = run("compile", str(BOX), "-o", str(out), "--frames", "0:200")
    assert r.returncode == 0, r.stderr
    for word in ("frames", "wrist error mean", "elbow error", "frames clamped", "frames/s"):
        assert word in r.stdout
    with h5py.File(out) as f:
        assert f.attrs["format"] == "motionc.trajectory"
        assert f["ik/q"].shape == (200, 14)
        assert f.attrs["control_rate"] == 500.0 and f.attrs["limits_policy"] == "time-scale"
        assert f["q"].shape == f["qd"].shape == f["qdd"].shape and f["q"].shape[0] >= 199 / 60 * 500
    assert "peak / limit" in r.stdout
    r = run("inspect", str(out))
    assert r.returncode == 0 and "/ik/q" in r.stdout and "wrist_pos_err_mean" in r.stdout
    assert "peak jerk" in r.stdout and "500.0 Hz" in r.stdout
    # an existing output is kept unless --force
    before = out.read_bytes()
    r = run("compile", str(BOX), "-o", str(out), "--frames", "0:100")
    assert r.returncode == 2 and "--force" in r.stderr
    assert out.read_bytes() == before
    r = run("compile", str(BOX), "-o", str(out), "--frames", "0:100", "--force")
    assert r.returncode == 0
    with h5py.File(out) as f:
        assert f["ik/q"].shape == (100, 14)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_default_output_path(tmp_path):
    r = run("compile", str(BOX), "--frames", "0:50", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "outputs" / "box_lift.ruina.h5").is_file()


def _one_line_error(r: subprocess.CompletedProcess, *words: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in lines[0], lines[0]


def _file(name: str, text: str | None):
    def make(d: Path) -> Path:
        p = d / name
        if text is not None:
            p.write_text(text)
        return p
    return make


@pytest.mark.parametrize("make, words", [
    (_file("missing.bvh", None), ["missing.bvh", "not found"]),
    (_file("bad.bvh", "HIERARCHY\nROOT a\n{\n OFFSET 0 0\n"), ["bad.bvh"]),
    (_file("empty.bvh", ""), ["empty.bvh", "MOTION"]),
    (_file("noarms.bvh", BOX.read_text().replace("_hand", "_paw")), ["noarms.bvh", "missing roles", "joint-map"]),
    (_file("clip.c3d", "x"), ["clip.c3d", "C3D"]),
])
def test_bad_clips(tmp_path, make, words):
    clip = make(tmp_path)
    _one_line_error(run("compile", str(clip), "-o", str(tmp_path / "o.h5")), *words)
    assert not (tmp_path / "o.h5").exists()


def test_bad_options(tmp_path):
    o = str(tmp_path / "o.h5")
    _one_line_error(run("compile", str(BOX), "--robot", "nosuchbot", "-o", o), "nosuchbot", "unknown robot")
    _one_line_error(run("compile", str(BOX), "--frames", "9:x", "-o", o), "--frames")
    _one_line_error(run("compile", str(BOX), "--frames", "5000:6000", "-o", o), "--frames")
    _one_line_error(run("compile", str(BOX), "--units", "parsec", "-o", o), "--units")
    _one_line_error(run("compile", str(BOX), "--units", "3", "-o", o), "--units", "m long (a human")  # a 1.7 m arm
    _one_line_error(run("compile", str(BOX), "--joint-map", str(tmp_path / "nomap.toml"), "-o", o), "nomap.toml")
    _one_line_error(run("compile", str(BOX), "-o", str(tmp_path / "no" / "dir" / "o.h5")), "does not exist")
    _one_line_error(run("inspect", str(BOX)), "box_lift.bvh")
    cfg = tmp_path / "robot.toml"
    ruina_toml = ROOT / "motionc" / "robot" / "bundled" / "ruina" / "robot.toml"
    cfg.write_text(ruina_toml.read_text().replace('model = "ruina.xml"', 'model = "nothere.xml"'))
    _one_line_error(run("compile", str(BOX), "--robot", str(cfg), "-o", o), "nothere.xml")
    cfg.write_text("this is = not toml [")
    _one_line_error(run("compile", str(BOX), "--robot", str(cfg), "-o", o), "robot.toml", "TOML")


@pytest.mark.parametrize("args, words", [
    (["compile", "x.bvh", "--solver", "foo"], ["--solver", "'foo'", "hqp-nullspace"]),
    (["compile", "x.bvh", "--jobs", "-1"], ["--jobs", "-1"]),
    (["compile", "x.bvh", "--rate", "abc"], ["--rate", "'abc'"]),
    (["compile", "x.bvh", "--executor", "ray"], ["--executor", "'ray'", "dask"]),
    (["compile", "x.bvh", "--no-such-option"], ["--no-such-option"]),
    (["compile"], ["PATHS"]),
    (["robot", "init", "m.xml", "-o"], ["'-o'"]),
    (["nosuchcommand"], ["nosuchcommand"]),
])
def test_click_usage_errors_are_one_line(args, words):
    """What click refuses (an option's type or choices, an unknown option or command, a missing
    argument) is one line naming it with exit 2, as motionc's own errors are, not click's 4 lines."""
    _one_line_error(run(*args), *words)


def test_robot_folder_and_h1_2(shared, tmp_path):
    out = tmp_path / "h1.h5"
    r = run("compile", str(BOX), "--robot", str(ROOT / "tests" / "robots" / "unitree_h1_2_urdf.toml"),
            "-o", str(out), "--frames", "0:120")
    assert r.returncode == 0, r.stderr
    assert "Visual material" not in r.stderr  # urdfdom's noise is silenced
    r = run("compile", str(BOX), "--robot", str(ROOT / "motionc" / "robot" / "bundled" / "ruina"), "-o", str(out),
            "--force", "--frames", "0:60")
    assert r.returncode == 0, r.stderr
