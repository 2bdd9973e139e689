"""Corpus compiles (`motionc compile PATH... -o OUTDIR`): a real subprocess over real clip folders.
Results must not depend on --jobs, --shard or the executor; reruns skip finished clips; a bad clip is
one line and the others go on; an interrupted or killed run leaves only complete files."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

ROOT = Path(__file__).resolve().parent.parent
MOCAP = ROOT / "mocap"
FRAMES = ["--frames", "1:90"]  # short clips: the suite stays fast


def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "motionc.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          env=os.environ.copy(), timeout=timeout)


def make_corpus(d: Path, broken: bool = True) -> Path:
    """d/in: the three sample clips at the top and again two folders down, plus a truncated clip."""
    src = d / "in"
    for sub in (src, src / "b" / "c"):
        sub.mkdir(parents=True, exist_ok=True)
        for name in ("box_lift.bvh", "cross_chest.bvh", "ellipse.bvh"):
            shutil.copy(MOCAP / name, sub / name)
    (src / "notes.md").write_text("not a clip: ignored by the folder walk\n")
    if broken:
        (src / "b" / "broken.bvh").write_text((MOCAP / "ellipse.bvh").read_text()[:9000])
    return src


def outputs(d: Path) -> dict[str, bytes]:
    """Relative output path -> the bytes of its /q."""
    res = {}
    for p in sorted(d.rglob("*.h5")):
        with h5py.File(p) as f:
            res[p.relative_to(d).as_posix()] = f["q"][()].tobytes()
    return res


def summary(d: Path, stem: str = "summary") -> list[dict]:
    with open(d / f"{stem}.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows == [{k: ("" if v is None else str(v)) for k, v in r.items()}
                    for r in json.loads((d / f"{stem}.json").read_text())]
    return rows


EXPECTED = ["b/c/box_lift.ruina.h5", "b/c/cross_chest.ruina.h5", "b/c/ellipse.ruina.h5", "box_lift.ruina.h5",
            "cross_chest.ruina.h5", "ellipse.ruina.h5"]


def test_folder_corpus_jobs_resume_and_force(tmp_path):
    src = make_corpus(tmp_path)
    o1, o2 = tmp_path / "o1", tmp_path / "o2"
    r1 = run("compile", str(src), "-o", str(o1), "--jobs", "1", *FRAMES)
    r2 = run("compile", str(src), "-o", str(o2), "--jobs", "2", *FRAMES)
    for r in (r1, r2):
        assert r.returncode == 1, r.stderr  # one clip failed, the others completed
        failed = [ln for ln in r.stderr.splitlines() if "failed:" in ln]
        assert len(failed) == 1 and "broken.bvh" in failed[0] and "truncated" in failed[0], r.stderr
        assert "Traceback" not in r.stderr
        assert "6 compiled" in r.stdout and "1 failed" in r.stdout
    q1, q2 = outputs(o1), outputs(o2)
    assert sorted(q1) == EXPECTED  # the input tree, mirrored
    assert q1 == q2  # byte-identical whatever --jobs
    rows = summary(o1)
    assert [r["clip"] for r in rows] == ["b/broken.bvh", "b/c/box_lift.bvh", "b/c/cross_chest.bvh",
                                         "b/c/ellipse.bvh", "box_lift.bvh", "cross_chest.bvh", "ellipse.bvh"]
    bad = rows[0]
    assert bad["status"] == "failed" and "truncated" in bad["error"] and bad["output"] == ""
    for r in rows[1:]:
        assert r["status"] == "compiled" and int(r["frames"]) == 89 and float(r["duration_s"]) > 0
        assert float(r["wrist_pos_err_max"]) < 0.01 and r["frames_unreachable"] == "0"
        for k in ("frames_clamped", "frames_at_limit", "elbow_pos_err_mean"):
            assert r[k] != ""
    # a rerun compiles only what is missing (the broken clip is tried again and fails again)
    mtimes = {p: p.stat().st_mtime_ns for p in o1.rglob("*.h5")}
    r = run("compile", str(src), "-o", str(o1), "--jobs", "2", *FRAMES)
    assert r.returncode == 1 and "6 already compiled, 1 to compile" in r.stderr, r.stderr
    assert {p: p.stat().st_mtime_ns for p in o1.rglob("*.h5")} == mtimes
    rows2 = summary(o1)
    assert [r["status"] for r in rows2] == ["failed"] + ["skipped"] * 6
    for a, b in zip(rows[1:], rows2[1:], strict=True):  # the rows of skipped clips come from their files
        assert a["frames"] == b["frames"] and float(a["wrist_pos_err_max"]) == float(b["wrist_pos_err_max"])
    # --force compiles everything again, to the same bytes
    (src / "b" / "broken.bvh").unlink()
    r = run("compile", str(src), "-o", str(o1), "--force", *FRAMES)
    assert r.returncode == 0 and "6 compiled" in r.stdout, r.stderr
    assert outputs(o1) == q2
    assert all(p.stat().st_mtime_ns != mtimes[p] for p in o1.rglob("*.h5"))


@pytest.mark.slow
def test_shards_partition_the_corpus(tmp_path):
    src = make_corpus(tmp_path, broken=False)
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert run("compile", str(src), "-o", str(whole), *FRAMES).returncode == 0
    seen = []
    for k in range(2):
        r = run("compile", str(src), "-o", str(parts), "--shard", f"{k}/2", "--jobs", "1", *FRAMES)
        assert r.returncode == 0, r.stderr
        rows = summary(parts, f"summary.shard-{k}-of-2")
        assert len(rows) == 3 and all(r["status"] == "compiled" for r in rows)
        seen += [r["clip"] for r in rows]
    assert sorted(seen) == sorted(set(seen)) and len(seen) == 6  # disjoint, and together all of it
    assert outputs(parts) == outputs(whole)  # byte-identical whatever --shard
    # the split is deterministic
    again = tmp_path / "again"
    assert run("compile", str(src), "-o", str(again), "--shard", "1/2", *FRAMES).returncode == 0
    assert [r["clip"] for r in summary(again, "summary.shard-1-of-2")] == \
        [r["clip"] for r in summary(parts, "summary.shard-1-of-2")]


def test_manifest_and_several_paths(tmp_path):
    src = make_corpus(tmp_path, broken=False)
    man = tmp_path / "clips.txt"
    man.write_text("# two clips\nin/box_lift.bvh\n\n" + str(src / "b" / "c" / "ellipse.bvh") + "  # absolute\n")
    out = tmp_path / "out"
    r = run("compile", str(man), str(src / "cross_chest.bvh"), "-o", str(out), *FRAMES)
    assert r.returncode == 0, r.stderr
    assert sorted(outputs(out)) == ["cross_chest.ruina.h5", "in/b/c/ellipse.ruina.h5", "in/box_lift.ruina.h5"]
    # bad input is one line naming the file (and line), exit 2, nothing written
    man.write_text("in/box_lift.bvh\nin/nothere.bvh\n")
    r = run("compile", str(man), "-o", str(tmp_path / "o2"))
    assert r.returncode == 2 and "clips.txt:2" in r.stderr and "nothere.bvh" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "o2").exists()
    r = run("compile", str(src), "-o", str(tmp_path / "o3"), "--shard", "3/3")
    assert r.returncode == 2 and "--shard" in r.stderr
    r = run("compile", str(src), "-o", str(tmp_path / "o3"), "--units", "parsec")
    assert r.returncode == 2 and "--units" in r.stderr
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    shutil.copy(MOCAP / "ellipse.bvh", tmp_path / "a")
    shutil.copy(MOCAP / "ellipse.bvh", tmp_path / "b")
    r = run("compile", str(tmp_path / "a"), str(tmp_path / "b"), "-o", str(tmp_path / "o4"))
    assert r.returncode == 2 and "one output" in r.stderr


@pytest.mark.slow
def test_dask_executor_on_a_local_cluster(tmp_path):
    pytest.importorskip("distributed", reason="the dask extra is not installed (pip install 'motionc[dask]')")
    src = make_corpus(tmp_path)
    local, dask = tmp_path / "local", tmp_path / "dask"
    assert run("compile", str(src), "-o", str(local), "--jobs", "1", *FRAMES).returncode == 1
    r = run("compile", str(src), "-o", str(dask), "--executor", "dask", "--jobs", "2", *FRAMES)
    assert r.returncode == 1, r.stderr
    assert "Dask" in r.stderr and len([ln for ln in r.stderr.splitlines() if "failed:" in ln]) == 1
    assert outputs(dask) == outputs(local)  # byte-identical whatever the executor
    assert [r["status"] for r in summary(dask)] == [r["status"] for r in summary(local)]


def _wait_for_outputs(d: Path, n: int, proc: subprocess.Popen, timeout: float = 240) -> None:
    t0 = time.monotonic()
    while len(list(d.rglob("*.h5"))) < n:
        assert proc.poll() is None, "the run ended before it could be interrupted"
        assert time.monotonic() - t0 < timeout
        time.sleep(0.05)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_run_leaves_complete_files_and_resumes(tmp_path, sig):
    src = tmp_path / "in"
    src.mkdir()
    for i in range(8):  # enough clips that the run is still going after the first output
        shutil.copy(MOCAP / "cross_chest.bvh", src / f"clip{i}.bvh")
    out = tmp_path / "out"
    args = [sys.executable, "-m", "motionc.cli", "compile", str(src), "-o", str(out), "--jobs", "2",
            "--frames", "1:200"]
    p = subprocess.Popen(args, cwd=ROOT, env=os.environ.copy(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    _wait_for_outputs(out, 1, p)
    os.killpg(p.pid, sig) if sig == signal.SIGKILL else p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    time.sleep(0.5)
    if sig == signal.SIGINT:
        assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err
    done = sorted(out.rglob("*.h5"))
    assert 1 <= len(done) < 8
    for f in done:  # every file under its final name is complete
        with h5py.File(f) as h:
            assert h["q"].shape[0] > 0 and "summary" in h
    if sig == signal.SIGINT:
        assert not [x for x in out.rglob("*") if "tmp" in x.name]
    # the killed run's writers may take a moment to die (their parent's death reaches them as a signal);
    # a temporary file of a writer still alive is rightly left alone, so wait for them to be gone
    pids = {int(x.name.rsplit(".", 2)[-2].split("-")[0]) for x in out.rglob("*.motionc-tmp")}
    t0 = time.monotonic()
    while pids and time.monotonic() - t0 < 30:
        pids = {pid for pid in pids if os.path.exists(f"/proc/{pid}")}
        time.sleep(0.1)
    r = run("compile", str(src), "-o", str(out), "--jobs", "2", "--frames", "1:200")
    assert r.returncode == 0, r.stderr
    assert f"{len(done)} already compiled, {8 - len(done)} to compile" in r.stderr
    assert len(list(out.rglob("*.h5"))) == 8 and not [x for x in out.rglob("*") if "tmp" in x.name]
    assert [r["status"] for r in summary(out)].count("compiled") == 8 - len(done)


def test_cli_choices_are_the_solvers():
    from motionc import cli
    from motionc.solver import options

    assert cli.SOLVERS == options.SOLVERS and cli.QP_BACKENDS == options.QP_BACKENDS


def test_joint_poses_in_chunks_equal_whole_clip_fk(monkeypatch):
    """Long clips: FK of only the joints the keypoints need, in frame chunks, gives the poses FK of the
    whole clip gives (C and numpy paths; root position channels decided on the clip's first frame)."""
    import numpy as np

    from motionc.sources import bvh

    clip = bvh.read_bvh(MOCAP / "box_lift.bvh")
    joints = [3, 0, 7, len(clip.skeleton.names) - 1]
    monkeypatch.setattr(bvh, "FK_CHUNK", 7)  # many chunks, the last one short
    for use_c in (True, False):
        whole = bvh.forward_kinematics(clip, 0.01, joints, use_c=use_c)
        if not use_c:
            monkeypatch.setattr(bvh, "_c_fk", lambda: None)
        part = bvh.joint_poses(clip, 0.01, joints)
        assert part.R_joint.shape == (4, clip.n_frames, 3, 3)
        np.testing.assert_array_equal(part.R_joint, whole.R_joint[joints])
        np.testing.assert_array_equal(part.p_joint, whole.p_joint[joints])


def test_peak_ratios_in_chunks_equal_whole_array(monkeypatch, ruina):
    import numpy as np

    from motionc import smooth

    q = np.cumsum(np.random.default_rng(1).normal(size=(1000, ruina.nq)), axis=0) * 1e-3
    lim = ruina.limits
    v, a, j = smooth.fd_derivatives(q, 0.002)
    whole = tuple(float((np.abs(d) / k).max()) for d, k in ((v, lim.velocity), (a, lim.acceleration), (j, lim.jerk)))
    monkeypatch.setattr(smooth, "CHUNK", 37)  # chunk edges everywhere
    assert smooth.peak_ratios(q, 0.002, lim) == whole


def test_corpus_exports_beside_each_output_and_on_resume(tmp_path):
    """--export in corpus mode: every output gets its export files; a rerun with another format adds it
    without compiling again; a bad format is refused before any work."""
    import numpy as np

    src = tmp_path / "in"
    src.mkdir()
    for name in ("box_lift.bvh", "ellipse.bvh"):
        shutil.copy(MOCAP / name, src / name)
    out = tmp_path / "out"
    r = run("compile", str(src), "-o", str(out), "--jobs", "1", "--export", "csv", *FRAMES)
    assert r.returncode == 0, r.stderr
    for stem in ("box_lift.ruina", "ellipse.ruina"):
        with h5py.File(out / f"{stem}.h5", "r") as f:
            q, names = f["q"][()], [n.decode() if isinstance(n, bytes) else n for n in f["joint_names"][()]]
        with open(out / f"{stem}.csv") as fh:
            rows = list(csv.reader(fh))
        cols = [rows[0].index(n) for n in names]
        np.testing.assert_allclose(np.array([[float(r_[c]) for c in cols] for r_ in rows[1:]]), q, atol=1e-9)
    before = (out / "box_lift.ruina.h5").stat().st_mtime_ns
    r = run("compile", str(src), "-o", str(out), "--jobs", "1", "--export", "csv,npz", *FRAMES)
    assert r.returncode == 0, r.stderr
    assert (out / "box_lift.ruina.npz").is_file() and (out / "ellipse.ruina.npz").is_file()
    assert (out / "box_lift.ruina.h5").stat().st_mtime_ns == before  # skipped, not compiled again
    r = run("compile", str(src), "-o", str(tmp_path / "o2"), "--export", "nosuch")
    assert r.returncode == 2 and "nosuch" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o2").exists()


def test_a_corpus_run_given_a_file_name_is_refused(tmp_path):
    """`-o NAME.h5` names one file: a corpus run (here one clip with --jobs 1) is refused, no folder made."""
    out = tmp_path / "d2.h5"
    p = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(ROOT / "mocap" / "ellipse.bvh"),
                        "-o", str(out), "--jobs", "1"], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "give -o a folder" in p.stderr
    assert not out.exists()


