"""numpy functions whose first call costs a compile more than their work, done the same way without it.

`median(x)`: `np.median` of a 1-D float64 array, the same value bit for bit (the middle element of a
partition, or the mean of the two middle ones, `(a + b) / 2`; `np.mean`'s sum starts from +0.0, so
a median of -0.0 is +0.0; NaN if any element is NaN), without `np.median`'s NaN check, which
imports `numpy.ma` on its first call (~10 ms of CPU in every compile). `unique(x)`: `np.unique` of
an integer array (its sorted distinct values), whose `np.ma.is_masked` check imports `numpy.ma`
likewise; `percentile(x, q)`: `np.percentile` (its default linear method, numpy's own
interpolation formula), which calls `np.unique`. tests/test_numeric.py compares each with numpy.
Imports numpy only.
"""

from __future__ import annotations

import numpy as np


def median(x) -> float:
    """The median of the values of `x` (any shape, read as float64), as `float(np.median(x))`."""
    a = np.asarray(x, dtype=np.float64).ravel()
    n = a.size
    if n == 0 or np.isnan(a).any():
        return float("nan")
    k = n // 2
    if n % 2:
        return float(np.partition(a, k)[k] + 0.0)
    p = np.partition(a, (k - 1, k))
    return float((0.0 + p[k - 1] + p[k]) / 2)


def unique(x) -> np.ndarray:
    """The sorted distinct values of an integer array `x` (flattened), as `np.unique(x)` returns them."""
    a = np.sort(np.asarray(x).ravel())
    if a.dtype.kind not in "iub":
        raise TypeError(f"unique: integer arrays only, got {a.dtype}")
    keep = np.empty(a.shape, dtype=bool)
    keep[:1] = True
    np.not_equal(a[1:], a[:-1], out=keep[1:])
    return a[keep]


def percentile(x, q: float) -> float:
    """`float(np.percentile(x, q))` of the values of `x` (read as float64), q in [0, 100], the default
    ("linear") method: numpy's virtual index (n - 1) q / 100 and its two-sided interpolation (`_lerp`)."""
    a = np.asarray(x, dtype=np.float64).ravel()
    n = a.size
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"percentile: q must be in [0, 100], got {q}")
    if n == 0 or np.isnan(a).any():
        return float("nan")
    vi = (n - 1) * (np.float64(q) / 100)
    lo = int(np.floor(vi))
    hi = lo + 1
    if vi >= n - 1:
        lo = hi = n - 1
    p = np.partition(a, sorted({0, n - 1, lo, hi}))
    prev, nxt = p[lo], p[hi]
    t = vi - np.float64(-1 if vi >= n - 1 else lo)
    d = nxt - prev
    return float(nxt - d * (1 - t) if t >= 0.5 else prev + d * t)
