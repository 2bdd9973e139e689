"""Nothing lost, nothing silently wrong (issue 16): output paths, concurrency, signals, the code cache,
trajectory files given to validate/inspect, option bounds, the C bundle's API.

Every CLI attack asserts the exit code, a one-line message naming the file or option, and that no
file was lost, clobbered or left behind (no temporary file). Signals are real signals sent to real
subprocesses; `MOTIONC_TEST_PAUSE_IN_WRITE` (test-only, motionc.fsio) holds the writer inside the
HDF5 write so the signal lands there deterministically. docs/robustness.md maps guarantees to tests.
"""

from __future__ import annotations

import os
import shutil
import signal
import stat
import struct
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from pauses import wait_for_pause

from motionc import fsio
from motionc.errors import MotioncError

ROOT = Path(__file__).resolve().parent.parent
BOX = ROOT / "mocap" / "box_lift.bvh"
SCENE = ROOT / "mocap" / "box_lift.scene.toml"
RUINA = ROOT / "motionc" / "robot" / "bundled" / "ruina"
SHORT = ("--frames", "0:60")


def _env(**kw) -> dict:
    return {**os.environ, **{k: str(v) for k, v in kw.items()}}


def _cli(*args, env=None, cwd=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "motionc.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT, env=env or os.environ.copy(), timeout=timeout)


def _popen(*args, env=None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "motionc.cli", *map(str, args)], cwd=ROOT,
                            env=env or os.environ.copy(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _one_line(err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err, err
    for w in words:
        assert w in lines[0], (w, err)


def _temps(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.endswith(fsio.TMP_SUFFIX)]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def good_h5(tmp_path_factory) -> Path:
    """A short compiled trajectory (written once per module)."""
    out = tmp_path_factory.mktemp("good") / "box.h5"
    r = _cli("compile", BOX, "-o", out, *SHORT)
    assert r.returncode == 0, r.stderr
    return out


# -- output paths ---------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["dev_null", "symlink_to_dev_null", "folder", "fifo"])
def test_output_that_is_not_a_regular_file_is_refused(tmp_path, kind):
    target = {"dev_null": Path("/dev/null"), "symlink_to_dev_null": tmp_path / "o.h5", "folder": tmp_path / "d.h5",
              "fifo": tmp_path / "f.h5"}[kind]
    if kind == "symlink_to_dev_null":
        target.symlink_to("/dev/null")
    elif kind == "folder":
        target.mkdir()
        (target / "keep.txt").write_text("mine")
    elif kind == "fifo":
        os.mkfifo(target)
    before = os.stat(target)
    r = _cli("compile", BOX, "-o", target, "--force", *SHORT)
    assert r.returncode == 2
    _one_line(r.stderr, str(target), "not writing over it")
    after = os.stat(target)
    assert (after.st_ino, stat.S_IFMT(after.st_mode)) == (before.st_ino, stat.S_IFMT(before.st_mode))
    if kind == "folder":
        assert (target / "keep.txt").read_text() == "mine"
    assert not _temps(tmp_path)


@pytest.fixture()
def robot_copy(tmp_path) -> Path:
    d = tmp_path / "robot"
    shutil.copytree(RUINA, d)
    return d


@pytest.mark.parametrize("which", ["clip", "clip_hardlink", "clip_symlink", "robot_config", "robot_model", "scene",
                                   "joint_map"])
def test_output_over_an_input_is_refused(tmp_path, robot_copy, which):
    clip = tmp_path / "clip.bvh"
    shutil.copy(BOX, clip)
    scene = tmp_path / "scene.toml"
    shutil.copy(SCENE, scene)
    jmap = tmp_path / "map.toml"
    shutil.copy(ROOT / "motionc" / "sources" / "skeletons" / "motionc.toml", jmap)
    extra = []
    target = {"clip": clip, "robot_config": robot_copy / "robot.toml", "robot_model": robot_copy / "ruina.xml",
              "scene": scene, "joint_map": jmap, "clip_hardlink": tmp_path / "hard.h5",
              "clip_symlink": tmp_path / "soft.h5"}[which]
    if which == "clip_hardlink":
        os.link(clip, target)
    if which == "clip_symlink":
        target.symlink_to(clip)
    if which == "scene":
        extra = ["--scene", scene]
    if which == "joint_map":
        extra = ["--joint-map", jmap]
    before = _snapshot(tmp_path)
    r = _cli("compile", clip, "--robot", robot_copy / "robot.toml", "-o", target, "--force", *SHORT, *extra)
    assert r.returncode == 2, r.stdout + r.stderr
    _one_line(r.stderr, str(target), "input of this command")
    assert _snapshot(tmp_path) == before
    assert not _temps(tmp_path) and not _temps(robot_copy)


@pytest.mark.parametrize("option", ["clip", "--scene", "--joint-map"])
def test_a_device_as_input_is_refused_before_reading(tmp_path, option):
    """/dev/zero never ends: reading it would exhaust memory (it did: MemoryError for a scene)."""
    args = ["compile", "/dev/zero" if option == "clip" else BOX, "-o", tmp_path / "o.h5", *SHORT]
    if option != "clip":
        args += [option, "/dev/zero"]
    r = _cli(*args, timeout=60)
    assert r.returncode == 2
    _one_line(r.stderr, "/dev/zero", "not a regular file")
    assert list(tmp_path.iterdir()) == []


def test_existing_output_needs_force_and_missing_folder(tmp_path, good_h5):
    out = tmp_path / "o.h5"
    out.write_bytes(b"precious")
    r = _cli("compile", BOX, "-o", out, *SHORT)
    assert r.returncode == 2
    _one_line(r.stderr, str(out), "--force")
    assert out.read_bytes() == b"precious"
    r = _cli("compile", BOX, "-o", tmp_path / "nope" / "o.h5", *SHORT)
    assert r.returncode == 2
    _one_line(r.stderr, str(tmp_path / "nope"), "does not exist")
    # a "folder" that is a file is named as such (it was "does not exist"), for a file and a folder output
    r = _cli("compile", BOX, "-o", out / "o.h5", *SHORT)
    assert r.returncode == 2
    _one_line(r.stderr, str(out), "is not a folder")
    r = _cli("robot", "init", RUINA / "ruina.xml", "-o", out / "myrobot")
    assert r.returncode == 2
    _one_line(r.stderr, str(out), "is not a folder")
    assert out.read_bytes() == b"precious"


def test_two_writers_without_force_the_loser_exits_2(tmp_path):
    """A pauses inside its write; B writes the same output meanwhile; A then finds it and exits 2.
    A is stopped (SIGSTOP) while B runs, so on a loaded machine A's pause cannot end before B commits."""
    out = tmp_path / "o.h5"
    a = _popen("compile", BOX, "-o", out, *SHORT, env=_env(MOTIONC_TEST_PAUSE_IN_WRITE=3))
    tmp = wait_for_pause(a)
    a.send_signal(signal.SIGSTOP)
    try:
        assert tmp.is_file() and tmp.parent == tmp_path and not out.exists()
        b = _cli("compile", BOX, "-o", out, "--frames", "0:80")
    finally:
        a.send_signal(signal.SIGCONT)
    assert b.returncode == 0, b.stderr
    b_bytes = out.read_bytes()
    _, err = a.communicate(timeout=120)
    assert a.returncode == 2
    _one_line(err, str(out), "another process")
    assert out.read_bytes() == b_bytes  # B's result kept, not clobbered
    with h5py.File(out) as f:
        assert f["ik/q"].shape[0] == 80
    assert not _temps(tmp_path)


@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "interrupted"),
                                             (signal.SIGTERM, 143, "terminated"), (signal.SIGHUP, 129, "SIGHUP")])
