/* motionc runtime: see motionc_clip.h. Links with the generated motionc_step.c. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "motionc_clip.h"
#include "motionc_step.h"

struct motionc_workspace {
  double slack;
  const casadi_real** arg;
  casadi_real** res;
  casadi_int* iw;
  casadi_real* w;
  int mem;
};

const char* motionc_strerror(int code) {
  switch (code) {
    case MOTIONC_OK: return "success";
    case MOTIONC_ENOMEM: return "out of memory";
    case MOTIONC_EINVAL: return "invalid argument (a NULL pointer, dt or vscale not finite or <= 0, n_frames < 0, "
                                "or a non-finite joint position)";
    default: return code > 0 ? "a QP solver could not be set up" : "unknown error";
  }
}

static int all_finite(const double* x, int n) {
  int i;
  for (i = 0; i < n; ++i)
    if (!isfinite(x[i])) return 0;
  return 1;
}

static int bad_scalars(double dt, double vscale) {
  return !(isfinite(dt) && dt > 0.0 && isfinite(vscale) && vscale > 0.0);
}

int motionc_nq(void) {
  const casadi_int* sp = motionc_step_sparsity_in(0);
  return (int)sp[0];
}

motionc_workspace* motionc_alloc(void) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  motionc_workspace* ws;
  if (motionc_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return NULL;
  ws = (motionc_workspace*)calloc(1, sizeof(motionc_workspace));
  if (!ws) return NULL;
  ws->arg = (const casadi_real**)calloc((size_t)sz_arg + 1, sizeof(casadi_real*));
  ws->res = (casadi_real**)calloc((size_t)sz_res + 1, sizeof(casadi_real*));
  ws->iw = (casadi_int*)calloc((size_t)sz_iw + 1, sizeof(casadi_int));
  ws->w = (casadi_real*)calloc((size_t)sz_w + 1, sizeof(casadi_real));
  if (!ws->arg || !ws->res || !ws->iw || !ws->w) {
    motionc_free(ws);
    return NULL;
  }
  motionc_step_incref();
  ws->mem = motionc_step_checkout();
  return ws;
}

void motionc_free(motionc_workspace* ws) {
  if (!ws) return;
  if (ws->arg && ws->res && ws->iw && ws->w) {
    motionc_step_release(ws->mem);
    motionc_step_decref();
  }
  free(ws->arg);
  free(ws->res);
  free(ws->iw);
  free(ws->w);
  free(ws);
}

int motionc_solve_frame(motionc_workspace* ws, const double* q, const double* target, double dt,
                        double vscale, double* q_next) {
  if (!ws || !q || !target || !q_next || bad_scalars(dt, vscale)) return MOTIONC_EINVAL;
  if (!all_finite(q, motionc_nq()) || !all_finite(target, MOTIONC_TARGET_SIZE)) return MOTIONC_EINVAL;
  ws->arg[0] = q;
  ws->arg[1] = target;
  ws->arg[2] = &dt;
  ws->arg[3] = &vscale;
  ws->res[0] = q_next;
  ws->res[1] = &ws->slack;
  ws->slack = 0.0;
  return motionc_step(ws->arg, ws->res, ws->iw, ws->w, ws->mem);
}

double motionc_last_slack(const motionc_workspace* ws) {
  return ws ? ws->slack : 0.0;
}

int motionc_run_clip(int n_frames, double dt, double vscale, const double* q0, const double* targets,
                     double* q_out, int* status, double* slack) {
  int k, failed = 0, nq = motionc_nq();
  const double* q = q0;
  motionc_workspace* ws;
  if (n_frames < 0 || bad_scalars(dt, vscale)) return MOTIONC_EINVAL;
  if (n_frames == 0) return 0;
  if (!q0 || !targets || !q_out || !all_finite(q0, nq)) return MOTIONC_EINVAL;
  ws = motionc_alloc();
  if (!ws) return MOTIONC_ENOMEM;
  for (k = 0; k < n_frames; ++k) {
    double* qn = q_out + (size_t)k * nq;
    const double* t = targets + (size_t)k * MOTIONC_TARGET_SIZE;
    int j, bad = 0;
    for (j = 0; j < MOTIONC_TARGET_SIZE && !bad; ++j) bad = !(t[j] - t[j] == 0.0); /* NaN or inf target */
    if (!bad) bad = motionc_solve_frame(ws, q, t, dt, vscale, qn) != 0;
    for (j = 0; j < nq && !bad; ++j) bad = !(qn[j] - qn[j] == 0.0); /* NaN or inf result */
    if (bad) {
      memcpy(qn, q, sizeof(double) * (size_t)nq); /* a failed step holds the configuration */
      ++failed;
    }
    if (status) status[k] = bad;
    if (slack) slack[k] = bad ? 0.0 : ws->slack;
    q = qn;
  }
  motionc_free(ws);
  return failed;
}

int motionc_fk_frames(int n_frames, const double* q, double* out) {
  /* Root-frame poses per frame in the target layout; fk_root's outputs are p_wl p_wr R_wl R_wr p_el p_er. */
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  const casadi_real* arg[16];
  casadi_real* res[16];
  casadi_int* iw;
  casadi_real* w;
  int k, i, mem, flag = 0, nq = motionc_nq();
  static const int offs[6] = {MOTIONC_LEFT_WRIST_POS, MOTIONC_RIGHT_WRIST_POS, MOTIONC_LEFT_WRIST_ROT,
                              MOTIONC_RIGHT_WRIST_ROT, MOTIONC_LEFT_ELBOW_POS, MOTIONC_RIGHT_ELBOW_POS};
  if (n_frames < 0) return MOTIONC_EINVAL;
  if (n_frames == 0) return 0;
  if (!q || !out) return MOTIONC_EINVAL;
  if (fk_root_work(&sz_arg, &sz_res, &sz_iw, &sz_w) || sz_arg > 16 || sz_res > 16) return 1;
  iw = (casadi_int*)calloc((size_t)sz_iw + 1, sizeof(casadi_int));
  w = (casadi_real*)calloc((size_t)sz_w + 1, sizeof(casadi_real));
  if (!iw || !w) { free(iw); free(w); return MOTIONC_ENOMEM; }
  fk_root_incref();
  mem = fk_root_checkout();
  for (k = 0; k < n_frames; ++k) {
    arg[0] = q + (size_t)k * nq;
    for (i = 0; i < 6; ++i) res[i] = out + (size_t)k * MOTIONC_TARGET_SIZE + offs[i];
    if (fk_root(arg, res, iw, w, mem)) flag = 1;
  }
  fk_root_release(mem);
  fk_root_decref();
  free(iw);
  free(w);
  return flag;
}
