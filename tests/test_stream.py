"""Long outputs in bounded memory: the smoothed samples computed on demand (`smooth.Samples`), checked
and written to the HDF5 file chunk by chunk (`trajectory.Stream`), with the same content as whole arrays."""

from __future__ import annotations

import os
import tracemalloc
from pathlib import Path

import h5py
import numpy as np
import pytest

from motionc import fsio
from motionc import smooth as sm_mod
from motionc.compiler import compile_clip, to_trajectory
from motionc.export import trajectory as tr
from motionc.export.trajectory import Column, Trajectory, read_trajectory, write_trajectory
from motionc.robot.effort import robot_dynamics
from motionc.smooth import smooth
from motionc.solver.options import SolverOptions

ROOT = Path(__file__).resolve().parent.parent
BOX = ROOT / "mocap" / "box_lift.bvh"


def _plain_write(path: Path, t: Trajectory) -> None:
    """An independent reference writer: every dataset whole, contiguous, no filter; float32 where
    docs/trajectory-format.md says (format_version 2: /qd /qdd /tau /operator/*)."""
    with h5py.File(path, "w") as f:
        f.attrs["format"] = tr.FORMAT
        for k, v in t.datasets.items():
            v = np.asarray(v)
            if v.dtype.kind in "UO":
                f.create_dataset(k, data=np.asarray(v, dtype=object), dtype=h5py.string_dtype("utf-8"))
            else:
                f32 = v.dtype.kind == "f" and (k in ("qd", "qdd", "tau") or k.startswith("operator/"))
                f.create_dataset(k, data=v.astype(np.float32) if f32 else v)


@pytest.fixture(scope="module")
def box(ruina):
    return compile_clip(BOX, ruina, SolverOptions.from_robot(ruina), smoothing={})


def test_streamed_file_has_the_content_of_the_whole_arrays(box, ruina, tmp_path, monkeypatch):
    """Written in blocks of 1000 rows (not a multiple of anything), the file holds exactly the whole
    arrays: /q /qd /qdd as `Smoothed` materialises them, /tau as RNEA of those, /time at the rate."""
    monkeypatch.setattr(tr, "STREAM_ROWS", 1000)
    sm = box.smoothed
    assert len(sm.time) > 3000  # several blocks
    out = write_trajectory(tmp_path / "s.h5", to_trajectory(box))
    ref = tmp_path / "ref.h5"
    _plain_write(ref, to_trajectory(box))
    a, b = read_trajectory(out), read_trajectory(ref)
    assert a.datasets.keys() == b.datasets.keys()
    for k in a.datasets:
        assert a.datasets[k].dtype == b.datasets[k].dtype and np.array_equal(a.datasets[k], b.datasets[k]), k
    tau = robot_dynamics(ruina).inverse(sm.q, sm.qd, sm.qdd)
    whole = (("q", sm.q), ("qd", sm.qd), ("qdd", sm.qdd), ("tau", tau), ("time", np.arange(len(sm.q)) / sm.rate))
    for k, want in whole:
        if k in ("qd", "qdd", "tau"):  # stored as float32 (format_version 2): the nearest float32, exactly
            want = want.astype(np.float32).astype(np.float64)
        assert np.array_equal(a[k], want) if k != "time" else np.allclose(a[k], want, rtol=0, atol=1e-12), k
    with h5py.File(out) as f:  # really chunked along time
        assert f["q"].chunks is not None and f["q"].chunks[0] < f["q"].shape[0]