def test_signal_during_the_hdf5_write_keeps_the_old_output(tmp_path, good_h5, sig, code, word):
    out = tmp_path / "o.h5"
    shutil.copy(good_h5, out)
    before = out.read_bytes()
    p = _popen("compile", BOX, "-o", out, "--force", "--frames", "0:90", env=_env(MOTIONC_TEST_PAUSE_IN_WRITE=60))
    tmp = wait_for_pause(p)
    assert tmp.is_file() and tmp.stat().st_size > 0  # really inside the write, the file half written
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    _one_line(err, word)
    assert out.read_bytes() == before
    assert not _temps(tmp_path) and sorted(x.name for x in tmp_path.iterdir()) == ["o.h5"]


def test_sigint_while_h5py_builds_the_file_is_held_until_it_returns(tmp_path, good_h5):
    """h5py can swallow a KeyboardInterrupt ("Exception ignored in __dealloc__"): the signal is held
    while the in-memory image is built, then ends the run: exit 130, one line, old output intact."""
    out = tmp_path / "o.h5"
    shutil.copy(good_h5, out)
    before = out.read_bytes()
    p = _popen("compile", BOX, "-o", out, "--force", *SHORT, env=_env(MOTIONC_TEST_PAUSE_IN_IMAGE=60))
    wait_for_pause(p, "image")  # the pause stands for an h5py call: it returns 0.2 s after the signal
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    # held until the "call" returned, then raised from our code (not a time bound: no race on a loaded machine)
    assert err.startswith("motionc: test pause in image ended with a signal held\n"), err
    _one_line(err.split("\n", 1)[1], "interrupted")
    assert out.read_bytes() == before and not _temps(tmp_path)


