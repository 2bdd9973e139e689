"""LAPACK's banded Cholesky solve without `import scipy.linalg`.

`scipy.linalg`'s package import costs ~0.2 s of CPU (0.3-0.5 s wall on a busy machine: it clones the
numpy namespace for its array-API layer, which imports numpy.f2py and numpy.testing, and parses
docstrings), a third of a short compile's start-up; the smoother needs one routine of it. This leaf
loads scipy's own f2py LAPACK extension (`scipy/linalg/_flapack*.so`, the module `scipy.linalg`
itself wraps) directly, ~7 ms, and calls the very routine `scipy.linalg.solveh_banded` calls (`?pbsv`
with the same arguments), so results are bit for bit scipy's (tests/test_smooth_fast.py). Where that
extension cannot be loaded this way (another scipy layout), `scipy.linalg.solveh_banded` itself.
Imports numpy only.
"""

from __future__ import annotations

import numpy as np

_FLAPACK: list = []  # [module or None], loaded once


def _flapack():
    """scipy's `_flapack` extension, loaded from its file without running scipy's package imports; None
    if that fails (then callers use `scipy.linalg`)."""
    if not _FLAPACK:
        mod = None
        try:
            import importlib.machinery
            import importlib.util
            import sys

            mod = sys.modules.get("scipy.linalg._flapack")  # scipy.linalg already imported: its own module
            if mod is None:
                spec = importlib.util.find_spec("scipy")  # locates the package, does not import it
                folder = spec.submodule_search_locations[0] + "/linalg"
                for suffix in importlib.machinery.EXTENSION_SUFFIXES:
                    loader = importlib.machinery.ExtensionFileLoader("scipy.linalg._flapack",
                                                                     f"{folder}/_flapack{suffix}")
                    try:
                        s = importlib.util.spec_from_file_location(loader.name, loader.path, loader=loader)
                        mod = importlib.util.module_from_spec(s)
                        loader.exec_module(mod)
                        break
                    except ImportError:  # that suffix's file does not exist
                        mod = None
            if mod is not None and not hasattr(mod, "dpbsv"):
                mod = None
        except Exception:  # noqa: BLE001 - any other layout: scipy.linalg's public function
            mod = None
        _FLAPACK.append(mod)
    return _FLAPACK[0]


def solveh_banded(ab: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b, A symmetric positive definite banded, `ab` (u + 1, M) float64 in LAPACK's upper
    form (ab[u + i - j, j] = A[i, j]), u >= 2 (a tridiagonal A takes scipy's ?ptsv path: use scipy),
    b (M,) or (M, K) float64; `scipy.linalg.solveh_banded(ab, b, overwrite_ab=True, overwrite_b=True,
    check_finite=False)` bit for bit (`ab` and `b` may be overwritten). A matrix that is not positive
    definite raises numpy.linalg.LinAlgError, as scipy does."""
    ab = np.asarray(ab)
    b = np.asarray(b)
    lp = _flapack()
    if lp is None or ab.dtype != np.float64 or b.dtype != np.float64 or ab.shape[0] < 3 or b.size == 0:
        from scipy.linalg import solveh_banded as scipy_solveh_banded

        return scipy_solveh_banded(ab, b, overwrite_ab=True, overwrite_b=True, check_finite=False)
    if ab.shape[-1] != b.shape[0]:
        raise ValueError("shapes of ab and b are not compatible.")
    _, x, info = lp.dpbsv(ab, b, lower=0, overwrite_ab=1, overwrite_b=1)
    if info > 0:
        raise np.linalg.LinAlgError(f"{info}th leading minor not positive definite")
    if info < 0:
        raise ValueError(f"illegal value in {-info}th argument of internal pbsv")
    return x
