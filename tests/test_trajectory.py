"""The trajectory file: schema, atomic writes."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from motionc.compiler import compile_clip, to_trajectory
from motionc.export.trajectory import Trajectory, read_trajectory, write_trajectory
from motionc.solver.options import SolverOptions

ROOT = Path(__file__).resolve().parent.parent

REQUIRED_ATTRS = ["format", "format_version", "robot", "model_file", "root_frame", "left_wrist_frame",
                  "right_wrist_frame", "left_elbow_frame", "right_elbow_frame", "clip", "clip_sha256",
                  "clip_fps", "solver", "motionc_version", "locked_joints", "locked_q_full"]


@pytest.fixture(scope="module")
def compiled(ruina):
    return compile_clip(ROOT / "mocap" / "ellipse.bvh", ruina, SolverOptions.from_robot(ruina), frames="0:150")


def test_schema(compiled, tmp_path):
    p = write_trajectory(tmp_path / "t.h5", to_trajectory(compiled))
    with h5py.File(p) as f:
        for a in REQUIRED_ATTRS:
            assert a in f.attrs, a
        N, n = 150, 14
        assert f["joint_names"].shape == (n,) and h5py.check_string_dtype(f["joint_names"].dtype).encoding == "utf-8"
        assert f["time"].shape == (N,) and f["q"].shape == (N, n)
        assert f["ik/time"].shape == (N,) and f["ik/q"].shape == (N, n)
        for s in ("left", "right"):
            assert f[f"targets/{s}_wrist_pos"].shape == (N, 3)
            assert f[f"targets/{s}_wrist_rot"].shape == (N, 3, 3)
            assert f[f"targets/{s}_elbow_pos"].shape == (N, 3)
        for k in ("wrist_pos_err_mean", "wrist_pos_err_max", "elbow_pos_err_mean", "elbow_pos_err_max",
                  "wrist_rot_err_mean", "frames_clamped", "limit_hits", "solve_time_s"):
            assert k in f["summary"].attrs, k
    t = read_trajectory(p)
    assert t.attrs["locked_joints"] == {"hip_pitch": 0.0, "waist_yaw": 0.0, "waist_roll": 0.0, "waist_pitch": 0.0}
    np.testing.assert_array_equal(t["ik/q"], compiled.solution.q)
    rot = t["targets/left_wrist_rot"]
    np.testing.assert_allclose(rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12)


def test_failed_write_keeps_previous_file(compiled, tmp_path):
    p = write_trajectory(tmp_path / "t.h5", to_trajectory(compiled))
    before = p.read_bytes()
    broken = to_trajectory(compiled)
    broken.datasets["bad"] = np.array([object(), 1], dtype=object)  # h5py cannot store this
    with pytest.raises((TypeError, ValueError)):
        write_trajectory(p, broken)
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["t.h5"]


def test_not_a_trajectory(tmp_path):
    from motionc.errors import MotioncError

    p = tmp_path / "x.h5"
    with h5py.File(p, "w") as f:
        f["a"] = 1
    with pytest.raises(MotioncError, match="not a motionc.trajectory"):
        read_trajectory(p)
    (tmp_path / "y.h5").write_text("nope")
    with pytest.raises(MotioncError, match="HDF5"):
        read_trajectory(tmp_path / "y.h5")
    with pytest.raises(MotioncError, match="not found"):
        read_trajectory(tmp_path / "z.h5")
    assert isinstance(Trajectory(), Trajectory)


def test_storage_precision_float32_derived_float64_trajectory(ruina, tmp_path, monkeypatch):
    """format_version 2: /qd /qdd /tau and /operator/* are stored as float32 (each value the nearest
    float32, relative error <= 2**-24), /q /time /ik/* /targets/* as float64 bit for bit; readers get
    float64; a format_version 1 file (all float64) still reads and checks."""
    from motionc.export import trajectory as tr

    c = compile_clip(ROOT / "mocap" / "ellipse.bvh", ruina, SolverOptions.from_robot(ruina), frames="0:150",
                     smoothing={})
    img = to_trajectory(c)
    p = write_trajectory(tmp_path / "v2.h5", img)
    with h5py.File(p) as f:
        assert f.attrs["format_version"] == 2
        f32 = {k for k in ("qd", "qdd", "tau", "operator/left_wrist_pos", "operator/right_wrist_rot")}
        for k in ("q", "time", "ik/q", "ik/time", "targets/left_wrist_pos", "targets/right_wrist_rot",
                  "ik/errors/left_wrist_pos", *f32):
            assert f[k].dtype == (np.float32 if k in f32 else np.float64), k
        for k in ("qd", "qdd", "tau"):  # raw and contiguous (UNFILTERED): no chunk's tail stored past the end
            assert f[k].compression is None and f[k].chunks is None, k
            assert f[k].id.get_storage_size() == f[k].size * 4, k
    t = read_trajectory(p)
    assert all(t.datasets[k].dtype == np.float64 for k in ("q", "qd", "qdd", "tau", "operator/left_wrist_pos"))
    for k in ("q", "time", "ik/q", "targets/left_wrist_pos", "targets/left_wrist_rot"):
        assert np.array_equal(t[k], img[k]), k  # lossless
    forces = c.smoothed.rows(0, len(c.smoothed.time))["tau"]  # float64, computed afresh (the image's /tau are
    # the smoother's own forces of these samples, already rounded as the file stores them)
    assert np.array_equal(img["tau"], forces.astype(np.float32).astype(np.float64))
    for k in ("qd", "qdd", "tau", "operator/left_elbow_pos", "operator/left_wrist_rot"):
        want = forces if k == "tau" else img[k]
        assert np.array_equal(t[k], want.astype(np.float32).astype(np.float64)), k  # round to nearest
        assert np.all(np.abs(t[k] - want) <= 2.0**-24 * np.abs(want) + 1e-45), k
        assert not np.array_equal(t[k], want), k  # the rounding is real (not float64 stored)
    assert tr.check_trajectory(t, p) == []

    monkeypatch.setattr(tr, "FLOAT32", ())  # a format_version 1 file: every float dataset float64
    img.attrs["format_version"] = 1
    p1 = write_trajectory(tmp_path / "v1.h5", img)
    with h5py.File(p1) as f:
        assert f["qd"].dtype == np.float64 and f.attrs["format_version"] == 1
    t1 = read_trajectory(p1)
    assert tr.check_trajectory(t1, p1) == [] and np.array_equal(t1["qd"], img["qd"])


def test_read_bound_counts_float32_as_read(tmp_path, monkeypatch):
    """The read bound counts a float32 dataset at 8 bytes a value (read_trajectory widens it)."""
    from motionc.errors import MotioncError
    from motionc.export import trajectory as tr

    p = tmp_path / "f.h5"
    with h5py.File(p, "w") as f:
        f.attrs["format"] = tr.FORMAT
        f.create_dataset("qd", data=np.zeros((1000, 10), dtype=np.float32))  # 40 kB stored, 80 kB read
    monkeypatch.setattr(tr, "MAX_READ_BYTES", 60_000)
    with pytest.raises(MotioncError, match="qd"):
        read_trajectory(p)
    monkeypatch.setattr(tr, "MAX_READ_BYTES", 90_000)
    assert read_trajectory(p)["qd"].dtype == np.float64


def test_storage_policy_compresses_large_datasets_and_stores_the_rest_raw(tmp_path):
    """A numeric dataset of at least one chunk (CHUNK_BYTES) is chunked with shuffle + lzf, a smaller
    one contiguous; /qd /qdd /tau contiguous whatever their size; every one reads back bit for bit,
    and one the filter cannot shrink (noise) is stored at its raw size (lzf is an optional filter:
    HDF5 keeps such a chunk as it is), so no trial compression is needed to decide."""
    from motionc.export import trajectory as tr

    rng = np.random.default_rng(0)
    n = tr.CHUNK_BYTES // (14 * 8) * 3  # three chunks of float64 rows
    smooth = np.cumsum(rng.normal(size=(n, 14)) * 1e-3, axis=0)
    noise = rng.normal(size=(n, 14))
    small = smooth[:100]
    img = Trajectory(attrs={"format": tr.FORMAT}, datasets={"q": smooth, "noise": noise, "small": small,
                                                             "qd": noise.copy()})
    p = write_trajectory(tmp_path / "s.h5", img)
    with h5py.File(p) as f:
        assert f["q"].compression == "lzf" and f["q"].shuffle and f["q"].chunks[0] < n
        assert f["q"].id.get_storage_size() < 0.9 * smooth.nbytes  # it pays on smooth samples
        assert f["noise"].compression == "lzf"
        assert f["noise"].id.get_storage_size() <= noise.nbytes * 1.001  # kept raw by the filter
        assert f["small"].chunks is None and f["small"].compression is None
        assert f["qd"].chunks is None and f["qd"].dtype == np.float32
        for k in ("q", "noise", "small"):
            assert f[k][()].tobytes() == img.datasets[k].tobytes(), k
