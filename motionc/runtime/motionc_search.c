/* motionc search helpers: what the offline passes (motionc.solver.global_ik) run many times per clip,
 * in one call each. Built into the compiler's cached library beside motionc_clip.c (not part of the
 * embeddable bundle). Units: rad, m; configurations nq values, targets MOTIONC_TARGET_SIZE values.
 *
 * motionc_run_batch: n_runs independent short runs of motionc_run_clip (one workspace for all).
 * motionc_sweep_batch: per start, static IK frame after frame (up to `iterations` steps per frame,
 *   stopped at the first step that moves no joint by more than tol), each frame warm-started from the
 *   previous frame's result; starts that meet are swept once.
 * motionc_clearance_frames: per configuration, the smallest margin d - d_safe (m) over the robot's
 *   collision pairs (the generated motionc_clearance, the same capsules the step's rows keep apart);
 *   only in a library built with collision pairs (-DMOTIONC_WITH_CLEARANCE). */
#include <stdlib.h>
#include <string.h>

#include "motionc_clip.h"
#include "motionc_step.h"
#ifdef MOTIONC_WITH_CLEARANCE
#include "motionc_clearance.h"
#endif

/* Run r (r < n_runs) goes from q0[r] through its own n_frames targets (targets[r], n_frames rows), as
 * motionc_run_clip does (a failed step holds the configuration); q_last[r] receives its last
 * configuration. Returns the number of failed steps over all runs; MOTIONC_EINVAL (nothing
 * written) for bad arguments or a non-finite q0; MOTIONC_ENOMEM. */
int motionc_run_batch(int n_runs, int n_frames, double dt, double vscale, const double* q0,
                      const double* targets, double* q_last) {
  int r, k, j, failed = 0, nq = motionc_nq();
  double *a, *b;
  motionc_workspace* ws;
  if (n_runs < 0 || n_frames < 1 || !(dt > 0.0) || !(vscale > 0.0) || dt - dt != 0.0 || vscale - vscale != 0.0)
    return MOTIONC_EINVAL;
  if (n_runs == 0) return 0;
  if (!q0 || !targets || !q_last) return MOTIONC_EINVAL;
  for (j = 0; j < n_runs * nq; ++j)
    if (!(q0[j] - q0[j] == 0.0)) return MOTIONC_EINVAL;
  ws = motionc_alloc();
  a = (double*)malloc(sizeof(double) * (size_t)nq);
  b = (double*)malloc(sizeof(double) * (size_t)nq);
  if (!ws || !a || !b) {
    motionc_free(ws);
    free(a);
    free(b);
    return MOTIONC_ENOMEM;
  }
  for (r = 0; r < n_runs; ++r) {
    memcpy(a, q0 + (size_t)r * nq, sizeof(double) * (size_t)nq);
    for (k = 0; k < n_frames; ++k) {
      const double* t = targets + ((size_t)r * n_frames + k) * MOTIONC_TARGET_SIZE;
      int bad = 0;
      for (j = 0; j < MOTIONC_TARGET_SIZE && !bad; ++j) bad = !(t[j] - t[j] == 0.0);
      if (!bad) bad = motionc_solve_frame(ws, a, t, dt, vscale, b) != 0;
      for (j = 0; j < nq && !bad; ++j) bad = !(b[j] - b[j] == 0.0);
      if (bad)
        ++failed; /* hold the configuration */
      else
        memcpy(a, b, sizeof(double) * (size_t)nq);
    }
    memcpy(q_last + (size_t)r * nq, a, sizeof(double) * (size_t)nq);
  }
  motionc_free(ws);
  free(a);
  free(b);
  return failed;
}

/* Steps from a (nq values, updated in place) towards `targets` (n rows), stopping after the first
 * step whose largest joint change is <= tol (tol < 0: never); b is scratch. A failed step holds the
 * configuration (and, the step being a function of the configuration and target alone, ends the run
 * when tol >= 0: it would fail again). Returns the steps taken; *failed counts the failed ones;
 * *converged is set when the run stopped on tol. */
static int steps_until(motionc_workspace* ws, int nq, double* a, double* b, const double* targets, int n,
                       double dt, double vscale, double tol, int* failed, int* converged) {
  int k, j;
  *converged = 0;
  for (k = 0; k < n; ++k) {
    const double* t = targets + (size_t)k * MOTIONC_TARGET_SIZE;
    double moved = 0.0;
    int bad = 0;
    for (j = 0; j < MOTIONC_TARGET_SIZE && !bad; ++j) bad = !(t[j] - t[j] == 0.0);
    if (!bad) bad = motionc_solve_frame(ws, a, t, dt, vscale, b) != 0;
    for (j = 0; j < nq && !bad; ++j) bad = !(b[j] - b[j] == 0.0);
    if (bad) {
      ++*failed; /* hold the configuration */
    } else {
      for (j = 0; j < nq; ++j) {
        double d = b[j] > a[j] ? b[j] - a[j] : a[j] - b[j];
        if (d > moved) moved = d;
      }
      memcpy(a, b, sizeof(double) * (size_t)nq);
    }
    if (tol >= 0.0 && moved <= tol) {
      *converged = 1;
      return k + 1;
    }
  }
  return n;
}

static int bad_args(int n_runs, int n_frames, double dt, double vscale, const double* q0, int nq) {
  int j;
  if (n_runs < 0 || n_frames < 1 || !(dt > 0.0) || !(vscale > 0.0) || dt - dt != 0.0 || vscale - vscale != 0.0)
    return 1;
  for (j = 0; q0 && j < n_runs * nq; ++j)
    if (!(q0[j] - q0[j] == 0.0)) return 1;
  return 0;
}