def test_samples_rows_do_not_depend_on_the_chunking(box):
    S = box.smoothed.samples
    whole = S.rows(0, len(S))
    for step in (1, 7, 4096):
        parts = [S.rows(a, a + step) for a in range(0, len(S), step)]
        for k in range(3):
            assert np.array_equal(np.concatenate([p[k] for p in parts]), whole[k])
    i = np.array([0, 5, len(S) // 2, len(S) - 1])
    assert all(np.array_equal(S.at(i)[k], whole[k][i]) for k in range(3))


def test_ruckig_samples_are_kept_where_it_planned(ruina):
    """A reference over the velocity limit under `track`: Ruckig plans segments; their samples are the
    overrides of `Samples` and the output stays within the limits, whole or in chunks."""
    t = np.arange(240) / 120.0
    lim = ruina.limits
    mid = (lim.lower + lim.upper) / 2
    q = mid + 0.3 * (lim.upper - lim.lower) * np.sin(2 * np.pi * 2.0 * t)[:, None]  # fast: limits bind
    s = smooth(t, q, lim, rate=500.0, policy="track")
    assert s.ruckig_fraction > 0 and len(s.samples.idx) > 0
    pv, pa, pj = sm_mod.peak_ratios(s.samples.q, 1 / s.rate, lim)
    assert max(pv, pa, pj) <= 1 + 1e-6
    assert np.array_equal(s.samples.rows(0, len(s.samples))[0], s.q)
    S = s.samples
    i = np.arange(len(S))
    for a in (0, 37, len(S) // 3):  # slices (rows) and gathers (at) agree where Ruckig overrides
        assert all(np.array_equal(S.rows(a, a + 500)[k], S.at(i[a:a + 500])[k]) for k in range(3))
    assert not np.array_equal(S.Q.evaluate(S.idx[:50] * S.dt, 0), S.over[:50, 0])  # the overrides matter


def _peak_bytes(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_smoothing_and_writing_memory_grows_far_slower_than_the_output(ruina, tmp_path, monkeypatch):
    """The same 10 s IK solution smoothed and written at 250 Hz and at 2000 Hz (8x the samples): the
    traced peak (numpy's allocations) grows by less than a quarter of what whole /q /qd /qdd /tau
    arrays would add. The old smoother held about ten such arrays at once."""
    monkeypatch.setattr(sm_mod, "CHUNK", 2048)
    monkeypatch.setattr(tr, "STREAM_ROWS", 2048)
    dyn = robot_dynamics(ruina)
    lim = ruina.limits
    t = np.arange(1200) / 120.0
    mid = (lim.lower + lim.upper) / 2
    q = mid + 0.05 * (lim.upper - lim.lower) * np.sin(2 * np.pi * 0.2 * t)[:, None]
    n = q.shape[1]

    def run(rate, path):
        s = smooth(t, q, lim, rate=rate, dynamics=dyn)
        st = tr.Stream(len(s.time), {k: ((n,), float) for k in ("q", "qd", "qdd", "tau")},
                       lambda a, b: s.rows(a, b))
        write_trajectory(path, Trajectory(attrs={"format": tr.FORMAT},
                                          datasets={k: Column(st, k) for k in ("q", "qd", "qdd", "tau")}))
        return len(s.time)

    m = {}
    peaks = {}
    for rate in (250.0, 2000.0):
        p = tmp_path / f"{int(rate)}.h5"
        peaks[rate] = _peak_bytes(lambda rate=rate, p=p: m.__setitem__(rate, run(rate, p)))
        with h5py.File(p) as f:
            assert f["q"].shape == (m[rate], n) and np.all(np.isfinite(f["tau"][()]))
    whole = (m[2000.0] - m[250.0]) * n * 8 * 4
    grew = peaks[2000.0] - peaks[250.0]
    assert m[2000.0] > 8 * 2048  # many chunks
    assert grew < 0.25 * whole, (grew, whole, peaks)


def test_a_write_failing_past_the_reservation_is_raised_not_lost(tmp_path):
    """ReservedFile records a failed write (HDF5 would crash on it) and raises it from `check`."""
    p = tmp_path / "x"
    p.write_bytes(b"")
    fd = os.open(p, os.O_RDONLY)  # every write fails (EBADF)
    try:
        fo = fsio.ReservedFile(fd, 0)  # no reservation
        assert fo.write(b"abc") == 3 and fo.tell() == 3  # reported done: the library goes on
        with pytest.raises(OSError):
            fo.check()
        with pytest.raises(OSError):
            fo.finish()
    finally:
        os.close(fd)


def test_reservation_failure_is_an_oserror_before_any_write(tmp_path):
    """More than the file system can hold: posix_fallocate refuses at once (EFBIG/ENOSPC), which
    atomic_file turns into one line; nothing was handed to HDF5."""
    p = tmp_path / "x"
    fd = os.open(p, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        with pytest.raises(OSError):
            fsio.ReservedFile(fd, 1 << 62)
    finally:
        os.close(fd)


def test_batched_inverse_dynamics_is_pinocchios_rnea_bit_for_bit(ruina):
    """Without the C evaluator (`native=False`, or a model it does not take), `robot_dynamics` hands
    batches to Pinocchio's rneaInParallel: the same numbers as one `pin.rnea` per sample (plus the
    viscous damping); the default C RNEA agrees to 1e-12 of the force scale (tests/test_effort.py)."""
    import pinocchio as pin

    m = ruina.model
    rng = np.random.default_rng(3)
    lo, hi = ruina.limits.lower, ruina.limits.upper
    q = lo + (hi - lo) * rng.random((300, m.nq))
    qd, qdd = rng.normal(size=(300, m.nv)), rng.normal(size=(300, m.nv)) * 5
    d = m.createData()
    want = np.array([pin.rnea(m, d, q[i], qd[i], qdd[i]) for i in range(300)]) + np.asarray(m.damping) * qd
    got = robot_dynamics(ruina, native=False).inverse(q, qd, qdd)
    assert np.array_equal(got, want)
    assert np.array_equal(robot_dynamics(ruina, native=False).inverse(q[:1], qd[:1], qdd[:1]), want[:1])
    assert np.abs(robot_dynamics(ruina).inverse(q, qd, qdd) - want).max() < 1e-12 * np.abs(want).max()


def test_writes_failing_inside_hdf5_past_the_reservation_are_one_clean_error(tmp_path):
    """No reservation at all (as if the bound were exceeded) and every write past 64 KiB failing
    (RLIMIT_FSIZE): the failed writes are not handed to HDF5 (which segfaults on them), the error is
    raised between blocks as one line, and no temporary file is left."""
    import subprocess
    import sys

    code = f"""
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
from motionc.export import trajectory as tr
from motionc.compiler import compile_clip, to_trajectory
from motionc.robot import load_robot
from motionc.solver.options import SolverOptions
from motionc.errors import MotioncError
r = load_robot("ruina")
t = to_trajectory(compile_clip({str(BOX)!r}, r, SolverOptions.from_robot(r), frames="0:120", smoothing={{}}))
tr._size_bound = lambda traj: 0
resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))
try:
    tr.write_trajectory(sys.argv[1], t)
except MotioncError as e:
    print(e)
    sys.exit(2)
"""
    out = tmp_path / "o.h5"
    r = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "could not write the output: File too large" in r.stdout and len(r.stdout.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []
