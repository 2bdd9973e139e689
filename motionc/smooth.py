"""Smoothing and time parametrisation at the robot's control rate (METHOD.md's last step).

1. Quintic reference: one quintic polynomial per mocap frame interval, matching position, velocity
   and acceleration at both knots (C2 at the knots). The knot states come from one cubic smoothing
   spline of the IK solution (`spline_knots`, cutoff 1 / `window` = 10 Hz): consistent between
   neighbours, so the quintics are that spline and their jerk is the motion's (per-knot local fits
   disagree by ~1e-4 rad, which a quintic over 1/120 s turned into 74x Ruina's jerk limit). The
   knots therefore approximate the IK solution (by the fit's residual, reported as `max_deviation`
   together with any lag).
2. Limits with Ruckig (Community: state-to-state only, no intermediate waypoints). The output follows
   the reference sample by sample; wherever following it exactly would break a velocity,
   acceleration or jerk limit (finite differences of the samples, the check a controller sees), a
   Ruckig instance takes over and chases the reference (target: the reference's next state) until it
   is back on it. Ruckig runs only where a limit is active; elsewhere the output is the reference.
   Policies:
   - `track`: real time, bounded lag; reports the largest deviation from the reference;
   - `time-scale`: first slows the clip down where the reference exceeds a velocity, acceleration,
     jerk or (with `dynamics`) effort limit: a time warp t' = integral of sigma dt whose factor is
     each interval's own need (`_knot_profile`: ramps whose path acceleration is bounded, smoothed;
     knot states by the chain rule, so the reference stays consistent). Then tracks; reports the
     time added.
3. `rest_ends`: the reference starts and ends at rest (zero knot velocity and acceleration), and
   Ruckig brings the robot to rest at the last position.
Position limits: the reference is kept inside the joint limits (knots beyond MARGIN held there at
rest, `clip_knots`, and a check of the samples); Ruckig's targets let each joint brake before its
limits (`brake_distance`, exact) and plans whose extrema leave them are re-planned. Under time-scale
a chase that lags its reference is slowed down (`smooth_local.lag_grow`). With `dynamics`,
time-scale also slows down for the joint forces, and the output is verified sample by sample
(docs/smoothing.md).

The output is never held whole: `Samples` is the reference with the samples Ruckig planned as
overrides, and every pass over the samples (verification, forces, the file's `/q /qd /qdd /tau`) reads
it in blocks of CHUNK rows (`Smoothed.rows`), so memory does not grow with the clip beyond per-frame
arrays and a few bytes per sample.

Over 400 lines: the reference, the follower, the warp and the verification share the segment and
knot bookkeeping (segment of each sample, knot states, forced segments, slow-down factors); split
apart, each would re-derive it. The rounds that drive them are in `smooth_local.py`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from motionc.errors import MotioncError
from motionc.numeric import median, unique
from motionc.robot import JointLimits
from motionc.robot.effort import Dynamics

POLICIES = ("time-scale", "track")
MARGIN = 0.002  # rad: the reference's knots and Ruckig's targets stay this far inside the position limits
RUCKIG_SHARE = 0.999999  # of each limit, given to Ruckig (less would let a reference at the limit run away)
TORQUE_SHARE = 0.9  # of each effort limit, planned for: the rest is the controller's feedback and friction
HOT_SHARE = (1.0 + TORQUE_SHARE) / 2  # forces above this share of a limit are slowed for ("hot"): half the room
SCALE_MIN = 0.1  # smallest scale of Ruckig's acceleration limits in a segment whose forces were over
ROUNDS_TAU, STALL_ROUNDS = 30, 6  # verification rounds with dynamics; stop after this many without a lower peak
LOCAL_ROUNDS = True  # rounds after the first re-check only what changed (smooth_local); False: every round all of it


@dataclass(frozen=True)
class Quintic:
    """Piecewise quintic: segment k covers [t[k], t[k+1]], coefficients c (K, 6, n) in s = t - t[k]."""

    t: np.ndarray  # (K+1,) knot times, s
    c: np.ndarray  # (K, 6, n)

    def evaluate(self, tq: np.ndarray, order: int = 0) -> np.ndarray:
        """Derivative `order` (0..3) at times tq (M,) -> (M, n). Evaluated in chunks of CHUNK samples
        (the coefficient gather is (chunk, 6, n), never (M, 6, n))."""
        return self.evaluate_orders(tq, (order,))[0]

    def evaluate_orders(self, tq: np.ndarray, orders=(0, 1, 2)) -> list[np.ndarray]:
        """Several derivatives at times tq (M,) in one pass: a list of (M, n). In C when a compiler is
        available (runtime/motionc_quintic.c), else in numpy chunks."""
        tq = np.ascontiguousarray(tq, dtype=float)
        M, n = tq.shape[0], self.c.shape[2]
        out = [np.empty((M, n)) for _ in orders]
        lib = _c_quintic()
        if lib is not None and set(orders) <= {0, 1, 2} and len(self.t) >= 2:
            ptr = {o: out[i].ctypes.data for i, o in enumerate(orders)}
            c = np.ascontiguousarray(self.c, dtype=float)
            t = np.ascontiguousarray(self.t, dtype=float)
            lib.motionc_quintic_eval(len(t) - 1, n, t.ctypes.data, c.ctypes.data, M, tq.ctypes.data,
                                     ptr.get(0), ptr.get(1), ptr.get(2))
            return out
        for i in range(0, M, CHUNK):
            t = tq[i:i + CHUNK]
            k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
            d = np.matmul(_basis(t - self.t[k], orders), self.c[k])  # (m, orders, n)
            for j, o in enumerate(out):
                o[i:i + CHUNK] = d[:, j]
        return out


CHUNK = 1 << 15  # samples (or segments) per chunk in the vectorised evaluations

class Samples:
    """The smoothed output without holding it: sample i (time i dt, s) is the reference `Q` there,
    except the samples Ruckig planned (`idx` sorted, `over` (k, 3, n): q, qd, qdd) and the ones
    after the reference's end (`extra` (E, 3, n), coming to rest). `rows(a, b)` computes rows a..b-1,
    so a long trajectory is evaluated, checked and written chunk by chunk (memory O(chunk))."""

    def __init__(self, Q: Quintic, dt: float, M: int, idx: np.ndarray, over: np.ndarray, extra: np.ndarray):
        self.Q, self.dt, self.M, self.idx, self.over, self.extra = Q, dt, int(M), idx, over, extra
        self.n = Q.c.shape[2]

    def __len__(self) -> int:
        return self.M + len(self.extra)

    def rows(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q (rad), qd (rad/s), qdd (rad/s^2) of samples a..b-1, each (b - a, n)."""
        a, b = max(0, a), min(len(self), b)
        if b <= self.M:  # on the reference's timeline: evaluated in place, overrides by slice
            out = self.Q.evaluate_orders(np.arange(a, max(a, b)) * self.dt, (0, 1, 2))
            lo, hi = np.searchsorted(self.idx, (a, b))
            for k in range(3):
                out[k][self.idx[lo:hi] - a] = self.over[lo:hi, k]
            return out[0], out[1], out[2]
        return self.at(np.arange(a, max(a, b)))

    def at(self, i: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd of the samples `i` (ascending indices), each (len(i), n)."""
        i = np.asarray(i, dtype=np.int64)
        out = [np.empty((len(i), self.n)) for _ in range(3)]
        ref = i < self.M
        if ref.any():
            r = i[ref]
            for o, x in zip(out, self.Q.evaluate_orders(r * self.dt, (0, 1, 2)), strict=True):
                o[ref] = x
            pos = np.minimum(np.searchsorted(self.idx, r), max(len(self.idx) - 1, 0))
            hit = (self.idx[pos] == r) if len(self.idx) else np.zeros(len(r), bool)
            rows = np.flatnonzero(ref)[hit]
            for k in range(3):
                out[k][rows] = self.over[pos[hit], k]
        if not ref.all():
            e = self.extra[i[~ref] - self.M]
            for k in range(3):
                out[k][~ref] = e[:, k]
        return out[0], out[1], out[2]

    @property
    def q(self) -> _Rows:
        """The positions as a sliceable, row-computing view (`peak_ratios` reads it in chunks)."""
        return _Rows(self)

    def blocks(self, chunk: int | None = None, overlap: int = 0):
        """(a, b, (q, qd, qdd) of rows a .. b + overlap - 1) over the whole output, `chunk` (default
        CHUNK) rows at a time."""
        L, chunk = len(self), chunk or CHUNK
        for a in range(0, L, chunk):
            b = min(L, a + chunk)
            yield a, b, self.rows(a, b + overlap)


class _Rows:
    """Rows of `Samples.q` on demand: `len`, and slices with step 1."""

    def __init__(self, s: Samples):
        self.s = s

    def __len__(self) -> int:
        return len(self.s)

    def __getitem__(self, k: slice) -> np.ndarray:
        a, b, _ = k.indices(len(self.s))
        return self.s.rows(a, b)[0]


_QUINTIC = None


def _c_quintic():
    """The C evaluator (runtime/motionc_quintic.c), built once into the cache; None without a C
    compiler (numpy computes the same then)."""
    global _QUINTIC
    if _QUINTIC is None:
        _QUINTIC = False
        try:
            import ctypes

            from motionc.native import build_helper

            lib = ctypes.CDLL(str(build_helper("motionc_quintic")))
            L, P = ctypes.c_long, ctypes.c_void_p
            lib.motionc_quintic_eval.argtypes = [L, L, P, P, L, P, P, P, P]
            lib.motionc_quintic_eval.restype = None
            lib.motionc_quintic_ratio.argtypes = [L, L, P, P, L, P, P, P, ctypes.c_int, P]
            lib.motionc_quintic_ratio.restype = None
            lib.motionc_quintic_coeffs.argtypes = [L, L, P, P, P, P, P]
            lib.motionc_quintic_coeffs.restype = None
            _QUINTIC = lib
        except Exception:  # no compiler, or a build failure: numpy evaluates
            _QUINTIC = False
    return _QUINTIC or None


_DERIV = np.array([[1, 1, 1, 1, 1, 1], [0, 1, 2, 3, 4, 5], [0, 0, 2, 6, 12, 20], [0, 0, 0, 6, 24, 60]], dtype=float)


def _basis(s: np.ndarray, orders) -> np.ndarray:
    """Rows that give derivatives `orders` of a quintic from its coefficients: (..., len(orders), 6),
    row o, column p = p! / (p - o)! s^(p - o) (0 for p < o)."""
    pw = np.asarray(s, dtype=float)[..., None] ** np.arange(6.0)  # (..., 6): s^0 .. s^5
    out = np.zeros(pw.shape[:-1] + (len(orders), 6))
    for j, o in enumerate(orders):
        out[..., j, o:] = _DERIV[o, o:] * pw[..., :6 - o]
    return out


def spline_knots(t: np.ndarray, q: np.ndarray, window: float, rest_ends: bool
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration at each knot t (N,) of q (N, n) from one cubic smoothing
    spline (`smoothing_spline`, penalty lam * integral of q''^2) whose half-power cutoff is
    1 / `window` Hz: lam = (window / 2 pi)^4 / h for frame spacing h. One curve for all knots, so the
    knot states are consistent: the quintic through them is that cubic spline, and its jerk is the
    motion's, not the interpolation's (local fits per knot, e.g. Savitzky-Golay, disagree between
    neighbours by ~1e-4 rad, which a quintic over 1/120 s turns into ~70x a 2e4 rad/s^3 jerk limit).
    With `rest_ends`, the end knots get zero velocity and acceleration."""
    N = len(t)
    if N < 5:  # the spline needs 5 points: finite differences of the frames themselves
        v, a = knot_derivatives(t, q, rest_ends)
        return q.copy(), v, a
    h = median(np.diff(t))
    p, v, a = smoothing_spline(t, q, lam=(window / (2 * np.pi)) ** 4 / h)
    if rest_ends:
        v[0] = v[-1] = a[0] = a[-1] = 0.0
    return p, v, a


def smoothing_spline(x: np.ndarray, y: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The natural cubic smoothing spline f minimising sum |y_i - f(x_i)|^2 + lam integral f''^2 (the
    problem of scipy's `make_smoothing_spline` with that `lam` and unit weights, tests/test_smooth.py
    checks they agree): its value, first and second derivative at the knots x (N >= 3,
    ascending), each (N, n) for y (N, n). Reinsch's form (Green & Silverman, Nonparametric
    Regression and GLMs, 1994, ch. 2): with Q (N, N-2) the second-difference matrix and R (N-2, N-2)
    tridiagonal, (R + lam Q^T Q) gamma = Q^T y gives the interior second derivatives gamma (zero at
    the ends) and f(x) = y - lam Q gamma; one banded Cholesky solve for every column (vectorised:
    scipy's builds its penalty in a Python loop over the knots, 2 s of a 200k-frame clip)."""
    from motionc.lapack import solveh_banded  # scipy's LAPACK routine without scipy.linalg's import

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    h = np.diff(x)  # (N-1,)
    qa, qc = 1.0 / h[:-1], 1.0 / h[1:]  # column m of Q: rows m, m+1, m+2 = qa, qb, qc
    qb = -qa - qc
    m = len(qa)  # N - 2
    ab = np.zeros((3, m))  # upper form: ab[2 + i - j, j] = A[i, j]
    ab[2] = (h[:-1] + h[1:]) / 3 + lam * (qa**2 + qb**2 + qc**2)
    ab[1, 1:] = h[1:-1] / 6 + lam * (qb[:-1] * qa[1:] + qc[:-1] * qb[1:])
    ab[0, 2:] = lam * (qc[:-2] * qa[2:])
    rhs = np.empty((m, y.shape[1]))
    for i in range(0, m, CHUNK):  # rows in chunks: the temporaries stay O(chunk)
        j = min(m, i + CHUNK)
        rhs[i:j] = qa[i:j, None] * y[i:j] + qb[i:j, None] * y[i + 1:j + 1] + qc[i:j, None] * y[i + 2:j + 2]
    gamma = np.zeros_like(y)
    gamma[1:-1] = solveh_banded(ab, rhs)
    del rhs
    g = y.copy()  # y - lam Q gamma
    d = np.empty_like(y)
    for i in range(0, m, CHUNK):
        j = min(m, i + CHUNK)
        gi = lam * gamma[i + 1:j + 1]
        g[i:j] -= qa[i:j, None] * gi
        g[i + 1:j + 1] -= qb[i:j, None] * gi
        g[i + 2:j + 2] -= qc[i:j, None] * gi
    for i in range(0, m + 1, CHUNK):
        j = min(m + 1, i + CHUNK)
        hh = h[i:j, None]
        d[i:j] = (g[i + 1:j + 1] - g[i:j]) / hh - hh * (2 * gamma[i:j] + gamma[i + 1:j + 1]) / 6
    d[-1] = (g[-1] - g[-2]) / h[-1] + h[-1] * (gamma[-2] + 2 * gamma[-1]) / 6
    return g, d, gamma


def clip_knots(q: np.ndarray, v: np.ndarray, a: np.ndarray, lim: JointLimits, margin: float = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Knot states (N, n) kept `margin` (rad, default MARGIN; at most a quarter of the range) inside
    the position limits: a knot beyond is put there at rest (zero velocity and acceleration for that
    joint), so the reference holds the joint there instead of arriving with the spline's velocity at a
    knot moved under it (a kink no follower can take: the follower's targets, clipped the same way,
    were then off the reference, and Ruckig chased them in synchronised plans that lagged every
    joint, up to 0.4 rad on H1-2's wrist-pitch limits)."""
    m = np.minimum(MARGIN if margin is None else margin, (lim.upper - lim.lower) / 4)
    lo, hi = lim.lower + m, lim.upper - m
    out = (q < lo) | (q > hi)
    if not out.any():
        return q, v, a
    return np.clip(q, lo, hi), np.where(out, 0.0, v), np.where(out, 0.0, a)


def knot_derivatives(t: np.ndarray, q: np.ndarray, rest_ends: bool) -> tuple[np.ndarray, np.ndarray]:
    """Three-point finite-difference velocity and acceleration at each knot (non-uniform t)."""
    N = len(t)
    v = np.zeros_like(q)
    a = np.zeros_like(q)
    if N >= 3:
        h0 = (t[1:-1] - t[:-2])[:, None]
        h1 = (t[2:] - t[1:-1])[:, None]
        d0 = q[1:-1] - q[:-2]
        d1 = q[2:] - q[1:-1]
        v[1:-1] = (h0**2 * d1 + h1**2 * d0) / (h0 * h1 * (h0 + h1))
        a[1:-1] = 2 * (h0 * d1 - h1 * d0) / (h0 * h1 * (h0 + h1))
    if N >= 2 and not rest_ends:
        v[0] = (q[1] - q[0]) / (t[1] - t[0])
        v[-1] = (q[-1] - q[-2]) / (t[-1] - t[-2])
        if N >= 3:
            a[0], a[-1] = a[1], a[-2]
    return v, a


def quintic(t: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray, out: np.ndarray | None = None) -> Quintic:
    """Quintic Hermite segments through (q, v, a) at the knots t (in C when a compiler is available,
    runtime/motionc_quintic.c, else numpy: the same formulas). `out`: a (K, 6, n) array to fill (a
    reference no longer needed: no new pages to fault in for a long clip)."""
    K = len(t) - 1
    c = np.empty((K, 6, q.shape[1])) if out is None else out  # filled in place, segments in chunks: the
    lib = _c_quintic()
    if lib is not None and K > 0:
        t, q, v, a = (np.ascontiguousarray(x, dtype=float) for x in (t, q, v, a))
        lib.motionc_quintic_coeffs(K, q.shape[1], t.ctypes.data, q.ctypes.data, v.ctypes.data, a.ctypes.data,
                                   c.ctypes.data)
        return Quintic(t=t, c=c)
    for i in range(0, K, CHUNK):  # expression temporaries are O(chunk), not O(K)
        j = min(K, i + CHUNK)
        T = (t[i + 1:j + 1] - t[i:j])[:, None]
        p0, p1, v0, v1, a0, a1 = q[i:j], q[i + 1:j + 1], v[i:j], v[i + 1:j + 1], a[i:j], a[i + 1:j + 1]
        c[i:j, 0], c[i:j, 1], c[i:j, 2] = p0, v0, a0 / 2
        c[i:j, 3] = (20 * (p1 - p0) - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
        c[i:j, 4] = (30 * (p0 - p1) + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
        c[i:j, 5] = (12 * (p1 - p0) - 6 * (v1 + v0) * T - (a0 - a1) * T**2) / (2 * T**5)
    return Quintic(t=t, c=c)


def _segment_ratio(Q: Quintic, lim: JointLimits, samples: int = 12, jerk: bool = True,
                   segs: np.ndarray | None = None) -> np.ndarray:
    """Per segment (or for the segments `segs` only: an array of their factors), the factor by which
    its duration must grow for v, a (and j) to fit the limits (each checked at `samples` points of
    the segment; segments in chunks: memory O(chunk))."""
    T = Q.t[1:] - Q.t[:-1]
    C = Q.c
    if segs is not None:
        segs = np.asarray(segs, dtype=np.int64)
        T, C = T[segs], C[segs]
    K = len(T)
    lib = _c_quintic()
    if lib is not None and K > 0:
        r = np.empty(K)
        c, T = np.ascontiguousarray(C, dtype=float), np.ascontiguousarray(T, dtype=float)
        lims = [np.ascontiguousarray(x, dtype=float) for x in (lim.velocity, lim.acceleration, lim.jerk)]
        lib.motionc_quintic_ratio(K, c.shape[2], T.ctypes.data, c.ctypes.data, samples, *(x.ctypes.data for x in lims),
                                  int(jerk), r.ctypes.data)
        return r
    u = np.linspace(0.0, 1.0, samples)
    checks = [(1, lim.velocity, 1.0), (2, lim.acceleration, 0.5)] + ([(3, lim.jerk, 1.0 / 3.0)] if jerk else [])
    orders = tuple(o for o, _, _ in checks)
    r = np.zeros(K)
    # on the unit interval (s = T u) segment k's coefficients are c_p T^p, and d^o/dt^o = T^-o d^o/du^o:
    # one fixed (samples x orders, 6) basis for every segment
    B = _basis(u, orders).reshape(samples * len(orders), 6)
    step = max(1, CHUNK // samples)
    for a in range(0, K, step):
        b = min(K, a + step)
        Tk = T[a:b]
        cu = C[a:b] * (Tk[:, None] ** np.arange(6.0))[:, :, None]  # (k, 6, n)
        d = np.abs(np.matmul(B, cu)).reshape(b - a, samples, len(orders), -1).max(axis=1)  # (k, orders, n)
        for j, (o, lim_k, power) in enumerate(checks):
            r[a:b] = np.maximum(r[a:b], (d[:, j] / (lim_k * Tk[:, None] ** o)).max(axis=1) ** power)
    return r


@dataclass(frozen=True)
class Smoothed:
    time: np.ndarray  # (M,) s, at the control rate
    samples: Samples  # q, qd, qdd of every sample, computed on demand (`rows`)
    rate: float  # Hz
    policy: str
    knot_time: np.ndarray  # (N,) the (possibly retimed) time of each IK frame in the output, s
    time_added: float  # s, by time scaling (and coming to rest)
    max_deviation: float  # rad, largest |q - q_ik| at the IK frames (their times in the output)
    ruckig_fraction: float  # fraction of mocap intervals that Ruckig had to plan
    dynamics: Dynamics | None = None  # gives `tau`, when dynamics were given
    peak_torque_ratio: float = float("nan")  # largest |tau| / effort limit (nan: no dynamics or no limits)
    static_overload: int = 0  # samples where gravity alone exceeds an effort limit (timing cannot help)
    repairs: int = 0  # verification rounds that had to re-plan segments or slow them further
    time_stretch: float = 1.0  # uniform slow-down applied after the bounded search left a force over (1: none)
    samples_force_over: int = 0  # output samples with a force over its effort limit
    samples_gravity_over: int = 0  # of those, samples where gravity alone exceeds the limit (no timing helps)
    # the last whole-clip verification of these samples: "peaks" (`peak_ratios`) and, with dynamics,
    # "tau" ((M, n) float32); None where it was not kept
    kept: dict | None = field(default=None, repr=False, compare=False)

    def rows(self, a: int, b: int, dynamics: Dynamics | None = None, stored_tau: bool = False
             ) -> dict[str, np.ndarray]:
        """Samples a..b-1: time (s), q (rad), qd (rad/s), qdd (rad/s^2) and, with dynamics (these or
        the ones smoothing used), tau (N m, inverse dynamics of (q, qd, qdd)). `stored_tau`: tau as a
        float32 file stores it, from the verification's own pass where it was kept (no second one)."""
        q, qd, qdd = self.samples.rows(a, b)
        out = {"time": self.time[a:b], "q": q, "qd": qd, "qdd": qdd}
        dyn = dynamics or self.dynamics
        if stored_tau and self.kept is not None and "tau" in self.kept and dyn is self.dynamics:
            out["tau"] = self.kept["tau"][a:b]
        elif dyn is not None:
            out["tau"] = dyn.inverse(q, qd, qdd)
        return out

    def peak_ratios(self, lim: JointLimits) -> tuple[float, float, float]:
        """`peak_ratios` of the samples (from the verification's pass where it was kept)."""
        if self.kept is not None and "peaks" in self.kept:
            return tuple(self.kept["peaks"])
        return peak_ratios(self.samples.q, 1.0 / self.rate, lim)

    # whole arrays, for short clips and tests (a long output is read with `rows`)
    @cached_property
    def q(self) -> np.ndarray:  # (M, n) rad
        return self._whole(0)

    @cached_property
    def qd(self) -> np.ndarray:  # (M, n) rad/s
        return self._whole(1)

    @cached_property
    def qdd(self) -> np.ndarray:  # (M, n) rad/s^2
        return self._whole(2)

    @cached_property
    def tau(self) -> np.ndarray | None:  # (M, n) N m, inverse dynamics of (q, qd, qdd), with dynamics
        return None if self.dynamics is None else self.dynamics.inverse(self.q, self.qd, self.qdd)

    def _whole(self, k: int) -> np.ndarray:
        out = np.empty((len(self.samples), self.samples.n))
        for a, b, r in self.samples.blocks():
            out[a:b] = r[k]
        return out


def fd_derivatives(q: np.ndarray, dt: float):
    """Finite-difference velocity, acceleration and jerk of samples q (M, n) at spacing dt (each order
    the difference of the one before, as `np.diff(q, n=k)` computes it)."""
    d1 = np.diff(q, axis=0)
    d2 = np.diff(d1, axis=0)
    return d1 / dt, d2 / dt**2, np.diff(d2, axis=0) / dt**3


def peak_ratios(q: np.ndarray, dt: float, lim: JointLimits) -> tuple[float, float, float]:
    """Largest |velocity|, |acceleration| and |jerk| over their limits, from finite differences of the
    samples q (M, n) at spacing dt (as `fd_derivatives`), in chunks: memory O(chunk), not O(M)."""
    peaks = [0.0, 0.0, 0.0]
    for i in range(0, max(len(q) - 1, 0), CHUNK):
        v, a, j = fd_derivatives(q[i:i + CHUNK + 3], dt)  # overlapping by 3: every difference is seen
        for k, (d, lk) in enumerate(((v, lim.velocity), (a, lim.acceleration), (j, lim.jerk))):
            if len(d):
                peaks[k] = max(peaks[k], float((np.abs(d) / lk).max()))
    return peaks[0], peaks[1], peaks[2]


def _ruckig_limits(lim: JointLimits, jerk_share: np.ndarray, acc_share: np.ndarray | float = 1.0) -> JointLimits:
    """The limits Ruckig plans with: RUCKIG_SHARE of each, jerk times `jerk_share` and acceleration
    times `acc_share` (per joint: a joint whose forces a Ruckig segment pushed over its effort limit)."""
    return JointLimits(lim.lower, lim.upper, lim.velocity * RUCKIG_SHARE,
                       lim.acceleration * np.minimum(acc_share, RUCKIG_SHARE),
                       lim.jerk * np.minimum(jerk_share, RUCKIG_SHARE))


def brake_distance(v: np.ndarray, a: np.ndarray, A: np.ndarray, J: np.ndarray) -> np.ndarray:
    """How far (rad, >= 0) a joint at velocity v (rad/s) and acceleration a (rad/s^2), both signed
    towards a limit, still travels towards it when it brakes to rest as fast as |acceleration| <= A
    and |jerk| <= J allow: jerk -J down to -a_m, a hold at -A if a_m reaches A, jerk +J up to 0 at
    v = 0, a_m^2 = (2 J v + a^2) / 2 (exact, elementwise). A joint already braking (a < 0) with
    v < a^2 / 2J stops while its deceleration ramps out: the first root of v + a t + J t^2 / 2. A
    joint moving away (v < 0) is counted from v = 0 where a > 0 (an upper bound: its own braking
    from v < 0 travels less), and travels 0 where a <= 0."""
    v, a = np.broadcast_arrays(np.asarray(v, float), np.asarray(a, float))
    A, J = np.broadcast_to(A, v.shape), np.broadcast_to(J, v.shape)
    v = np.where(a > 0, np.maximum(v, 0.0), v)
    out = np.zeros(v.shape)
    # elementwise, so only the joints that move towards the limit are computed (the others travel 0),
    # and the early stop only where it applies (numpy's power of a negative base is its slow path)
    m = np.flatnonzero(~((v <= 0) & (a <= 0)))
    if not m.size:
        return out
    v, a, A, J = (np.take(x, m) for x in (v, a, A, J))
    v = np.maximum(v, 0.0)
    early = np.flatnonzero((a < 0) & (v < a * a / (2 * J)))  # stops while the deceleration ramps out
    am = np.minimum(np.sqrt(np.maximum((2 * J * v + a * a) / 2, 0.0)), A)
    t1 = np.maximum(a + am, 0.0) / J
    v1 = v + a * t1 - J * t1**2 / 2
    d = v * t1 + a * t1**2 / 2 - J * t1**3 / 6
    t3 = am / J
    t2 = np.maximum(v1 - am * t3 / 2, 0.0) / np.maximum(A, 1e-300)  # the hold: what the last ramp leaves
    d += v1 * t2 - am * t2**2 / 2
    v2 = v1 - am * t2
    d += v2 * t3 - am * t3**2 / 2 + J * t3**3 / 6
    if early.size:
        ve, ae, Je = v[early], a[early], J[early]
        with np.errstate(invalid="ignore"):
            te = (-ae - np.sqrt(np.maximum(ae * ae - 2 * Je * ve, 0.0))) / Je
        d[early] = ve * te + ae * te**2 / 2 + Je * te**3 / 6
    np.put(out, m, np.maximum(d, 0.0))
    return out


def _feasible_target(p, v, acc, lim: JointLimits):
    """(v, a) at positions p clipped to a state Ruckig can reach and leave: |v| <= v_max, |a| <= a_max,
    |v| + a^2 / (2 j_max) <= v_max, and a joint moving towards a position limit must be able to brake
    to rest before it: its exact jerk-limited braking distance from (v, a) (`brake_distance`, a
    deceleration already under way counted) within 90% of the room left; else its velocity is capped
    to what brakes from zero acceleration (distance v t_j + v^2 / (2 a_max), t_j = a_max / j_max, an
    upper bound) and its acceleration zeroed. Returns the state and whether it had to change."""
    A, J = lim.acceleration, lim.jerk  # Ruckig's limits (`_ruckig_limits`)
    vcap, acap = lim.velocity * 0.999999, A * 0.999999
    tv = np.clip(v, -vcap, vcap)
    tj = A / J
    room_up, room_lo = np.maximum(lim.upper - p, 0.0), np.maximum(p - lim.lower, 0.0)
    brake = [0.9 * A * (np.sqrt(tj**2 + 2 * d / A) - tj) for d in (room_up, room_lo)]
    room = np.sqrt(2 * J * np.maximum(vcap - np.abs(tv), 0.0)) * 0.999
    ta = np.clip(np.clip(acc, -acap, acap), -room, room)
    braked = ((brake_distance(tv, ta, A, J) > 0.9 * room_up)
              | (brake_distance(-tv, -ta, A, J) > 0.9 * room_lo))
    tv = np.where(braked, np.clip(tv, -brake[1], brake[0]), tv)
    ta = np.where(braked, 0.0, ta)
    return tv, ta, np.any((tv != v) | (ta != acc), axis=-1)  # per row (knot)


def _follow(Q: Quintic, ts: np.ndarray, lim: JointLimits, rest_end: bool, margin: np.ndarray,
            force: np.ndarray | None = None, jerk_share: np.ndarray | float = 1.0,
            acc_share: np.ndarray | float = 1.0, seg_scale: np.ndarray | None = None,
            ratio: np.ndarray | None = None, acc_seg: np.ndarray | None = None,
            jerk_seg: np.ndarray | None = None):
    """Samples of the reference Q at times ts, within the limits: a segment whose continuous velocity,
    acceleration and jerk are within the limits, that stays `margin` inside the position limits up
    to and including its end knot, and that is entered on the reference, is copied; any other (and
    any with `force` set) is replaced by a Ruckig trajectory from where the robot is to the segment's
    end state, at least as long as the segment (state-to-state, so Community Ruckig suffices). The
    robot is on the reference only where its state equals the reference's (a knot moved inside the
    margin, or a target velocity Ruckig cannot reach, keeps it off until a later knot is reached).
    `seg_scale` (K,) in (0, 1]: segment k is planned with every joint's acceleration limit times x
    (its inertial forces scale with it; velocity and jerk limits unchanged, so a joint moving fast
    can still brake before its position limit). `acc_seg` (K, n): per segment and joint, a further
    factor on the acceleration limits (1: none), `jerk_seg` (K, n) the same on the jerk limits.
    `ratio`: `_segment_ratio(Q, lim)`, if known.
    Returns (samples, planned (K,) the segments Ruckig planned, onref (K+1,) whether the follower
    is on the reference's own state at each knot: a follow started there from the reference gives
    the same samples)."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    n = Q.c.shape[2]
    K = len(Q.t) - 1
    ok = (_segment_ratio(Q, lim) if ratio is None else ratio) <= 0.995
    if force is not None:
        ok &= ~force
    # samples of segment k: bounds[k]:bounds[k+1] (a sample's segment is the last k with t[k] <= its
    # time, clipped to 0..K-1: the first and last bounds are 0 and M)
    bounds = np.concatenate([[0], np.searchsorted(ts, Q.t[1:K], side="left"), [len(ts)]])
    # Ruckig's targets stay `margin` inside the joint limits: its trajectories may overshoot a target
    ref_p, knot_v, knot_a = Q.evaluate_orders(Q.t, (0, 1, 2))
    knot_p = np.clip(ref_p, lim.lower + margin, lim.upper - margin)
    moved = np.any(knot_p != ref_p, axis=1)  # knots Ruckig targets off the reference
    otg = Ruckig(n)
    inp = InputParameter(n)
    traj = Trajectory(n)
    rl = _ruckig_limits(lim, np.broadcast_to(jerk_share, lim.jerk.shape), acc_share)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (x.tolist() for x in
                                                            (rl.velocity, rl.acceleration, rl.jerk))
    # every knot as a Ruckig target (row by row, so in chunks of knots: temporaries O(chunk))
    parts = [_feasible_target(knot_p[i:i + CHUNK], knot_v[i:i + CHUNK], knot_a[i:i + CHUNK], rl)
             for i in range(0, len(knot_p), CHUNK)]
    tgt_v, tgt_a, tgt_changed = (np.concatenate([x[j] for x in parts]) for j in range(3))
    del parts
    tgt_changed |= moved
    v0, a0, changed = tgt_v[0], tgt_a[0], bool(tgt_changed[0])
    state = (knot_p[0], v0, a0)
    t_state = Q.t[0]
    on_ref = not changed
    planned = np.zeros(K, dtype=bool)  # segments Ruckig planned
    onref = np.zeros(K + 1, dtype=bool)
    onref[0] = on_ref
    lo_m, hi_m = lim.lower + margin, lim.upper - margin
    inside = np.concatenate([np.all((P >= lo_m) & (P <= hi_m), axis=1) for P in
                             (Q.evaluate(ts[i:i + CHUNK], 0) for i in range(0, len(ts), CHUNK))]
                            or [np.zeros(0, bool)])
    # segments the reference covers as it is (on it, within the limits, ending on a knot Ruckig would
    # target unchanged): skipped in runs, not one by one
    n_out = np.concatenate([[0], np.cumsum(~inside)])
    copy_ok = ok & (n_out[bounds[1:]] == n_out[bounds[:-1]]) & ~tgt_changed[1:]
    need = np.flatnonzero(~copy_ok)
    idx, over = [], []  # the output is the reference, but where Ruckig takes over: those samples
    k = 0
    while k < K:
        lo, hi = bounds[k], bounds[k + 1]
        if on_ref and copy_ok[k]:
            nxt = need[np.searchsorted(need, k)] if need.size and need[-1] >= k else K  # next segment to plan
            # on the reference's own state there (not a knot moved inside the margin: issue 13's glitch)
            state, t_state = (ref_p[nxt], knot_v[nxt], knot_a[nxt]), Q.t[nxt]
            onref[k:nxt + 1] = True
            k = nxt
            continue
        tv, ta, changed = tgt_v[k + 1], tgt_a[k + 1], bool(tgt_changed[k + 1])
        x = 1.0 if seg_scale is None else float(seg_scale[k])
        if acc_seg is not None and np.any(acc_seg[k] < 1.0):
            x = x * np.minimum(acc_seg[k], 1.0)
        xj = 1.0 if jerk_seg is None else np.minimum(jerk_seg[k], 1.0)
        gentler = np.any(np.asarray(x) < 1.0) or np.any(np.asarray(xj) < 1.0)
        if gentler:  # a segment whose forces were over: gentler limits, and a target they can reach
            rk = JointLimits(rl.lower, rl.upper, rl.velocity, rl.acceleration * x, rl.jerk * xj)
            tv, ta, ch = _feasible_target(knot_p[k + 1][None], knot_v[k + 1][None], knot_a[k + 1][None], rk)
            tv, ta, changed = tv[0], ta[0], changed or bool(ch[0])
            inp.max_velocity, inp.max_acceleration, inp.max_jerk = (y.tolist() for y in
                                                                    (rk.velocity, rk.acceleration, rk.jerk))
        inp.current_position, inp.current_velocity, inp.current_acceleration = (np.asarray(x).tolist() for x in state)
        inp.target_position, inp.target_velocity, inp.target_acceleration = (knot_p[k + 1].tolist(), tv.tolist(),
                                                                             ta.tolist())
        inp.minimum_duration = float(Q.t[k + 1] - t_state)
        how = _plan(otg, inp, traj, k, Result)
        if how:  # had to aim for rest at the target
            tv, ta, changed = np.zeros(n), np.zeros(n), True
        out = _outside(traj, lim)
        if out.any():  # Community Ruckig ignores position limits: those joints re-planned to rest at the target
            tv, ta, changed = np.where(out, 0.0, tv), np.where(out, 0.0, ta), True
            inp.target_velocity, inp.target_acceleration = tv.tolist(), ta.tolist()
            how = _plan(otg, inp, traj, k, Result)
            if how:
                tv, ta = np.zeros(n), np.zeros(n)
        if gentler:
            inp.max_velocity, inp.max_acceleration, inp.max_jerk = (y.tolist() for y in
                                                                    (rl.velocity, rl.acceleration, rl.jerk))
        planned[k] = True
        if hi > lo:
            idx.append(np.arange(lo, hi))
            over.append(np.array([traj.at_time(ts[i] - t_state) for i in range(lo, hi)], dtype=float))
        t_end = Q.t[k + 1]
        arrived = traj.duration <= (t_end - t_state) + 1e-9 and how < 2  # (velocity control: not on the knot)
        if arrived:
            state = (knot_p[k + 1], tv, ta)
            on_ref = not changed
        else:
            state = traj.at_time(t_end - t_state)
            on_ref = False
        onref[k + 1] = on_ref
        t_state = t_end
        k += 1
    idx = np.concatenate(idx) if idx else np.zeros(0, dtype=np.int64)
    over = np.concatenate(over) if over else np.zeros((0, 3, n))
    if len(ts) and ts[-1] >= Q.t[-1] - 1e-12:  # the last sample sits on the last knot
        last = np.array([np.asarray(x, dtype=float) for x in state])[None]
        if idx.size and idx[-1] == len(ts) - 1:
            over[-1] = last[0]
        else:
            idx, over = np.append(idx, len(ts) - 1), np.concatenate([over, last])
    dt = ts[1] - ts[0] if len(ts) > 1 else 0.002
    S = Samples(Q, float(dt), len(ts), idx, over, np.zeros((0, 3, n)))
    extra = []
    q_end, qd_end, qdd_end = (x[-1] for x in S.rows(len(ts) - 1, len(ts)))
    if rest_end and not (np.allclose(qd_end, 0) and np.allclose(qdd_end, 0)):
        inp.current_position, inp.current_velocity, inp.current_acceleration = (x.tolist() for x in (q_end, qd_end,
                                                                                                      qdd_end))
        inp.target_position = q_end.tolist()
        inp.target_velocity, inp.target_acceleration = [0.0] * n, [0.0] * n
        inp.minimum_duration = None
        from ruckig import RuckigError

        try:
            otg.calculate(inp, traj)
        except (RuntimeError, RuckigError):
            # Community Ruckig can fail on a near-rest state returning to its own position (a hypothesis
            # case: v 2e-3 rad/s, a -2.7 rad/s^2); then brake to rest in velocity control (the position
            # drifts by the braking distance only, checked against the limits like every sample)
            from ruckig import ControlInterface

            inp.control_interface = ControlInterface.Velocity
            _plan(otg, inp, traj, K, Result)
        k = 1
        while k * dt < traj.duration + dt:
            extra.append(traj.at_time(min(k * dt, traj.duration)))
            k += 1
    if extra:
        S = Samples(Q, S.dt, S.M, idx, over, np.array(extra, dtype=float))
    return S, planned, onref


def _plan(otg, inp, traj, k: int, Result) -> int:
    """Ruckig's trajectory for `inp`. Community Ruckig's step 1 can fail on a joint that starts and
    ends at the same position with near-zero velocity and acceleration (a random clip clipped at a
    position limit: v -3e-5 rad/s, a -3e-3 rad/s^2 to v -3e-4, a -1e-2 in 1/30 s); then the same
    target at rest, and last a brake to rest in velocity control (the position moves by the braking
    distance only, and every sample is checked against the limits). Returns 0 (as asked), 1 (the
    target at rest) or 2 (braked to rest in velocity control: the end position is the plan's)."""
    from ruckig import ControlInterface, RuckigError  # not a RuntimeError

    err = ""
    for attempt in range(3):
        if attempt:
            inp.target_velocity = [0.0] * len(inp.target_velocity)
            inp.target_acceleration = [0.0] * len(inp.target_acceleration)
        if attempt == 2:
            inp.control_interface = ControlInterface.Velocity
        try:
            res = otg.calculate(inp, traj)
        except (RuntimeError, RuckigError, ValueError) as exc:  # ValueError: a code the binding cannot map
            err = str(exc).strip().splitlines()[0]
            continue
        finally:
            inp.control_interface = ControlInterface.Position
        if res in (Result.Working, Result.Finished):
            return attempt
        err = str(res)
    raise MotioncError(f"Ruckig failed in segment {k}: {err}")


def _outside(traj, lim: JointLimits) -> np.ndarray:
    """(n,) joints whose planned trajectory leaves the position limits somewhere."""
    return np.array([e.min < lo or e.max > hi
                     for e, lo, hi in zip(traj.position_extrema, lim.lower, lim.upper, strict=True)])


RAMP_SHARE = 0.25  # of each acceleration limit, for the path acceleration of a change of slow-down


def _knot_profile(need: np.ndarray, t: np.ndarray, v: np.ndarray, acc_limit: np.ndarray, width: int
                  ) -> np.ndarray:
    """A slow-down factor at each knot (K+1,) from each interval's required factor `need` (K,): the
    smallest profile >= the needs of both intervals a knot bounds whose slope d sigma / dt stays
    where the acceleration it adds, |v| sigma_t / sigma^3, is at most RAMP_SHARE of the limit (v the
    knot velocities (K+1, n) of the unwarped reference, t their times); a forward and a backward
    pass of sigma_k = max(need_k, sigma_(k-1) - slope_k dt), each a cumulative maximum (O(K), no
    loop). Then smoothed with a Hann window of +-width knots (C2 ramps; the caller re-checks)."""
    from numpy.lib.stride_tricks import sliding_window_view

    knot = np.maximum(np.concatenate([need[:1], need]), np.concatenate([need, need[-1:]]))
    with np.errstate(divide="ignore"):
        rate = RAMP_SHARE * np.min(acc_limit / np.maximum(np.abs(v), 1e-9), axis=1) * knot**3  # 1/s
    drop = np.concatenate([[0.0], np.minimum(rate[1:], rate[:-1]) * np.diff(t)])  # allowed fall per interval
    u = np.cumsum(drop)
    fwd = np.maximum.accumulate(knot + u) - u
    ub = np.cumsum(np.concatenate([[0.0], drop[:0:-1]]))  # the same backwards in time
    bwd = (np.maximum.accumulate(knot[::-1] + ub) - ub)[::-1]
    prof = np.maximum(fwd, bwd)
    w = np.hanning(2 * width + 3)[1:-1]
    return np.maximum(1.0, sliding_window_view(np.pad(prof, width, mode="edge"), 2 * width + 1) @ (w / w.sum()))


def first_root(g: np.ndarray, b: np.ndarray, c: np.ndarray, upper, lower) -> np.ndarray:
    """The largest x in (0, 1] with lower <= g + b x + c x^2 <= upper on all of (0, x] (the first
    positive root of either bound, else 1), elementwise over (M, n) arrays; bounds (n,) (inf: none).
    Elements that cannot reach a bound on (0, 1] (|b| and |c| too small: most of them) are skipped.
    Where g itself is outside, the first root beyond g's side is returned (the caller decides)."""
    x = np.ones(g.shape)
    up, lo = np.broadcast_to(upper, g.shape), np.broadcast_to(lower, g.shape)
    m = ((g + np.maximum(b, 0.0) + np.maximum(c, 0.0) >= up) | (g + np.minimum(b, 0.0) + np.minimum(c, 0.0) <= lo))
    if not m.any():
        return x
    gm, bm, cm, xm = g[m], b[m], c[m], np.ones(int(m.sum()))
    for L in (up[m], lo[m]):  # first x in (0, 1] with tau(x) = L
        d = gm - L
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            disc = bm * bm - 4 * cm * d
            h = -(bm + np.where(bm >= 0, 1.0, -1.0) * np.sqrt(np.maximum(disc, 0.0))) / 2  # stable roots
            roots = np.stack([h / cm, d / h])  # c = 0: d / h = -d / b, the linear case
        roots = np.where((disc >= 0) & np.isfinite(roots) & (roots > 0), roots, np.inf)
        xm = np.minimum(xm, roots.min(axis=0))
    x[m] = xm
    return x


def _torque_sigma(Q: Quintic, dyn: Dynamics, samples: int = 3, segs: np.ndarray | None = None
                  ) -> tuple[np.ndarray, int]:
    """Per segment, the smallest slow-down factor that brings the joint forces within TORQUE_SHARE of
    the effort limits. A local time scaling by sigma divides velocities by sigma and accelerations
    by sigma^2, so with x = 1 / sigma: tau(x) = g(q) + b x + c x^2, b = the viscous damping and c =
    the rest (inertia, Coriolis; `Dynamics.split`, one RNEA pass); the largest x in (0, 1] keeping tau(x) within
    the limits is the first positive root of tau(x) = limit (exact per sample, no iteration). Where
    gravity alone exceeds a limit, no timing helps: those samples are counted and left at 1.
    Each segment is sampled at `samples` points from its start (its end is the next one's start).
    `segs`: only these segments (the factor of the others is returned as 1)."""
    K = len(Q.t) - 1
    idx = np.arange(K) if segs is None else np.asarray(segs, dtype=int)
    out = np.ones(K)
    if idx.size == 0:
        return out, 0
    s = np.arange(samples) / samples  # from the segment's start, not its end (the next segment's start)
    lim = dyn.limits
    static_n = 0
    step = max(1, CHUNK // samples)  # segments per chunk: memory O(chunk), not O(K)
    for c0 in range(0, len(idx), step):
        ix = idx[c0:c0 + step]
        t_a, t_b = Q.t[ix], Q.t[ix + 1]
        tq = np.minimum((t_a[:, None] + (t_b - t_a)[:, None] * s[None, :]).ravel(), np.repeat(t_b, samples) - 1e-12)
        q, qd, qdd = Q.evaluate_orders(tq, (0, 1, 2))
        g, b, c = dyn.split(q, qd, qdd)
        x = first_root(g, b, c, TORQUE_SHARE * lim.upper, TORQUE_SHARE * lim.lower)
        # gravity beyond the planned share, or so close to it that more than STRETCH_MAX would be needed:
        # no timing helps (left, counted; slowing for them would only add time)
        static = (g > TORQUE_SHARE * lim.upper) | (g < TORQUE_SHARE * lim.lower)
        x = np.where(static | (x < 1.0 / STRETCH_MAX), 1.0, x)
        out[ix] = 1.0 / x.reshape(len(ix), samples, -1).min(axis=(1, 2))
        static_n += int(static.any(axis=1).sum())
    return out, static_n


def _warp(t_ik, q_k, v, a, sigma_min, lim, window, h_ik, dyn: Dynamics | None = None,
          tau0: np.ndarray | None = None, Q0: Quintic | None = None, r0: np.ndarray | None = None,
          buf: np.ndarray | None = None, state: dict | None = None, round_dt: float | None = None
          ) -> tuple[np.ndarray, Quintic, np.ndarray, np.ndarray, np.ndarray]:
    """Knot times, reference, each interval's slow-down need, its kinematic ratio
    (`_segment_ratio` of the returned reference) and the segments whose reference changed, after
    slowing the clip down locally by what brings each interval's velocity, acceleration and jerk
    (and with `dyn`, joint forces: `_torque_sigma` of the warped reference; `tau0`: that of the
    unwarped one, if known) within the limits, and at least `sigma_min`. `Q0`, `r0`: the unwarped
    reference and its ratios, if known; `buf`: a (K, 6, n) array nothing else holds, filled with the
    references built here (a long clip's coefficients are then not faulted in afresh). The
    warp t' = integral of sigma(t) dt has a smooth factor sigma at the knots (`_knot_profile`), and
    the knot states follow the chain rule (v' = v / sigma, a' = a / sigma^2 - v sigma_t / sigma^3,
    sigma_t = d sigma / dt), so the reference stays consistent: a warped spline, not new noise.
    A segment depends on its two knots only, so after each warp only the segments whose knots moved
    are re-evaluated (ratios and forces). `state`: a dict this function keeps between calls (the
    profile, ratios and knot times of the last call; "filled": the array holding the last build's
    coefficients, or those of the unwarped reference before a first call): a call builds and re-checks
    only what moved since,
    and with `round_dt` (s) the time each stretch of changed intervals adds is rounded up to whole
    control samples (`_round_bumps`), so that every knot after it moves by whole samples."""
    t0 = t_ik - t_ik[0]
    need = np.maximum(np.asarray(sigma_min, dtype=float), 1.0)
    width = max(1, int(round(0.25 * window / h_ik)))
    fresh = state is None or "sk" not in state
    state = {} if state is None else state
    if fresh:
        state.update(sk=np.ones(len(t0)), dsk=np.zeros(len(t0)), bump=None)
    state["buf"] = buf
    sk_prev, t_prev = state["sk"], state.get("t")
    changed = []

    def warped(need):
        sk = _knot_profile(need, t0, v, lim.acceleration, width)
        if state["bump"] is not None:
            sk = sk + state["bump"]
        dsk = np.gradient(sk, t0) if len(t0) > 2 else np.zeros_like(sk)
        moved = (sk != state["sk"]) | (dsk != state["dsk"])  # knots whose state changed
        state.update(sk=sk, dsk=dsk, segs=np.flatnonzero(moved[:-1] | moved[1:]))
        changed.append(state["segs"])
        if np.any(sk != 1.0):
            t = np.concatenate([[0.0], np.cumsum(np.diff(t0) * (sk[:-1] + sk[1:]) / 2)])
        else:
            t = t0
        # the previous warp's coefficients are overwritten (only this function holds them); where they
        # are the last build's (`filled`), only the segments whose knots moved are built again
        buf = state.get("buf")
        if buf is not None and state.get("filled") is buf:
            segs = state["segs"]
            if segs.size:  # one pass over the moved segments' knots, packed (a segment of two knots not
                # adjacent in the clip joins two runs: built and dropped)
                kn = unique(np.concatenate([segs, segs + 1]))
                s_k = sk[kn]
                Qp = quintic(t[kn], q_k[kn], v[kn] / s_k[:, None],
                             a[kn] / s_k[:, None] ** 2 - v[kn] * (dsk[kn] / s_k**3)[:, None])
                adj = np.diff(kn) == 1
                buf[kn[:-1][adj]] = Qp.c[adj]
            Q = Quintic(t=t, c=buf)
        else:
            Q = quintic(t, q_k, v / sk[:, None], a / sk[:, None] ** 2 - v * (dsk / sk**3)[:, None], buf)
        state["buf"] = state["filled"] = Q.c
        return Q

    warp_now = np.any(need > 1.0) or not fresh
    if fresh:
        # the unwarped reference is built only when it is needed (returned, or for its ratios or forces)
        Q = Q0 if Q0 is not None or (warp_now and r0 is not None and (dyn is None or tau0 is not None)) \
            else quintic(t0, q_k, v, a, buf)
        r_kin = np.array(r0, dtype=float) if r0 is not None else _segment_ratio(Q, lim)
        r_tau = None
        if dyn is not None:  # of the unwarped reference
            r_tau = np.array(tau0, dtype=float) if tau0 is not None else _torque_sigma(Q, dyn)[0]
    else:
        Q, r_kin, r_tau = None, state["r_kin"], state["r_tau"]

    def rewarp(need):
        Q = warped(need)
        segs = state["segs"]  # a segment's factors relative to its own (warped) timing; unmoved ones keep theirs
        r_kin[segs] = _segment_ratio(Q, lim, segs=segs)
        if dyn is not None:
            r_tau[segs] = _torque_sigma(Q, dyn, segs=segs)[0][segs]
        return Q

    if warp_now:
        Q = None  # the previous reference goes before the next is built
        Q = rewarp(need)
    for _ in range(8):
        r = r_kin if dyn is None else np.maximum(r_kin, r_tau)
        if np.all(r <= 1.0):
            break
        grown = need * r * 1.01  # each segment's need, from its own ratio; for forces at most STRETCH_MAX
        if dyn is not None:  # (gravity near a limit: the rest of the force shrinks slower than predicted)
            grown = np.where(r_tau > r_kin, np.minimum(grown, np.maximum(need, STRETCH_MAX)), grown)
        need = np.where(r > 1.0, grown, need)
        Q = None  # the previous reference goes before the next is built
        Q = rewarp(need)
    if round_dt is not None and t_prev is not None:
        bump = _round_bumps(t0, sk_prev, state["sk"], t_prev, Q.t, round_dt, 4 * width)
        if bump is not None:
            state["bump"] = bump if state["bump"] is None else state["bump"] + bump
            Q = None
            Q = rewarp(need)
    state.update(r_kin=r_kin, r_tau=r_tau, t=Q.t, buf=None)
    segs = unique(np.concatenate(changed)) if changed else np.zeros(0, dtype=np.int64)
    return Q.t, Q, need, r_kin, segs


def _runs(idx: np.ndarray) -> list[tuple[int, int]]:
    """Runs of consecutive integers in sorted `idx`: [(first, last)]."""
    if idx.size == 0:
        return []
    cut = np.flatnonzero(np.diff(idx) > 1)
    return list(zip(idx[np.concatenate([[0], cut + 1])].tolist(), idx[np.concatenate([cut, [len(idx) - 1]])].tolist(),
                    strict=True))


def _round_bumps(t0: np.ndarray, sk_old: np.ndarray, sk_new: np.ndarray, t_old: np.ndarray, t_new: np.ndarray,
                 dt: float, min_width: int) -> np.ndarray | None:
    """A bump of slow-down (K+1,) that rounds the time each stretch of changed intervals adds up to
    whole samples of `dt`: the intervals whose knot factors changed from `sk_old` to `sk_new`, in
    stretches (at least `min_width` intervals, merged where they meet), each get a Hann-shaped
    addition to the factor (zero at the stretch's end knots) adding the missing m dt - added time
    (< dt). None where nothing changed. The last stretch, if it reaches the clip's end, is not
    rounded (nothing follows it)."""
    K = len(t0) - 1
    ch = (sk_old[:-1] != sk_new[:-1]) | (sk_old[1:] != sk_new[1:])
    if not ch.any():
        return None
    idx = np.flatnonzero(ch)
    starts = np.concatenate([[idx[0]], idx[1:][np.diff(idx) > min_width]])
    ends = np.concatenate([idx[:-1][np.diff(idx) > min_width], [idx[-1]]]) + 1  # interval ranges [s, e)
    spans = []
    for s0, e0 in zip(starts.tolist(), ends.tolist(), strict=True):
        pad = max(0, (min_width - (e0 - s0) + 1) // 2)
        s0, e0 = max(0, s0 - pad), min(K, e0 + pad)
        if spans and s0 <= spans[-1][1]:
            spans[-1][1] = max(spans[-1][1], e0)
        else:
            spans.append([s0, e0])
    bump = np.zeros(K + 1)
    h0 = np.diff(t0)
    for s0, e0 in spans:
        if e0 >= K:  # nothing after it
            continue
        added = (t_new[e0] - t_new[s0]) - (t_old[e0] - t_old[s0])
        m = np.ceil(added / dt - 1e-9)
        extra = m * dt - added
        if extra <= 1e-15 * max(1.0, t_new[-1]):
            continue
        w = np.hanning(e0 - s0 + 1)  # zero at both end knots
        unit = float(np.sum(h0[s0:e0] * (w[:-1] + w[1:]) / 2))
        if unit > 0:
            bump[s0:e0 + 1] += extra / unit * w
    return bump if bump.any() else None


def _scale_planned(seg_scale: np.ndarray, k: np.ndarray, S: Samples, hot: np.ndarray, dyn: Dynamics
                   ) -> np.ndarray:
    """Lower the acceleration scale x of the Ruckig-planned segments `k` holding the hot samples
    `hot` (and of the segment before each, whose chase they continue) so that, with the force
    beyond gravity scaling with the accelerations, the samples' forces would come to TORQUE_SHARE
    of the effort limits: x = (T - g) / (tau - g) per joint over its limit, T = TORQUE_SHARE x the
    limit on tau's side (the smallest over the joints and samples of a segment, at most a halving
    per round, never below SCALE_MIN; the verification re-checks)."""
    q, qd, qdd = S.at(hot)
    tau = dyn.inverse(q, qd, qdd)
    z = np.zeros_like(q)
    g = dyn.inverse(q, z, z)
    L = np.where(tau >= 0, dyn.limits.upper, dyn.limits.lower)
    T = TORQUE_SHARE * L
    with np.errstate(divide="ignore", invalid="ignore"):
        x2 = np.where(np.abs(tau) > np.abs(T), (T - g) / (tau - g), 1.0)
    x2 = np.where(np.isfinite(x2), x2, 1.0)
    x = np.clip(x2, 0.5, 1.0).min(axis=1) * 0.98
    out = seg_scale.copy()
    for kk in (k, np.maximum(k - 1, 0)):
        f = np.ones(len(out))
        np.minimum.at(f, kk, x)
        out = out * f
    return np.maximum(out, SCALE_MIN)


STRETCH_ROUNDS = 4  # uniform slow-downs tried after the bounded search (the first is exact at the old samples)
STRETCH_MAX = 10.0  # a larger uniform slow-down is not applied (reported: forces near gravity's own limit)


def _hot_bounds(g: np.ndarray, U: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(upper, lower) force bounds (M, n) N m a slow-down aims for: HOT_SHARE of the limits, or halfway
    from gravity g to the limit where gravity is already beyond that share (inf limits: no bound)."""
    with np.errstate(invalid="ignore"):
        return np.maximum(HOT_SHARE * U, (g + U) / 2), np.minimum(HOT_SHARE * L, (g + L) / 2)


def _force_need(S: Samples, dyn: Dynamics) -> tuple[float, int, int]:
    """Over the samples (in blocks): the largest x in (0, 1] such that slowing the whole trajectory
    down by 1 / x (velocities times x, accelerations times x^2) brings every sample's forces within
    HOT_SHARE of the effort limits (halfway from gravity to the limit where gravity is already beyond
    that share): exact per sample, `first_root` of g + b x + c x^2 (`Dynamics.split`); samples whose
    gravity alone exceeds a limit are left out (no timing helps there). Also the number of samples
    with a force over its limit, and of those the ones whose gravity exceeds it."""
    U, L = dyn.limits.upper, dyn.limits.lower
    x_min, n_over, n_grav = 1.0, 0, 0
    for _, _, (q, qd, qdd) in S.blocks():
        g, b, c = dyn.split(q, qd, qdd)
        tau = g + b + c
        over, grav = (tau > U) | (tau < L), (g > U) | (g < L)
        n_over += int(over.any(axis=1).sum())
        n_grav += int((over & grav).any(axis=1).sum())
        x = np.where(grav, 1.0, first_root(g, b, c, *_hot_bounds(g, U, L)))
        x_min = min(x_min, float(x.min()))
    return x_min, n_over, n_grav


def _stretch(S: Samples, planned: np.ndarray, tratio: np.ndarray, cfg: tuple, dyn: Dynamics, lim: JointLimits,
             rate: float, rest_ends: bool):
    """The guarantee after the bounded search: the whole trajectory slowed down uniformly by the
    factor s that `_force_need` computes (t' = s t: velocities / s, accelerations / s^2, jerks / s^3,
    positions unchanged, so every kinematic limit still holds, with room). It is re-planned as the
    same problem at that scale (reference q(t / s), Ruckig's limits v / s, a / s^2, j / s^3: time-
    optimal plans scale with it) and verified sample by sample; the new samples lie between the old
    ones, so while one is still over, s grows by that sample's exact need (at most STRETCH_ROUNDS).
    Where gravity alone exceeds a limit somewhere no timing can make the trajectory executable: it
    is left as it is (and counted), as it is when s would exceed STRETCH_MAX (gravity within a few
    per cent of a limit where the motion adds to it). Returns (samples, planned, torque ratios, s,
    samples over a limit, of those the ones whose gravity alone exceeds it)."""
    margin, force, jerk_share, acc_share, seg_scale, acc_seg, jerk_seg = cfg
    Q, dt = S.Q, S.dt
    s = 1.0
    x, n_over, n_grav = _force_need(S, dyn)
    for _ in range(STRETCH_ROUNDS):
        if x >= 1.0 or n_over == 0 or n_grav > 0 or s / x * 1.001 > STRETCH_MAX:
            break
        s_new = s / x * 1.001
        Qs = Quintic(t=Q.t * s_new, c=Q.c / (s_new ** np.arange(6.0))[None, :, None])
        ls = JointLimits(lim.lower, lim.upper, lim.velocity / s_new, lim.acceleration / s_new**2,
                         lim.jerk / s_new**3)
        ts = np.arange(int(np.floor(Qs.t[-1] * rate + 1e-9)) + 1) * dt
        Sn, pl, _ = _follow(Qs, ts, ls, rest_ends, margin, force, jerk_share, acc_share, seg_scale, acc_seg=acc_seg,
                            jerk_seg=jerk_seg)
        Qs = None
        bad, tr, _, pos_over = _violations(Sn, dt, lim, dyn)
        if bad.any() or float(pos_over.max()) > 1e-9:  # not expected (every limit has room): keep the last good
            break
        S, planned, tratio, s = Sn, pl, tr, s_new
        x, n_over, n_grav = _force_need(S, dyn)
    return S, planned, tratio, s, n_over, n_grav


def _fixable(S: Samples, hot: np.ndarray, dyn: Dynamics) -> tuple[np.ndarray, np.ndarray]:
    """The hot samples (and their force ratios) still hot when the joints whose gravity alone is
    beyond HOT_SHARE of a limit (or that would need more than STRETCH_MAX) are left out: slowing
    down lowers only the part of a force beyond gravity, so growing the time there would compound
    without end (issue 13: an effort limit below an arm's weight drove the warp to overflow)."""
    g, b, c = dyn.split(*S.at(hot))
    tau = g + b + c
    U, L = dyn.limits.upper, dyn.limits.lower
    bound = np.where(tau >= 0, U, -L)
    fix = np.abs(g) <= HOT_SHARE * np.where(g >= 0, U, -L)
    # and not so close to it that more than STRETCH_MAX would be needed
    fix &= first_root(g, b, c, *_hot_bounds(g, U, L)) >= 1.0 / STRETCH_MAX
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(fix & np.isfinite(bound), np.abs(tau) / np.maximum(bound, 1e-12), 0.0).max(axis=1)
    keep = r > HOT_SHARE
    return hot[keep], r[keep]


def _violations(S: Samples, dt, lim: JointLimits, dyn: Dynamics | None, lo: int = 0, hi: int | None = None,
                keep: dict | None = None):
    """Over the samples lo..hi-1 (default: all), in chunks: which break a velocity, acceleration or
    jerk limit (finite differences; a sample's index is the first of its stencil), per-sample torque
    ratios (None without dynamics), each joint's largest |jerk| (rad/s^3) and largest excursion past
    a position limit (rad, <= 0 inside); the arrays are (hi - lo,). `keep` (a dict, over all samples
    only): filled with what the output's users would compute again, "peaks" (`peak_ratios` of the
    samples) and, with dynamics, "tau" ((L, n) float32, the joint forces as the file stores them)."""
    L, n = len(S), S.n
    lo, hi = max(0, lo), L if hi is None else min(L, hi)
    tol = 1.0 + 1e-9
    bad = np.zeros(max(hi - lo, 0), dtype=bool)
    ratio = np.zeros(len(bad)) if dyn is not None else None
    jerk, over = np.zeros(n), np.full(n, -np.inf)
    keep = keep if keep is not None and lo == 0 and hi == L else None
    if keep is not None:
        keep["peaks"] = [0.0, 0.0, 0.0]
        if dyn is not None:
            keep["tau"] = np.empty((L, n), dtype=np.float32)
    for a in range(lo, hi, CHUNK):
        b = min(hi, a + CHUNK)
        q, qd, qdd = S.rows(a, b + 3)
        v, acc, j = fd_derivatives(q, dt)
        for i, (x, lk) in enumerate(((v, lim.velocity), (acc, lim.acceleration), (j, lim.jerk))):
            m = min(len(x), b - a)
            ax = np.abs(x[:m])
            bad[a - lo:a - lo + m] |= np.any(ax > lk * tol, axis=1)
            if keep is not None and m:  # (as `peak_ratios` computes them)
                keep["peaks"][i] = max(keep["peaks"][i], float((ax / lk).max()))
        m = min(len(j), b - a)
        if m:
            jerk = np.maximum(jerk, np.abs(j[:m]).max(axis=0))
        q, qd, qdd = q[:b - a], qd[:b - a], qdd[:b - a]
        over = np.maximum(over, np.maximum(lim.lower - q, q - lim.upper).max(axis=0))
        if dyn is not None:
            tau = dyn.inverse(q, qd, qdd)
            if keep is not None:
                keep["tau"][a:b] = tau
            lk = np.where(tau >= 0, dyn.limits.upper, -dyn.limits.lower)
            ratio[a - lo:b - lo] = np.where(np.isfinite(lk), np.abs(tau) / np.maximum(lk, 1e-12), 0.0).max(axis=1)
    return bad, ratio, jerk, over


def smooth(t_ik: np.ndarray, q_ik: np.ndarray, lim: JointLimits, rate: float, policy: str = "time-scale",
           rest_ends: bool = False, window: float = 0.1, dynamics: Dynamics | None = None) -> Smoothed:
    """Resample the IK solution (N frames) at `rate` Hz within the joint limits; with `dynamics`,
    `time-scale` also keeps the joint forces within their effort limits. The output is verified
    (finite differences of the samples, inverse dynamics of each sample): segments with a breach are
    re-planned by Ruckig (velocity, acceleration, jerk) or slowed further (forces), a few rounds; a
    position, velocity, acceleration or jerk limit still broken then is an error."""
    if policy not in POLICIES:
        raise MotioncError(f"unknown policy '{policy}' (one of {', '.join(POLICIES)})", "--limits")
    if not (np.isfinite(rate) and rate > 0):
        raise MotioncError(f"control rate must be positive, got {rate}", "--rate")
    if len(t_ik) < 2:
        raise MotioncError("smoothing needs at least 2 frames")
    dt = 1.0 / rate
    q_k = np.clip(q_ik, lim.lower, lim.upper)
    t = t_ik - t_ik[0]
    h_ik = median(np.diff(t))
    q_k, v, a = spline_knots(t, q_k, window, rest_ends)
    q_k, v, a = clip_knots(q_k, v, a, lim)
    Q = quintic(t, q_k, v, a)
    duration0 = t[-1]
    K = len(t) - 1
    sigma_tau = np.ones(K)
    static = 0
    scale = policy == "time-scale"
    tdyn = dynamics if scale and dynamics is not None and dynamics.limits.limited.any() else None
    if tdyn is not None:
        sigma_tau, static = _torque_sigma(Q, dynamics)
    tau0 = sigma_tau.copy()  # the unwarped reference's force factors (the same every round)
    ratio0 = _segment_ratio(Q, lim)  # its kinematic ratios (ditto; the reference itself is rebuilt,
    # in C, rather than held next to the warped one: the first warp refills its coefficients' array)
    args = (t_ik, q_k, v, a, sigma_tau, lim, window, h_ik, tdyn, tau0, ratio0, Q.c if scale else None, Q, t, scale,
            dynamics, rate, rest_ends)
    from motionc import smooth_local as rounds

    res = rounds.local_rounds(*args) if LOCAL_ROUNDS else None
    if res is None:  # the whole clip's check disagreed with the windows' (not expected): every round over all of it
        if scale:
            Q = None  # (its coefficients' array was the first warp's)
        args = (*args[:11], None, Q if Q is not None else quintic(t, q_k, v, a), *args[13:])
        res = rounds.full_rounds(*args)
    S, planned, t, tratio, bad, pos_over, repairs, best = (res[k] for k in ("S", "planned", "t", "tratio", "bad",
                                                                             "pos_over", "repairs", "best"))
    keep = res.get("keep")  # the returned samples' whole-clip verification (its peaks and forces), if kept
    stretch, n_over, n_grav = 1.0, 0, 0
    if best is not None and (bad.any() or tratio.max() > best[0] or (tdyn is not None and best[0] > 1.0)):
        # a later round made it worse (or forces are still over: the stretch starts from the best round)
        _, S, planned, t, tratio, cfg = best
        bad = np.zeros(len(S), dtype=bool)
        pos_over = np.zeros(1)  # the best round was inside the position limits (and so is its stretch)
        if tdyn is not None and best[0] > 1.0:  # the bounded search left a force over: a uniform slow-down
            S, planned, tratio, stretch, n_over, n_grav = _stretch(S, planned, tratio, cfg, dynamics, lim, rate,
                                                                   rest_ends)
            keep = None
            t = S.Q.t
    if tratio is not None and float(tratio.max()) > 1.0 and n_over == 0:  # e.g. track: counted here
        _, n_over, n_grav = _force_need(S, dynamics)
    over = float(pos_over.max())  # of the samples returned (their verification above)
    if over > 1e-9:
        raise MotioncError(f"smoothed trajectory leaves the joint position limits by {over:.3g} rad")
    if bad.any():
        worst = max(peak_ratios(S.q, dt, lim))
        raise MotioncError(f"smoothing could not keep the velocity, acceleration and jerk limits "
                           f"(peak {worst:.4f} of a limit)")
    time = np.arange(len(S)) * dt
    # deviation from the IK solution at the frames (in the output's time, for time-scale): linear
    # interpolation of the samples, from the two bracketing each frame only
    inside = t <= time[-1] + 1e-12  # frames after the last control sample (less than 1/rate) are not compared
    tk_all, qi_all = t[inside], q_ik[inside]
    dev = 0.0
    for c in range(0, len(tk_all), CHUNK):  # frames in chunks: the samples gathered are O(chunk)
        tk = tk_all[c:c + CHUNK]
        i = np.clip(np.searchsorted(time, tk, side="right") - 1, 0, max(len(time) - 2, 0))
        near = unique(np.concatenate([i, np.minimum(i + 1, len(time) - 1)]))
        qn = S.at(near)[0]
        qk = np.array([np.interp(tk, time[near], qn[:, j]) for j in range(qn.shape[1])]).T
        dev = max(dev, float(np.abs(qk - qi_all[c:c + CHUNK]).max()))
    peak_t = float(tratio.max()) if tratio is not None and dynamics.limits.limited.any() else float("nan")
    return Smoothed(time=time, samples=S, rate=rate, policy=policy, knot_time=t,
                    time_added=float(time[-1] - duration0), max_deviation=dev,
                    ruckig_fraction=float(planned.mean()) if len(planned) else 0.0,
                    dynamics=dynamics, peak_torque_ratio=peak_t, static_overload=static, repairs=repairs,
                    time_stretch=stretch, samples_force_over=n_over, samples_gravity_over=n_grav,
                    kept=keep or None)
