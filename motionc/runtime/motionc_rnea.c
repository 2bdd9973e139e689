/* Recursive Newton-Euler inverse dynamics of a tree of 1-DoF joints (revolute or prismatic about a
 * unit axis), over many samples: Pinocchio's `rnea` (local frames, spatial vectors (linear, angular))
 * for the models motionc.robot.effort hands it (tests/test_effort.py checks it against pin.rnea).
 *
 * Body b (0..nb-1, parents before children) has parent[b] (-1: the fixed root), the joint placement
 * (R[b*9] row-major, p[b*3]) in the parent's frame, kind[b] (0 revolute, 1 prismatic), axis[b*3], its
 * inertia in the joint frame (mass[b], com c[b*3], rotational inertia about the com I[b*9]) and its
 * velocity index iv[b]. gravity[3]: the root's linear gravity (m/s^2). Per sample, q/qd/qdd are [nv]
 * and tau[nv] receives S^T f (armature and damping are added by the caller); grav[nv], unless NULL,
 * receives the gravity forces g(q) (= rnea(q, 0, 0)) from the same kinematics pass (the placements
 * are computed once for both). work: nb*42 doubles. */
#include <math.h>
#include <string.h>

static void cross(const double* a, const double* b, double* o) {
  o[0] = a[1] * b[2] - a[2] * b[1];
  o[1] = a[2] * b[0] - a[0] * b[2];
  o[2] = a[0] * b[1] - a[1] * b[0];
}

/* o = R^T x (R row-major) */
static void rt(const double* R, const double* x, double* o) {
  o[0] = R[0] * x[0] + R[3] * x[1] + R[6] * x[2];
  o[1] = R[1] * x[0] + R[4] * x[1] + R[7] * x[2];
  o[2] = R[2] * x[0] + R[5] * x[1] + R[8] * x[2];
}

/* o = R x */
static void rx(const double* R, const double* x, double* o) {
  o[0] = R[0] * x[0] + R[1] * x[1] + R[2] * x[2];
  o[1] = R[3] * x[0] + R[4] * x[1] + R[5] * x[2];
  o[2] = R[6] * x[0] + R[7] * x[1] + R[8] * x[2];
}

/* The motion of the parent (v, w in the parent's frame) in the child's frame: X = (R, p) maps child
 * coordinates to the parent's; X^-1 m = (R^T (v - p x w), R^T w). */
static void act_inv(const double* R, const double* p, const double* m, double* o) {
  double t[3], u[3];
  cross(p, m + 3, t);
  u[0] = m[0] - t[0], u[1] = m[1] - t[1], u[2] = m[2] - t[2];
  rt(R, u, o);
  rt(R, m + 3, o + 3);
}