def test_a_rerun_with_other_options_is_not_skipped_as_done(tmp_path):
    """Outputs compiled with other options (here --rate, --solver) are neither skipped as done nor
    overwritten: one failure line each, exit 1; --force recompiles them."""
    src = tmp_path / "in"
    src.mkdir()
    (src / "e.bvh").write_text((ROOT / "mocap" / "ellipse.bvh").read_text())
    out = tmp_path / "out"

    def run(*extra):
        return subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(src), "-o", str(out),
                               "--jobs", "1", "--frames", "0:60", *extra], capture_output=True, text=True, cwd=ROOT)

    assert run().returncode == 0
    h5 = next(out.rglob("*.h5"))
    before = h5.read_bytes()
    assert "1 skipped" in run().stdout
    p = run("--rate", "1000", "--solver", "qp")
    assert p.returncode == 1 and "compiled with other options" in p.stderr and "--force" in p.stderr, p.stderr
    assert "control_rate 500" in p.stderr and "solver hqp-nullspace here, qp asked" in p.stderr, p.stderr
    assert h5.read_bytes() == before
    assert run("--rate", "1000", "--solver", "qp", "--force").returncode == 0
    import h5py

    with h5py.File(h5, "r") as f:
        assert f.attrs["solver"] == "qp" and float(f.attrs["control_rate"]) == 1000.0


