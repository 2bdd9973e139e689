/* Piecewise quintics of motionc.smooth, evaluated in C (numpy computes the same otherwise).
 * Segment k covers [t[k], t[k+1]] with coefficients c[k*6*n + p*n + j] in s = t - t[k]
 * (K segments, n joints, row-major). */
#include <math.h>

/* Position, velocity and acceleration (any output may be 0) at times ts[M]; a sample's segment is
 * the last k with t[k] <= ts (numpy's searchsorted(side="right") - 1), clipped to 0..K-1. Samples in
 * ascending order are found by a forward walk, others by bisection. Outputs are [M*n] row-major. */
void motionc_quintic_eval(long K, long n, const double* t, const double* c, long M, const double* ts,
                          double* p, double* v, double* a) {
  long k = 0, i, j;
  for (i = 0; i < M; ++i) {
    double x = ts[i], s;
    const double* ck;
    if (k > 0 && t[k] > x) { /* not ascending: bisect */
      long lo = 0, hi = K;   /* invariant: t[lo] <= x < t[hi] unless clipped */
      while (hi - lo > 1) { long mid = (lo + hi) / 2; if (t[mid] <= x) lo = mid; else hi = mid; }
      k = lo;
    }
    while (k + 1 < K && t[k + 1] <= x) ++k;
    s = x - t[k];
    ck = c + k * 6 * n;
    for (j = 0; j < n; ++j) {
      double c0 = ck[j], c1 = ck[n + j], c2 = ck[2 * n + j], c3 = ck[3 * n + j], c4 = ck[4 * n + j],
             c5 = ck[5 * n + j];
      if (p) p[i * n + j] = ((((c5 * s + c4) * s + c3) * s + c2) * s + c1) * s + c0;
      if (v) v[i * n + j] = (((5 * c5 * s + 4 * c4) * s + 3 * c3) * s + 2 * c2) * s + c1;
      if (a) a[i * n + j] = ((20 * c5 * s + 12 * c4) * s + 6 * c3) * s + 2 * c2;
    }
  }
}

/* Per segment, the factor by which its duration must grow for velocity, acceleration (and jerk when
 * use_jerk) to fit the limits vmax, amax, jmax [n]: max over S samples s = T u (u = 0..1) and joints of
 * |v|/vmax, (|a|/amax)^(1/2), (|j|/jmax)^(1/3). Segment k has duration T[k] and coefficients
 * c[k*6*n ..]. Output r[K]. */
void motionc_quintic_ratio(long K, long n, const double* T, const double* c, long S, const double* vmax,
                           const double* amax, const double* jmax, int use_jerk, double* r) {
  long k, i, j;
  for (k = 0; k < K; ++k) {
    const double* ck = c + k * 6 * n;
    double Tk = T[k], mv = 0.0, ma = 0.0, mj = 0.0;
    for (j = 0; j < n; ++j) {
      double c1 = ck[n + j], c2 = ck[2 * n + j], c3 = ck[3 * n + j], c4 = ck[4 * n + j], c5 = ck[5 * n + j];
      double xv = 0.0, xa = 0.0, xj = 0.0; /* largest |v|, |a|, |j| of joint j over the samples */
      for (i = 0; i < S; ++i) {
        double s = S > 1 ? Tk * (double)i / (double)(S - 1) : 0.0;
        double dv = fabs((((5 * c5 * s + 4 * c4) * s + 3 * c3) * s + 2 * c2) * s + c1);
        double da = fabs(((20 * c5 * s + 12 * c4) * s + 6 * c3) * s + 2 * c2);
        if (dv > xv) xv = dv;
        if (da > xa) xa = da;
        if (use_jerk) {
          double dj = fabs((60 * c5 * s + 24 * c4) * s + 6 * c3);
          if (dj > xj) xj = dj;
        }
      }
      xv /= vmax[j], xa /= amax[j];
      if (xv > mv) mv = xv;
      if (xa > ma) ma = xa;
      if (use_jerk) {
        xj /= jmax[j];
        if (xj > mj) mj = xj;
      }
    }
    ma = sqrt(ma);
    mj = cbrt(mj);
    r[k] = mv > ma ? (mv > mj ? mv : mj) : (ma > mj ? ma : mj);
  }
}

/* Quintic Hermite coefficients c[K*6*n] of the segments between knots t[K+1] with positions,
 * velocities and accelerations q, v, a [(K+1)*n] (row-major): motionc.smooth.quintic's formulas. */
void motionc_quintic_coeffs(long K, long n, const double* t, const double* q, const double* v, const double* a,
                            double* c) {
  long k, j;
  for (k = 0; k < K; ++k) {
    double T = t[k + 1] - t[k], T2 = T * T, T3 = T2 * T, T4 = T3 * T, T5 = T4 * T;
    const double *p0 = q + k * n, *p1 = p0 + n, *v0 = v + k * n, *v1 = v0 + n, *a0 = a + k * n, *a1 = a0 + n;
    double* ck = c + k * 6 * n;
    for (j = 0; j < n; ++j) {
      double d = p1[j] - p0[j];
      ck[j] = p0[j], ck[n + j] = v0[j], ck[2 * n + j] = a0[j] / 2;
      ck[3 * n + j] = (20 * d - (8 * v1[j] + 12 * v0[j]) * T - (3 * a0[j] - a1[j]) * T2) / (2 * T3);
      ck[4 * n + j] = (-30 * d + (14 * v1[j] + 16 * v0[j]) * T + (3 * a0[j] - 2 * a1[j]) * T2) / (2 * T4);
      ck[5 * n + j] = (12 * d - 6 * (v1[j] + v0[j]) * T - (a0[j] - a1[j]) * T2) / (2 * T5);
    }
  }
}