void motionc_rnea(long M, long nb, long nv, const long* parent, const double* R0, const double* p0,
                  const long* kind, const double* axis, const double* mass, const double* com,
                  const double* inertia, const long* iv, const double* gravity, const double* Q,
                  const double* Qd, const double* Qdd, double* tau, double* grav, double* work) {
  long s, b, k;
  for (s = 0; s < M; ++s) {
    const double *q = Q + s * nv, *qd = Qd + s * nv, *qdd = Qdd + s * nv;
    double* out = tau + s * nv;
    double* gout = grav ? grav + s * nv : 0;
    for (b = 0; b < nb; ++b) {
      double* w = work + b * 30; /* R[9] p[3] v[6] a[6] ag[6] of body b; its forces are in fw, fg below */
      const double* ax = axis + b * 3;
      double* R = w;
      double* p = w + 9;
      double* v = w + 12;
      double* a = w + 18;
      double x = q[iv[b]], vj = qd[iv[b]], aj = qdd[iv[b]];
      /* joint placement times the joint's motion */
      if (kind[b] == 0) {
        double c = cos(x), sn = sin(x), C = 1 - c, J[9];
        J[0] = c + ax[0] * ax[0] * C, J[1] = ax[0] * ax[1] * C - ax[2] * sn, J[2] = ax[0] * ax[2] * C + ax[1] * sn;
        J[3] = ax[1] * ax[0] * C + ax[2] * sn, J[4] = c + ax[1] * ax[1] * C, J[5] = ax[1] * ax[2] * C - ax[0] * sn;
        J[6] = ax[2] * ax[0] * C - ax[1] * sn, J[7] = ax[2] * ax[1] * C + ax[0] * sn, J[8] = c + ax[2] * ax[2] * C;
        for (k = 0; k < 3; ++k) { /* row k of R0 J */
          const double* r0 = R0 + b * 9 + k * 3;
          R[k * 3] = r0[0] * J[0] + r0[1] * J[3] + r0[2] * J[6];
          R[k * 3 + 1] = r0[0] * J[1] + r0[1] * J[4] + r0[2] * J[7];
          R[k * 3 + 2] = r0[0] * J[2] + r0[1] * J[5] + r0[2] * J[8];
        }
        memcpy(p, p0 + b * 3, 3 * sizeof(double));
      } else {
        double d[3] = {ax[0] * x, ax[1] * x, ax[2] * x}, e[3];
        memcpy(R, R0 + b * 9, 9 * sizeof(double));
        rx(R0 + b * 9, d, e);
        p[0] = p0[b * 3] + e[0], p[1] = p0[b * 3 + 1] + e[1], p[2] = p0[b * 3 + 2] + e[2];
      }
      {
        double pv[6], pa[6], pg[6], S[6] = {0, 0, 0, 0, 0, 0}, t[3];
        if (parent[b] < 0) {
          memset(pv, 0, sizeof pv);
          pa[0] = -gravity[0], pa[1] = -gravity[1], pa[2] = -gravity[2], pa[3] = pa[4] = pa[5] = 0;
          memcpy(pg, pa, sizeof pg);
        } else {
          memcpy(pv, work + parent[b] * 30 + 12, sizeof pv);
          memcpy(pa, work + parent[b] * 30 + 18, sizeof pa);
          memcpy(pg, work + parent[b] * 30 + 24, sizeof pg);
        }
        if (gout) act_inv(R, p, pg, w + 24); /* at rest: gravity's acceleration only */
        if (kind[b] == 0) S[3] = ax[0], S[4] = ax[1], S[5] = ax[2];
        else S[0] = ax[0], S[1] = ax[1], S[2] = ax[2];
        act_inv(R, p, pv, v);
        act_inv(R, p, pa, a);
        for (k = 0; k < 6; ++k) v[k] += S[k] * vj, a[k] += S[k] * aj;
        /* a += v x (S vj): (w x sv + v x sw, w x sw) */
        {
          double sv[3] = {S[0] * vj, S[1] * vj, S[2] * vj}, sw[3] = {S[3] * vj, S[4] * vj, S[5] * vj}, u[3];
          cross(v + 3, sv, t);
          cross(v, sw, u);
          a[0] += t[0] + u[0], a[1] += t[1] + u[1], a[2] += t[2] + u[2];
          cross(v + 3, sw, t);
          a[3] += t[0], a[4] += t[1], a[5] += t[2];
        }
      }
    }
    /* forces, leaves to root: f = I a + v x* (I v), tau = S^T f, the parent gets X f */
    {
      double* fw = work + nb * 30; /* nb*6 doubles after the bodies, then nb*6 for gravity's */
      double* fg = fw + nb * 6;
      memset(fw, 0, nb * 12 * sizeof(double));
      for (b = 0; b < nb; ++b) {
        const double *w = work + b * 30, *v = w + 12, *a = w + 18, *c = com + b * 3, *I = inertia + b * 9;
        double m = mass[b], h[6], g[6], t[3], u[3];
        if (gout) { /* I ag: no velocity product at rest */
          const double* ag = w + 24;
          double* e = fg + b * 6;
          cross(c, ag + 3, t);
          e[0] = m * (ag[0] - t[0]), e[1] = m * (ag[1] - t[1]), e[2] = m * (ag[2] - t[2]);
          rx(I, ag + 3, e + 3);
          cross(c, e, t);
          e[3] += t[0], e[4] += t[1], e[5] += t[2];
        }
        /* I m: lin = m (v - c x w), ang = Ic w + c x lin */
        cross(c, a + 3, t);
        g[0] = m * (a[0] - t[0]), g[1] = m * (a[1] - t[1]), g[2] = m * (a[2] - t[2]);
        rx(I, a + 3, g + 3);
        cross(c, g, t);
        g[3] += t[0], g[4] += t[1], g[5] += t[2];
        cross(c, v + 3, t);
        h[0] = m * (v[0] - t[0]), h[1] = m * (v[1] - t[1]), h[2] = m * (v[2] - t[2]);
        rx(I, v + 3, h + 3);
        cross(c, h, t);
        h[3] += t[0], h[4] += t[1], h[5] += t[2];
        /* v x* h = (w x hl, w x ha + v x hl) */
        cross(v + 3, h, t);
        fw[b * 6] += g[0] + t[0], fw[b * 6 + 1] += g[1] + t[1], fw[b * 6 + 2] += g[2] + t[2];
        cross(v + 3, h + 3, t);
        cross(v, h, u);
        fw[b * 6 + 3] += g[3] + t[0] + u[0], fw[b * 6 + 4] += g[4] + t[1] + u[1], fw[b * 6 + 5] += g[5] + t[2] + u[2];
      }
      for (b = nb - 1; b >= 0; --b) {
        const double *w = work + b * 30, *R = w, *p = w + 9, *ax = axis + b * 3;
        int pass;
        for (pass = 0; pass < (gout ? 2 : 1); ++pass) {
          double *F = pass ? fg : fw, *o = pass ? gout : out;
          const double* f = F + b * 6;
          o[iv[b]] = kind[b] == 0 ? ax[0] * f[3] + ax[1] * f[4] + ax[2] * f[5]
                                  : ax[0] * f[0] + ax[1] * f[1] + ax[2] * f[2];
          if (parent[b] >= 0) {
            double* fp = F + parent[b] * 6;
            double l[3], n[3], t[3];
            rx(R, f, l);
            rx(R, f + 3, n);
            cross(p, l, t);
            fp[0] += l[0], fp[1] += l[1], fp[2] += l[2];
            fp[3] += n[0] + t[0], fp[4] += n[1] + t[1], fp[5] += n[2] + t[2];
          }
        }
      }
    }
  }
}