def test_a_damaged_output_is_compiled_again(tmp_path):
    """A rerun skips only outputs that read as complete trajectory files: one cut short (not HDF5 any
    more) and one without its /summary are compiled again; the intact one is skipped."""
    src = tmp_path / "in"
    src.mkdir()
    for name in ("box_lift.bvh", "cross_chest.bvh", "ellipse.bvh"):
        shutil.copy(MOCAP / name, src / name)
    out = tmp_path / "out"
    assert run("compile", str(src), "-o", str(out), "--jobs", "1", *FRAMES).returncode == 0
    whole = outputs(out)
    cut, nosummary, intact = (out / f"{n}.ruina.h5" for n in ("box_lift", "cross_chest", "ellipse"))
    cut.write_bytes(cut.read_bytes()[:3000])
    with h5py.File(nosummary, "a") as f:
        del f["summary"]
    before = intact.stat().st_mtime_ns
    r = run("compile", str(src), "-o", str(out), "--jobs", "1", *FRAMES)
    assert r.returncode == 0 and "1 already compiled, 2 to compile" in r.stderr, r.stderr
    assert {x["clip"]: x["status"] for x in summary(out)} == {"box_lift.bvh": "compiled",
                                                              "cross_chest.bvh": "compiled", "ellipse.bvh": "skipped"}
    assert outputs(out) == whole and intact.stat().st_mtime_ns == before