def test_stale_temporary_file_of_a_killed_run_is_removed(tmp_path, good_h5):
    out = tmp_path / "o.h5"
    shutil.copy(good_h5, out)
    before = out.read_bytes()
    p = _popen("compile", BOX, "-o", out, "--force", *SHORT, env=_env(MOTIONC_TEST_PAUSE_IN_WRITE=60))
    tmp = wait_for_pause(p)
    p.kill()  # SIGKILL: nothing can clean up
    p.wait(timeout=30)
    assert tmp.is_file() and out.read_bytes() == before
    live = tmp_path / f".o.h5.{os.getpid()}-0123abcd{fsio.TMP_SUFFIX}"  # a live process's: kept
    live.write_bytes(b"x")
    r = _cli("compile", BOX, "-o", out, "--force", *SHORT)
    assert r.returncode == 0, r.stderr
    assert not tmp.exists() and live.exists()
    assert _temps(tmp_path) == [live]


def test_sigterm_during_a_cache_build_leaves_no_folder(tmp_path):
    cache = tmp_path / "cache"
    p = subprocess.Popen([sys.executable, "-m", "motionc.cli", "compile", BOX, "-o", tmp_path / "o.h5", *SHORT,
                          "--qp", "qrqp"], cwd=ROOT, env=_env(MOTIONC_CACHE=cache),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    codegen = cache / "codegen"
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and not (codegen.is_dir() and _temps(codegen)):
        assert p.poll() is None, p.communicate()
        time.sleep(0.01)
    assert _temps(codegen), "no build folder appeared"
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143, err
    _one_line(err, "terminated")
    assert list(codegen.iterdir()) == []  # neither a temporary folder nor a partial entry
    assert not (tmp_path / "o.h5").exists()


def test_disk_full_during_the_write_is_one_line_and_keeps_the_old_output(tmp_path, good_h5):
    """RLIMIT_FSIZE makes every write past 64 KiB fail with EFBIG, as a full disk fails with ENOSPC."""
    import resource

    out = tmp_path / "o.h5"
    shutil.copy(good_h5, out)
    before = out.read_bytes()

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))

    r = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", BOX, "-o", out, "--force", *SHORT],
                       capture_output=True, text=True, cwd=ROOT, preexec_fn=limit, timeout=300)
    assert r.returncode == 2, r.stdout + r.stderr
    _one_line(r.stderr, str(out), "could not write the output", "File too large")
    assert out.read_bytes() == before and not _temps(tmp_path)


def test_long_output_name(tmp_path):
    out = tmp_path / ("x" * 250 + ".h5")  # a legal name; its temporary name must stay legal too
    r = _cli("compile", BOX, "-o", out, *SHORT)
    assert r.returncode == 0, r.stderr
    assert out.is_file() and not _temps(tmp_path)