/* Sweeps: start r (r < n_runs) goes from q0[r] through the n_frames targets (shared by all starts),
 * up to `iterations` steps per frame, a frame's steps stopped at the first that moves no joint by more
 * than tol (rad; tol < 0: never) or fails (it would fail again); q_out[r, k]
 * (n_runs x n_frames x nq) receives its configuration after frame k, the start of frame k + 1. The
 * starts run in lockstep: before each frame, a run within `same` (rad, every joint; same < 0: never)
 * of an earlier run still iterated follows that one from there on (takes its configurations: the
 * same static IK from the same configuration on the same targets). *steps (if not NULL) receives the
 * steps taken. Returns the failed steps; MOTIONC_EINVAL (nothing written) for bad arguments;
 * MOTIONC_ENOMEM. */
int motionc_sweep_batch(int n_runs, int n_frames, int iterations, double dt, double vscale, const double* q0,
                        const double* targets, double tol, double same, double* q_out, long* steps) {
  int r, i, k, j, conv, failed = 0, nq = motionc_nq();
  long taken = 0;
  double *a, *b;
  int* follow;
  motionc_workspace* ws;
  if (bad_args(n_runs, n_frames, dt, vscale, q0, nq) || iterations < 1 || tol - tol != 0.0 || same - same != 0.0)
    return MOTIONC_EINVAL;
  if (n_runs == 0) return 0;
  if (!q0 || !targets || !q_out) return MOTIONC_EINVAL;
  ws = motionc_alloc();
  a = (double*)malloc(sizeof(double) * (size_t)n_runs * nq); /* each run's current configuration */
  b = (double*)malloc(sizeof(double) * (size_t)nq);
  follow = (int*)malloc(sizeof(int) * (size_t)n_runs);
  if (!ws || !a || !b || !follow) {
    motionc_free(ws);
    free(a);
    free(b);
    free(follow);
    return MOTIONC_ENOMEM;
  }
  memcpy(a, q0, sizeof(double) * (size_t)n_runs * nq);
  for (r = 0; r < n_runs; ++r) follow[r] = r;
  for (k = 0; k < n_frames; ++k) {
    const double* t = targets + (size_t)k * MOTIONC_TARGET_SIZE;
    int bad = 0;
    for (j = 0; j < MOTIONC_TARGET_SIZE && !bad; ++j) bad = !(t[j] - t[j] == 0.0);
    for (r = 0; r < n_runs && same >= 0.0; ++r) { /* meet an earlier run still iterated? */
      if (follow[r] != r) continue;
      for (i = 0; i < r; ++i) {
        double d = 0.0;
        if (follow[i] != i) continue;
        for (j = 0; j < nq && d <= same; ++j) {
          double x = a[(size_t)r * nq + j] - a[(size_t)i * nq + j];
          if (x < 0) x = -x;
          if (x > d) d = x;
        }
        if (d <= same) {
          follow[r] = i;
          break;
        }
      }
    }
    for (r = 0; r < n_runs; ++r) {
      double* ar = a + (size_t)r * nq;
      if (follow[r] != r) continue;
      if (bad) { /* every step of this frame would fail: hold */
        failed += iterations;
      } else {
        for (i = 0; i < iterations; ++i) { /* one step at a time against the same target row */
          ++taken;
          if (steps_until(ws, nq, ar, b, t, 1, dt, vscale, tol, &failed, &conv) && conv) break;
        }
      }
    }
    for (r = 0; r < n_runs; ++r) {
      int root = r;
      while (follow[root] != root) root = follow[root]; /* a run it followed may have met an earlier one */
      memcpy(q_out + ((size_t)r * n_frames + k) * nq, a + (size_t)root * nq, sizeof(double) * (size_t)nq);
    }
  }
  if (steps) *steps = taken;
  motionc_free(ws);
  free(a);
  free(b);
  free(follow);
  return failed;
}

#ifdef MOTIONC_WITH_CLEARANCE
/* out[k] = clearance of configuration q[k*nq ..] (m). Returns 0; MOTIONC_EINVAL (nothing written) if
 * n < 0 or a pointer is NULL while n > 0; MOTIONC_ENOMEM; 1 if an evaluation failed. */
int motionc_clearance_frames(int n, const double* q, double* out) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  const casadi_real* arg[8];
  casadi_real* res[8];
  casadi_int* iw;
  casadi_real* w;
  int k, mem, flag = 0, nq = motionc_nq();
  if (n < 0) return MOTIONC_EINVAL;
  if (n == 0) return 0;
  if (!q || !out) return MOTIONC_EINVAL;
  if (motionc_clearance_work(&sz_arg, &sz_res, &sz_iw, &sz_w) || sz_arg > 8 || sz_res > 8) return 1;
  iw = (casadi_int*)calloc((size_t)sz_iw + 1, sizeof(casadi_int));
  w = (casadi_real*)calloc((size_t)sz_w + 1, sizeof(casadi_real));
  if (!iw || !w) {
    free(iw);
    free(w);
    return MOTIONC_ENOMEM;
  }
  motionc_clearance_incref();
  mem = motionc_clearance_checkout();
  for (k = 0; k < n; ++k) {
    arg[0] = q + (size_t)k * nq;
    res[0] = out + k;
    if (motionc_clearance(arg, res, iw, w, mem)) flag = 1;
  }
  motionc_clearance_release(mem);
  motionc_clearance_decref();
  free(iw);
  free(w);
  return flag;
}
#endif
