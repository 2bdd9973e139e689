"""Bad input, faults and determinism: never a traceback, never a lost or partial output."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fuzz_bvh import fuzz
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pauses import wait_for_pause

from motionc.compiler import compile_clip, to_trajectory
from motionc.errors import MotioncError
from motionc.layout import pack as pack_targets
from motionc.solver.backends import CompiledStepper, InterpretedStepper
from motionc.solver.options import SolverOptions
from motionc.sources.bvh import read_bvh

ROOT = Path(__file__).resolve().parent.parent
BOX = ROOT / "mocap" / "box_lift.bvh"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=400) | st.text(max_size=400).map(lambda t: ("HIERARCHY\nROOT " + t).encode()))
def test_any_bytes_give_a_clip_or_a_motionc_error(tmp_path, data):
    p = tmp_path / "x.bvh"
    p.write_bytes(data)
    try:
        read_bvh(p)
    except MotioncError as exc:
        assert exc.source == str(p) and str(exc)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, 20000), junk=st.sampled_from([b"", b"nan", b"1e999", b"\x00", b"}", b"{ {"]))
def test_truncated_and_corrupted_sample_clip(tmp_path, cut, junk):
    data = BOX.read_bytes()
    p = tmp_path / "cut.bvh"
    p.write_bytes(data[: len(data) - cut] + junk)
    try:
        c = read_bvh(p)
        assert np.all(np.isfinite(c.motion))
    except MotioncError as exc:
        assert exc.source == str(p)


def test_fuzz_briefly():
    n, findings = fuzz(5.0, seed=1)
    assert n > 100 and not findings, findings[:3]


def test_huge_frame_count_is_refused_without_allocating(tmp_path):
    text = BOX.read_text().replace("Frames: 540", "Frames: 9999999")
    p = tmp_path / "huge.bvh"
    p.write_text(text)
    with pytest.raises(MotioncError, match="truncated"):
        read_bvh(p)


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "motionc.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=300, **kw)


@pytest.mark.parametrize("frames, word", [(0, "frame"), (1, "frame")])
def test_zero_and_one_frame_clips(tmp_path, frames, word):
    lines = BOX.read_text().split("\n")
    i = next(k for k, ln in enumerate(lines) if ln.startswith("Frames:"))
    lines[i] = f"Frames: {frames}"
    p = tmp_path / "short.bvh"
    p.write_text("\n".join(lines[: i + 2 + frames]) + "\n")
    r = _cli("compile", str(p), "-o", str(tmp_path / "o.h5"))
    assert r.returncode == 2 and word in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o.h5").exists()


@pytest.mark.parametrize("backend", ["compiled", "interpreted"])
def test_solver_faults_never_give_nan(ruina, backend):
    """NaN targets (a broken upstream), targets 3 m away (unreachable), and a fully stretched arm."""
    opts = SolverOptions.from_robot(ruina)
    st_ = CompiledStepper(ruina, opts) if backend == "compiled" else InterpretedStepper(ruina, opts)
    fk = [np.asarray(x) for x in st_.fk(ruina.q_calibration)]
    wp = {"left": np.repeat(fk[0].T, 40, 0), "right": np.repeat(fk[1].T, 40, 0)}
    wr = {"left": np.repeat(fk[2][None], 40, 0), "right": np.repeat(fk[3][None], 40, 0)}
    ep = {"left": np.repeat(fk[4].T, 40, 0), "right": np.repeat(fk[5].T, 40, 0)}
    wp["left"][10:15] = [3.0, 0.5, 0.5]  # unreachable
    wp["right"][20:25] = fk[1].T + np.array([0.0, 0.0, -0.2])  # straight down: the arm fully stretched
    T = pack_targets(wp, wr, ep)
    T[30, :] = np.nan
    Q = st_.run(ruina.q_calibration, T, 1 / 60)
    assert np.all(np.isfinite(Q))
    assert st_.last_failed[30] and st_.last_failed.sum() == 1
    assert np.all(Q >= ruina.limits.lower) and np.all(Q <= ruina.limits.upper)
    assert np.array_equal(Q[30], Q[29])  # held


def test_status_in_the_file(shared, ruina, tmp_path):
    c = compile_clip(shared / "mocap" / "cmu_max_131_03.bvh", ruina, SolverOptions.from_robot(ruina))
    t = to_trajectory(c)
    status = t["ik/status"]
    assert status.dtype == np.uint8 and status.shape == (c.summary["frames"],)
    assert int(((status & 4) > 0).sum()) == c.summary["frames_unreachable"] > 0
    assert int(((status & 8) > 0).sum()) == c.summary["frames_step_failed"]


def test_ctrl_c_leaves_no_partial_file(tmp_path):
    """Ctrl-C while the new file is half written (the test-only write pause, which the signal ends; not
    after a sleep, which on a loaded machine lands before the write or after it): exit 130, one line,
    no output and no temporary file."""
    out = tmp_path / "o.h5"
    p = subprocess.Popen([sys.executable, "-m", "motionc.cli", "compile", str(BOX), "-o", str(out), "--frames", "0:90"],
                         cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "MOTIONC_TEST_PAUSE_IN_WRITE": "60"})
    tmp = wait_for_pause(p)
    assert tmp.parent == tmp_path and tmp.stat().st_size > 0 and not out.exists()  # inside the write
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())  # no output, no partial or temporary file


@pytest.mark.slow
def test_sigkill_leaves_the_previous_output(shared, tmp_path):
    out = tmp_path / "o.h5"
    r = _cli("compile", str(BOX), "-o", str(out), "--frames", "0:60")
    assert r.returncode == 0
    before = out.read_bytes()
    # killed while the new file is half written (the test-only pause), not after a sleep: a compile
    # faster than the sleep had already replaced the output
    p = subprocess.Popen([sys.executable, "-m", "motionc.cli", "compile", str(shared / "mocap" / "cmu_mb_01_01.bvh"),
                          "-o", str(out), "--force", "--rate", "20000"], cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "MOTIONC_TEST_PAUSE_IN_WRITE": "60"})
    wait_for_pause(p)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=60)
    assert hashlib.sha256(out.read_bytes()).hexdigest() == hashlib.sha256(before).hexdigest()


def test_determinism(ruina):
    a = to_trajectory(compile_clip(BOX, ruina, SolverOptions.from_robot(ruina), smoothing={}))
    b = to_trajectory(compile_clip(BOX, ruina, SolverOptions.from_robot(ruina), smoothing={}))
    assert a.datasets.keys() == b.datasets.keys()
    for k in a.datasets:
        assert np.array_equal(a.datasets[k], b.datasets[k]), k
    assert a.attrs == b.attrs
    timing = {"solve_time_s", "solve_time_per_frame_s", "total_time_s"}
    assert {k: v for k, v in a.summary.items() if k not in timing} == \
        {k: v for k, v in b.summary.items() if k not in timing}
