"""motionc.numeric: numpy's results without numpy's first-call imports."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from motionc.numeric import median, percentile, unique


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, 8, 255, 256, 2751])
def test_median_equals_numpy_bit_for_bit(n):
    rng = np.random.default_rng(n)
    for x in (rng.normal(size=n), rng.normal(size=n) * 1e-300, np.round(rng.normal(size=n), 1),  # ties
              np.full(n, 1.0 / 3.0), np.diff(np.cumsum(rng.uniform(0.008, 0.009, n + 1)))):
        want = float(np.median(x))
        assert median(x) == want or (np.isnan(want) and np.isnan(median(x)))
        assert np.float64(median(x)).tobytes() == np.float64(want).tobytes()
    x = rng.normal(size=(n, 3))[:, 1]  # a strided view
    assert median(x) == float(np.median(x))


def test_median_signed_zeros_as_numpy():
    for x in ([-0.0], [-0.0, -0.0], [-0.0, -0.0, -0.0], [-0.0, 0.0], [1.0, -0.0, -1.0]):
        assert np.float64(median(x)).tobytes() == np.float64(np.median(x)).tobytes(), x


def test_median_nan_and_empty():
    assert np.isnan(median([1.0, np.nan, 2.0])) and np.isnan(float(np.median([1.0, np.nan, 2.0])))
    assert np.isnan(median(np.zeros(0)))


def test_median_does_not_import_numpy_ma():
    code = ("import numpy, sys; from motionc.numeric import median; median([3.0, 1.0, 2.0]); "
            "print('numpy.ma' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False"
    code = "import numpy, sys; numpy.median([3.0, 1.0, 2.0]); print('numpy.ma' in sys.modules)"  # what it avoids
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "True"


@pytest.mark.parametrize("n", [1, 2, 3, 5, 100, 101, 2751, 10000])
def test_percentile_equals_numpy_bit_for_bit(n):
    rng = np.random.default_rng(n)
    for x in (rng.exponential(size=n) * 1e-3, np.round(rng.normal(size=n), 1), np.full(n, 0.1)):
        for q in (0, 1, 25, 50, 90, 99, 99.5, 99.9, 100, 33.3):
            want = np.float64(np.percentile(x, q))
            assert np.float64(percentile(x, q)).tobytes() == want.tobytes(), (n, q)
    assert np.isnan(percentile([1.0, np.nan], 99))


def test_unique_equals_numpy():
    rng = np.random.default_rng(0)
    for x in (rng.integers(0, 50, 1000), np.zeros(0, dtype=np.int64), np.array([3]), rng.integers(-5, 5, (7, 9)),
              np.linspace(0, 2750, 256).astype(int)):
        got, want = unique(x), np.unique(x)
        assert got.dtype == want.dtype and np.array_equal(got, want)
    with pytest.raises(TypeError):
        unique([0.5, 1.0])


def test_a_compile_path_does_not_import_numpy_ma(tmp_path):
    """numpy.ma (~10 ms of import) stays unloaded through a whole CLI compile (keypoints, retargeting, the
    solver's passes, metrics, smoothing, the file)."""
    from pathlib import Path

    clip = Path(__file__).resolve().parent.parent / "mocap" / "box_lift.bvh"
    code = (f"import sys; sys.argv = ['motionc', 'compile', {str(clip)!r}, '-o', {str(tmp_path / 'a.h5')!r}]\n"
            "from motionc.cli import main\ntry:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
            "print('MA', 'numpy.ma' in sys.modules, 'numpy' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "MA False True"