def test_fsio_folder_swap_and_refusals(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    d = tmp_path / "rep"
    with fsio.atomic_folder(d) as t:
        (t / "summary.json").write_text("1")
    with fsio.atomic_folder(d, replace_ok=lambda f: True) as t:
        (t / "summary.json").write_text("2")
    assert (d / "summary.json").read_text() == "2" and not _temps(tmp_path)
    with pytest.raises(MotioncError, match="not empty"):
        with fsio.atomic_folder(d) as t:
            pass
    with pytest.raises(RuntimeError):  # a failure inside: the old folder stays, no temporary folder
        with fsio.atomic_folder(d, replace_ok=lambda f: True) as t:
            (t / "summary.json").write_text("3")
            raise RuntimeError
    assert (d / "summary.json").read_text() == "2" and not _temps(tmp_path)
    with pytest.raises(MotioncError, match="current folder"):
        fsio.check_folder(".")
    # a folder moved aside by a process killed between the two renames is put back
    aside = tmp_path / f".lost.999999999-0123abcd.old{fsio.TMP_SUFFIX}"
    aside.mkdir()
    (aside / "a.txt").write_text("kept")
    fsio.clean_stale(tmp_path)
    assert (tmp_path / "lost" / "a.txt").read_text() == "kept"


# -- the code cache -------------------------------------------------------------------------------

def _flip_a_double(lib: Path, values) -> str:
    """Change one double constant of the library (one the generated code holds, e.g. a joint limit)."""
    data = bytearray(lib.read_bytes())
    for v in values:
        b = struct.pack("<d", float(v))
        i = data.find(b)
        if i >= 0 and v != 0:
            data[i:i + 8] = struct.pack("<d", float(v) * 0.5)
            lib.write_bytes(bytes(data))
            return f"double {v!r} at byte {i}"
    raise AssertionError("no known double found in the library")


@pytest.fixture(scope="module")
def built_cache(tmp_path_factory) -> Path:
    """A fresh cache after one compile (its code-generation entry whole), and the interpreted backend's
    trajectory of the same compile (i.h5), the reference a rebuilt library must match."""
    d = tmp_path_factory.mktemp("built_cache")
    env = _env(MOTIONC_CACHE=d / "cache")
    r = _cli("compile", BOX, "-o", d / "a.h5", *SHORT, env=env)
    assert r.returncode == 0, r.stderr
    assert "generated and compiled" in r.stdout and len(list((d / "cache" / "codegen").iterdir())) == 1
    r = _cli("compile", BOX, "-o", d / "i.h5", *SHORT, "--backend", "interpreted", env=env)
    assert r.returncode == 0, r.stderr
    return d


@pytest.mark.parametrize("damage", ["flip_double", *[pytest.param(d, marks=pytest.mark.slow)
                                                     for d in ("truncate", "empty", "remove", "partial")]])
def test_damaged_cached_library_is_rebuilt_and_correct(tmp_path, ruina, built_cache, damage):
    cache = tmp_path / "cache"
    shutil.copytree(built_cache / "cache", cache, symlinks=True)  # a whole entry, damaged below
    env = _env(MOTIONC_CACHE=cache)
    (entry,) = (cache / "codegen").iterdir()
    lib = entry / "libmotionc.so"
    if damage == "flip_double":
        _flip_a_double(lib, np.concatenate([ruina.limits.lower, ruina.limits.upper, ruina.limits.velocity]))
    elif damage == "truncate":
        lib.write_bytes(lib.read_bytes()[: lib.stat().st_size // 2])
    elif damage == "empty":
        lib.write_bytes(b"")
    elif damage == "remove":
        lib.unlink()
    else:
        (entry / "build.json").unlink()
    r = _cli("compile", BOX, "-o", tmp_path / "b.h5", *SHORT, env=env)
    assert r.returncode == 0, r.stderr
    _one_line(r.stderr, f"cache entry {entry} was damaged", "rebuilt")
    assert "generated and compiled" in r.stdout
    with h5py.File(tmp_path / "b.h5") as b, h5py.File(built_cache / "i.h5") as i:
        assert np.abs(b["ik/q"][()] - i["ik/q"][()]).max() < 1e-9
    assert [p.name for p in (cache / "codegen").iterdir()] == [entry.name]  # rebuilt in place, nothing left


@pytest.mark.parametrize("damage, reason", [("truncate", "truncated"), ("empty", "emptied"), ("remove", "removed"),
                                            ("partial", "partial entry"), ("bad_json", "unreadable"),
                                            ("flip", "changed: sha256")])
def test_damaged_helper_entry_is_rebuilt_with_one_line(tmp_path, monkeypatch, capfd, damage, reason):
    from motionc.native import MANIFEST, build_helper, entry_damage

    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path))
    lib = build_helper("motionc_parse")
    final = lib.parent
    good = lib.read_bytes()
    capfd.readouterr()
    if damage == "truncate":
        lib.write_bytes(good[:1000])
    elif damage == "empty":
        lib.write_bytes(b"")
    elif damage == "remove":
        lib.unlink()
    elif damage == "partial":
        (final / MANIFEST).unlink()
    elif damage == "bad_json":
        (final / MANIFEST).write_text("{not json")
    else:
        b = bytearray(good)
        b[len(b) // 2] ^= 0xFF
        lib.write_bytes(bytes(b))
    assert reason in entry_damage(final, lib)
    assert build_helper("motionc_parse") == lib
    err = capfd.readouterr().err
    _one_line(err, f"cache entry {final} was damaged", reason, "rebuilt")
    assert entry_damage(final, lib) is None and lib.read_bytes() == good
    assert sorted(p.name for p in final.parent.iterdir()) == [final.name]  # no temporary folder left


# -- validate and inspect check the file ----------------------------------------------------------

def _mutate(src: Path, dst: Path, how: str) -> None:
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        if how == "nan_q":
            q = f["q"][()]
            q[5, 2] = np.nan
            f["q"][...] = q
        elif how == "time_not_increasing":
            t = f["time"][()]
            t[10] = t[9]
            f["time"][...] = t
        elif how == "missing_ik_q":
            del f["ik/q"]
        elif how == "q_wrong_shape":
            q = f["q"][()]
            del f["q"]
            f["q"] = q[:, :-1]
        elif how == "newer_version":
            f.attrs["format_version"] = 99
        elif how == "not_motionc":
            f.attrs["format"] = "something.else"
        elif how == "model_sha":
            f.attrs["model_sha256"] = "0" * 64
        elif how == "locked_bad":
            f.attrs["locked_joints"] = '{"torso": "x"}'
        elif how == "huge_dataset":  # declared, never written: a few KB on disk
            f.create_dataset("junk", shape=(2**40,), dtype="f8", chunks=(1024,))
        elif how == "inf_target":
            t = f["targets/left_wrist_pos"][()]
            t[3, 0] = np.inf
            f["targets/left_wrist_pos"][...] = t


@pytest.mark.parametrize("how, words", [
    ("nan_q", ["/q", "non-finite"]), ("time_not_increasing", ["/time", "strictly increasing"]),
    ("missing_ik_q", ["/ik/q", "missing"]), ("q_wrong_shape", ["/q", "shape"]),
    ("newer_version", ["format_version 99"]), ("not_motionc", ["not a motionc.trajectory"]),
    ("model_sha", ["robot model changed", "--allow-model-change"]), ("inf_target", ["targets/left_wrist_pos"]),
    ("locked_bad", ["locked_joints"]), ("huge_dataset", ["/junk", "GiB"])])
def test_validate_and_inspect_refuse_a_file_they_cannot_trust(tmp_path, good_h5, how, words):
    bad = tmp_path / "bad.h5"
    _mutate(good_h5, bad, how)
    for cmd in (["validate", bad, "--no-video"], ["inspect", bad]):
        r = _cli(*cmd)
        assert r.returncode == 2, (cmd, r.stdout, r.stderr)
        _one_line(r.stderr, *words)
        if how != "model_sha":
            assert str(bad) in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.h5"]  # no report folder, nothing else


def test_a_file_naming_a_device_as_its_scene_is_refused(tmp_path, good_h5):
    bad = tmp_path / "s.h5"
    shutil.copy(good_h5, bad)
    with h5py.File(bad, "r+") as f:
        f.attrs["scene"] = "/dev/zero"
    r = _cli("validate", bad, "--no-video", timeout=120)
    assert r.returncode == 2
    _one_line(r.stderr, "/dev/zero", "not a regular file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]


def test_unusable_cache_folder_is_one_line(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = _cli("compile", BOX, "-o", tmp_path / "o.h5", *SHORT, env=_env(MOTIONC_CACHE=f))
    assert r.returncode == 2
    _one_line(r.stderr, str(f), "cache folder", "MOTIONC_CACHE")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_model_change_can_be_allowed_with_a_warning(tmp_path, good_h5):
    bad = tmp_path / "m.h5"
    _mutate(good_h5, bad, "model_sha")
    r = _cli("validate", bad, "--no-video", "--allow-model-change")
    assert r.returncode in (0, 1), r.stderr
    assert "warning" in r.stderr and "robot model changed" in r.stderr
    assert (tmp_path / "m.report" / "summary.json").is_file()
    r = _cli("inspect", bad, "--allow-model-change")
    assert r.returncode == 0 and "warning" in r.stderr


@pytest.mark.parametrize("fps", ["0", "-5", "nan", "inf", "1e9"])
def test_validate_fps_out_of_range(tmp_path, good_h5, fps):
    f = tmp_path / "v.h5"
    shutil.copy(good_h5, f)
    r = _cli("validate", f, "--fps", fps)
    assert r.returncode == 2
    _one_line(r.stderr, "--fps")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.h5"]


def test_report_folder_safety(tmp_path, good_h5):
    f = tmp_path / "v.h5"
    shutil.copy(good_h5, f)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    r = _cli("validate", f, "--no-video", "-o", mine)
    assert r.returncode == 2
    _one_line(r.stderr, str(mine), "not empty")
    assert _snapshot(mine) == {"notes.txt": b"mine"}
    r = _cli("validate", f, "--no-video", "-o", f)  # the input as the report folder
    assert r.returncode == 2
    _one_line(r.stderr, str(f))
    assert f.read_bytes() == good_h5.read_bytes()
    old = tmp_path / "v.report"  # an earlier report (with a video) is replaced by the next one
    old.mkdir()
    (old / "summary.json").write_text("old")
    (old / "video.mp4").write_bytes(b"old")
    r = _cli("validate", f, "--no-video")
    assert r.returncode in (0, 1), r.stderr
    assert sorted(p.name for p in old.iterdir()) == ["joints.png", "summary.json", "tasks.png"]
    assert (old / "summary.json").read_text().startswith("{")
    assert not _temps(tmp_path)


@pytest.mark.parametrize("target", ["/dev/null", "missing.h5", "folder"])
def test_inspect_of_something_that_is_not_a_file(tmp_path, target):
    p = Path(target) if target.startswith("/") else tmp_path / target
    if target == "folder":
        p.mkdir()
    r = _cli("inspect", p)
    assert r.returncode == 2
    _one_line(r.stderr, str(p))


def test_inspect_into_a_closed_pipe_ends_quietly(good_h5):
    r_fd, w_fd = os.pipe()
    os.close(r_fd)  # the reader is gone before motionc writes a byte: every write fails with EPIPE
    p = subprocess.run([sys.executable, "-m", "motionc.cli", "inspect", str(good_h5)], stdout=w_fd,
                       stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=120)
    os.close(w_fd)
    assert p.returncode == 141 and p.stderr == "", p.stderr
    sh = subprocess.run(f"{sys.executable} -m motionc.cli inspect {good_h5} | head -1", shell=True, cwd=ROOT,
                        capture_output=True, text=True, timeout=120)
    assert sh.stdout.count("\n") == 1 and "motionc.trajectory" in sh.stdout and sh.stderr == "", sh.stderr


# -- bounds ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("rate, words", [("1e9", ["--rate", "<= 100000 Hz"]), ("0", ["--rate"]), ("-5", ["--rate"]),
                                         ("nan", ["--rate"]), ("1e-9", ["--rate", "at least 2"])])
def test_rate_out_of_bounds_is_refused_before_allocating(tmp_path, rate, words):
    t0 = time.monotonic()
    r = _cli("compile", BOX, "-o", tmp_path / "o.h5", "--rate", rate, *SHORT)
    assert r.returncode == 2, r.stdout
    _one_line(r.stderr, *words)
    assert time.monotonic() - t0 < 60
    assert list(tmp_path.iterdir()) == []


def test_sample_bound_states_the_limit():
    from motionc.bounds import MAX_SAMPLE_VALUES, check_samples

    assert check_samples(9.0, 500.0, 14) == 4501
    with pytest.raises(MotioncError, match=f"{MAX_SAMPLE_VALUES:,}"):
        check_samples(3600.0, 50_000.0, 14)
    with pytest.raises(MotioncError, match="at least 2"):
        check_samples(9.0, 0.1, 14)


def test_codegen_checks_every_input_before_writing(tmp_path):
    out = tmp_path / "bundle"
    r = _cli("codegen", "-o", out, "--clip", tmp_path / "missing.bvh")
    assert r.returncode == 2
    _one_line(r.stderr, "missing.bvh")
    assert list(tmp_path.iterdir()) == []  # no bundle, no temporary folder
    r = _cli("codegen", "-o", out, "--scene", tmp_path / "missing.toml")
    assert r.returncode == 2 and list(tmp_path.iterdir()) == []
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "a.c").write_text("int main(void){return 0;}")
    r = _cli("codegen", "-o", mine, "--force")  # --force replaces only a bundle motionc wrote
    assert r.returncode == 2
    _one_line(r.stderr, str(mine), "not a motionc bundle")
    assert _snapshot(mine) == {"a.c": b"int main(void){return 0;}"}
    clip = tmp_path / "clip.bvh"
    shutil.copy(BOX, clip)
    r = _cli("codegen", "-o", tmp_path, "--clip", clip, "--force")  # a folder holding an input
    assert r.returncode == 2
    _one_line(r.stderr, "input of this command")
    assert clip.read_bytes() == BOX.read_bytes()


def test_export_targets_and_fps(tmp_path, good_h5):
    f = tmp_path / "t.h5"
    shutil.copy(good_h5, f)
    before = f.read_bytes()
    for out, words in ((Path("/dev/null"), ["/dev/null", "not writing over it"]), (f, ["input of this command"])):
        r = _cli("export", f, "-f", "csv", "-o", out, "--force")
        assert r.returncode == 2
        _one_line(r.stderr, str(out), *words)
    for fps in ("0", "-1", "nan", "1e9"):
        r = _cli("export", f, "-f", "csv", "--fps", fps)
        assert r.returncode == 2
        _one_line(r.stderr, "--fps")
    assert f.read_bytes() == before and stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.h5"]


def test_samples_options_and_targets(tmp_path):
    for fps in ("0", "-1", "nan", "1e9"):
        r = _cli("samples", "-o", tmp_path / "s", "--fps", fps)
        assert r.returncode == 2
        _one_line(r.stderr, "--fps")
    f = tmp_path / "file"
    f.write_text("x")
    r = _cli("samples", "-o", f)
    assert r.returncode == 2 and f.read_text() == "x"
    _one_line(r.stderr, str(f))
    s = tmp_path / "s"
    s.mkdir()
    os.symlink("/dev/null", s / "box_lift.bvh")
    r = _cli("samples", "-o", s)
    assert r.returncode == 2
    _one_line(r.stderr, "box_lift.bvh", "not writing over it")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


# -- the C bundle's API ---------------------------------------------------------------------------

C_TEST = r"""
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "motionc_clip.h"

static int fails = 0;
#define EXPECT(cond, what) \
  do { if (!(cond)) { printf("FAIL %s\n", what); ++fails; } else printf("ok %s\n", what); } while (0)
/* an invalid call must return MOTIONC_EINVAL and leave the output untouched */
#define BAD_FRAME(ws_, q_, t_, dt_, vs_, what) \
  fill(qn, nq); \
  EXPECT(motionc_solve_frame(ws_, q_, t_, dt_, vs_, qn) == MOTIONC_EINVAL && untouched(qn, nq), what)
#define BAD_CLIP(n_, dt_, vs_, what) \
  fill(qo, 2 * nq); \
  EXPECT(motionc_run_clip(n_, dt_, vs_, q, t, qo, st, NULL) == MOTIONC_EINVAL && untouched(qo, 2 * nq), what)

static int untouched(const double* x, int n) {
  int i;
  for (i = 0; i < n; ++i)
    if (x[i] != 7.25) return 0;
  return 1;
}
static void fill(double* x, int n) { int i; for (i = 0; i < n; ++i) x[i] = 7.25; }

int main(void) {
  int nq = motionc_nq(), st[2];
  double q[64] = {0}, qn[64], t[MOTIONC_TARGET_SIZE], qo[2 * 64], poses[2 * MOTIONC_TARGET_SIZE];
  motionc_workspace* ws = motionc_alloc();
  if (!ws || nq > 64) return 3;
  if (motionc_fk_frames(1, q, t) != 0) return 4; /* a reachable target: the pose at q */
  fill(qn, nq);
  EXPECT(motionc_solve_frame(ws, q, t, 0.01, 1.0, qn) == MOTIONC_OK && !untouched(qn, nq), "valid frame");
  BAD_FRAME(NULL, q, t, 0.01, 1.0, "ws NULL");
  BAD_FRAME(ws, NULL, t, 0.01, 1.0, "q NULL");
  BAD_FRAME(ws, q, NULL, 0.01, 1.0, "target NULL");
  EXPECT(motionc_solve_frame(ws, q, t, 0.01, 1.0, NULL) == MOTIONC_EINVAL, "q_next NULL");
  BAD_FRAME(ws, q, t, NAN, 1.0, "dt NaN");
  BAD_FRAME(ws, q, t, 0.0, 1.0, "dt 0");
  BAD_FRAME(ws, q, t, -0.01, 1.0, "dt < 0");
  BAD_FRAME(ws, q, t, INFINITY, 1.0, "dt inf");
  BAD_FRAME(ws, q, t, 0.01, NAN, "vscale NaN");
  BAD_FRAME(ws, q, t, 0.01, 0.0, "vscale 0");
  BAD_FRAME(ws, q, t, 0.01, INFINITY, "vscale inf");
  q[1] = NAN;
  BAD_FRAME(ws, q, t, 0.01, 1.0, "q NaN");
  BAD_CLIP(1, 0.01, 1.0, "run_clip q0 NaN");
  q[1] = 0.0;
  BAD_CLIP(-1, 0.01, 1.0, "run_clip n_frames < 0");
  BAD_CLIP(1, NAN, 1.0, "run_clip dt NaN");
  BAD_CLIP(1, 0.01, -1.0, "run_clip vscale < 0");
  EXPECT(motionc_run_clip(1, 0.01, 1.0, q, NULL, qo, st, NULL) == MOTIONC_EINVAL, "run_clip targets NULL");
  EXPECT(motionc_run_clip(1, 0.01, 1.0, q, t, NULL, st, NULL) == MOTIONC_EINVAL, "run_clip q_out NULL");
  EXPECT(motionc_run_clip(0, 0.01, 1.0, NULL, NULL, NULL, NULL, NULL) == 0, "run_clip 0 frames");
  EXPECT(motionc_run_clip(1, 0.01, 1.0, q, t, qo, st, NULL) == 0 && st[0] == 0, "run_clip valid");
  EXPECT(motionc_fk_frames(-1, q, poses) == MOTIONC_EINVAL, "fk n_frames < 0");
  EXPECT(motionc_fk_frames(1, NULL, poses) == MOTIONC_EINVAL, "fk q NULL");
  EXPECT(strstr(motionc_strerror(MOTIONC_EINVAL), "invalid") != NULL, "strerror");
  motionc_free(ws);
  motionc_free(NULL);
  return fails ? 1 : 0;
}
"""


@pytest.fixture(scope="module")
def bundle(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bundle") / "b"
    r = _cli("codegen", "--robot", "ruina", "--qp", "qrqp", "-o", out, "--clip", BOX)
    assert r.returncode == 0, r.stderr
    return out


def _cc(bundle: Path, main_c: Path, exe: Path) -> None:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    r = subprocess.run([cc, "-std=gnu99", "-O1", "-I", str(bundle), "-o", str(exe), str(main_c),
                        str(bundle / "motionc_step.c"), str(bundle / "motionc_clip.c"), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_c_api_checks_its_arguments(bundle, tmp_path):
    src = tmp_path / "api_test.c"
    src.write_text(C_TEST)
    exe = tmp_path / "api_test"
    _cc(bundle, src, exe)
    r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout
    assert r.stdout.count("ok ") == 24 and "FAIL" not in r.stdout


def test_c_example_says_why_it_refuses(bundle, tmp_path):
    exe = tmp_path / "example"
    _cc(bundle, bundle / "example.c", exe)
    for dt in ("nan", "0", "-0.01", "inf", "abc", "0.01x"):
        r = subprocess.run([str(exe), str(bundle / "targets.csv"), str(bundle / "q0.csv"), dt,
                            str(tmp_path / "o.csv")], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, dt
        assert "DT" in r.stderr and "finite" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (tmp_path / "o.csv").exists()
    q0 = tmp_path / "q0_nan.csv"  # a NaN start configuration: the API refuses, the example says why
    lines = (bundle / "q0.csv").read_text().splitlines()
    q0.write_text(lines[0] + "\n" + ",".join(["nan"] + lines[1].split(",")[1:]) + "\n")
    r = subprocess.run([str(exe), str(bundle / "targets.csv"), str(q0), "0.01", str(tmp_path / "o.csv")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "invalid argument" in r.stderr, r.stderr
    assert not (tmp_path / "o.csv").exists()


def _unwritable_places(tmp_path: Path) -> list[Path]:
    """Folders no command may write into: below a regular file (everywhere), and /sys/kernel where the
    system has one that refuses writes (root included)."""
    f = tmp_path / "a_file"
    f.write_text("x")
    places = [f / "out"]
    sysk = Path("/sys/kernel")
    if sysk.is_dir():
        try:
            (sysk / "motionc-probe").mkdir()
        except OSError:
            places.append(sysk / "out")
        else:
            (sysk / "motionc-probe").rmdir()
    return places


@pytest.mark.parametrize("argv", [
    ["compile", str(ROOT / "mocap"), "-o", "{o}"],
    ["validate", "{h5}", "-o", "{o}", "--no-video"],
    ["robot", "init", str(RUINA / "ruina.xml"), "-o", "{o}"],
    ["codegen", "--robot", "ruina", "-o", "{o}"],
    ["samples", "-o", "{o}"],
], ids=lambda a: a[0] if a[0] != "robot" else "robot-init")
def test_an_output_folder_that_cannot_be_written_is_one_line(tmp_path, argv):
    """Unwritable output folders are bad input (one line naming the place, exit 2), for every command
    that writes a folder - not an internal error, and no clip is compiled before it is said."""
    h5 = tmp_path / "e.h5"
    if "{h5}" in argv:
        assert _cli("compile", ROOT / "mocap" / "ellipse.bvh", "-o", h5, "--no-smooth").returncode == 0
    for o in _unwritable_places(tmp_path):
        p = _cli(*[a.format(o=o, h5=h5) for a in argv])
        assert p.returncode == 2, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1 and "internal error" not in p.stderr, p.stderr
        assert str(o.parent) in p.stderr, p.stderr
        assert "compiled" not in p.stderr, p.stderr


def test_samples_never_overwrite_a_user_file_without_force(tmp_path):
    s = tmp_path / "s"
    assert _cli("samples", "-o", s).returncode == 0
    assert _cli("samples", "-o", s).returncode == 0  # the same samples again: nothing to protect
    (s / "ellipse.bvh").write_text("mine")
    r = _cli("samples", "-o", s)
    assert r.returncode == 2 and (s / "ellipse.bvh").read_text() == "mine"
    _one_line(r.stderr, "ellipse.bvh", "--force")
    assert _cli("samples", "-o", s, "--force").returncode == 0
    assert (s / "ellipse.bvh").read_text().startswith("HIERARCHY")