def test_a_terminated_worker_ends_at_once_without_a_traceback(tmp_path):
    """A pool worker's SIGTERM (sent when the run is interrupted) landing in a finaliser, as in h5py's
    or a weakref callback: the worker's temporary file is removed and it exits 143 at once, with no
    "Exception ignored" traceback and without going on with its clip; a temporary file its parent had
    when it forked is the parent's, and stays."""
    code = ("import os, signal, sys, time\nfrom pathlib import Path\nfrom motionc import corpus, fsio\n"
            "parent = fsio.tmp_path(Path(sys.argv[1]) / 'parent.h5')\nparent.write_bytes(b'mine')\n"
            "pid = os.fork()\nif pid == 0:\n"
            "    fsio.tmp_path(Path(sys.argv[1]) / 'child.h5').write_bytes(b'half')\n"
            "    signal.signal(signal.SIGTERM, corpus._exit_on_term)\n"
            "    class Freed:\n        def __del__(self):\n            os.kill(os.getpid(), signal.SIGTERM)\n"
            "            time.sleep(0.5)\n    Freed()\n    print('went on', file=sys.stderr)\n    os._exit(0)\n"
            "print(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]), sorted(p.name[:7] for p in "
            "Path(sys.argv[1]).iterdir()))\n")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, cwd=ROOT,
                       timeout=60)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert r.stdout.split() == ["143", "['.parent']"], r.stdout


def test_an_unreachable_dask_scheduler_is_one_line(tmp_path):
    """--scheduler at an address where no scheduler listens: one line naming --scheduler, exit 2, no
    traceback and no output file (was: "internal error (OSError)", exit 1)."""
    pytest.importorskip("distributed", reason="the dask extra is not installed (pip install 'motionc[dask]')")
    src = make_corpus(tmp_path, broken=False)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(src), "-o", str(out), "--executor", "dask",
                        "--scheduler", "tcp://127.0.0.1:9", *FRAMES], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}, timeout=120)
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("motionc:")]
    assert r.returncode == 2 and len(errors) == 1 and "--scheduler" in errors[0] and "Dask" in errors[0], r.stderr
    assert "Traceback" not in r.stderr and not list(out.rglob("*.h5"))
