"""motionc.lapack: scipy's banded Cholesky solve bit for bit, without importing scipy.linalg."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motionc import lapack

ROOT = Path(__file__).resolve().parent.parent


def _spd_banded(rng, u: int, M: int) -> np.ndarray:
    """(u + 1, M) upper-form band of a random diagonally dominant (so positive definite) matrix."""
    ab = np.zeros((u + 1, M))
    for k in range(1, u + 1):
        ab[u - k, k:] = rng.normal(size=M - k)
    off = np.zeros(M)  # each row's off-diagonal |A[i, j]|: column i's band (j < i) and row i's (j > i)
    for k in range(1, u + 1):
        off += np.abs(ab[u - k])
        off[:-k] += np.abs(ab[u - k, k:])
    ab[u] = off + rng.uniform(0.1, 1.0, M)
    return ab


@pytest.mark.parametrize("u,M,K", [(2, 3, 1), (2, 2751, 14), (2, 1000, 0), (3, 400, 5), (5, 64, 2)])
def test_equals_scipy_bit_for_bit(u, M, K):
    from scipy.linalg import solveh_banded

    rng = np.random.default_rng(100 * u + M)
    ab = _spd_banded(rng, u, M)
    b = rng.normal(size=(M, K)) if K else rng.normal(size=M)
    ref = solveh_banded(ab.copy(), b.copy(), overwrite_ab=True, overwrite_b=True, check_finite=False)
    got = lapack.solveh_banded(ab.copy(), b.copy())
    assert got.shape == ref.shape and got.dtype == ref.dtype
    assert np.array_equal(got, ref)
    assert lapack._flapack() is not None  # the direct path ran (not scipy's function as a fallback)


def test_not_positive_definite_is_refused():
    ab = np.zeros((3, 5))
    ab[2] = [1.0, -1.0, 1.0, 1.0, 1.0]
    with pytest.raises(np.linalg.LinAlgError, match="2th leading minor"):
        lapack.solveh_banded(ab, np.ones(5))


def test_does_not_import_scipy_linalg():
    code = ("import numpy as np, sys; from motionc import lapack; ab = np.zeros((3, 4)); ab[2] = 2.0; "
            "x = lapack.solveh_banded(ab.copy(), np.ones(4)); assert np.allclose(x, 0.5); "
            "print(sorted(m for m in sys.modules if m.startswith('scipy') and m != 'scipy.linalg._flapack')); "
            "import scipy.linalg; print(np.array_equal(scipy.linalg.solveh_banded(ab, np.ones(4)), x))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    loaded, later = r.stdout.splitlines()
    assert loaded == "[]", loaded  # neither scipy nor scipy.linalg: only the extension
    assert later == "True"  # scipy.linalg imported afterwards still works
