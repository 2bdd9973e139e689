/* Forward kinematics of a BVH skeleton over all frames (used by motionc.sources.bvh when a C compiler is
 * available; numpy computes the same otherwise). Row-major arrays:
 *   parents[J] (-1 for the root), offsets[J*3] (already scaled to metres), need[J] (0/1),
 *   absolute[J] (1: position channels replace the OFFSET), chan_start[J+1], chan_type[C] (0 position,
 *   1 rotation), chan_axis[C] (0 X, 1 Y, 2 Z), motion[F*C] (file units, degrees), scale (m per unit).
 * Outputs R[J*F*9] (world rotations, row-major 3x3) and p[J*F*3] (world positions, m); joints with
 * need[j] == 0 are left untouched. Rotation channels compose in the order listed. */
#include <math.h>

static void rot(int axis, double deg, double M[9]) {
  double a = deg * (M_PI / 180.0), c = cos(a), s = sin(a);
  int i = (axis + 1) % 3, j = (axis + 2) % 3, k;
  for (k = 0; k < 9; ++k) M[k] = 0.0;
  M[axis * 3 + axis] = 1.0;
  M[i * 3 + i] = c;
  M[j * 3 + j] = c;
  M[i * 3 + j] = -s;
  M[j * 3 + i] = s;
}

static void mul(const double A[9], const double B[9], double C[9]) {
  int r, c;
  for (r = 0; r < 3; ++r)
    for (c = 0; c < 3; ++c) C[r * 3 + c] = A[r * 3] * B[c] + A[r * 3 + 1] * B[3 + c] + A[r * 3 + 2] * B[6 + c];
}

void motionc_bvh_fk(int J, int F, int C, const int* parents, const double* offsets, const int* need,
                    const int* absolute, const int* chan_start, const int* chan_type, const int* chan_axis,
                    const double* motion, double scale, double* R, double* p) {
  int j, f, k;
  for (j = 0; j < J; ++j) {
    if (!need[j]) continue;
    for (f = 0; f < F; ++f) {
      const double* row = motion + (long)f * C;
      double L[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, T[9], Rk[9];
      double t[3] = {offsets[j * 3], offsets[j * 3 + 1], offsets[j * 3 + 2]};
      double* Rj = R + ((long)j * F + f) * 9;
      double* pj = p + ((long)j * F + f) * 3;
      int has_pos = 0;
      double pos[3] = {0, 0, 0};
      for (k = chan_start[j]; k < chan_start[j + 1]; ++k) {
        if (chan_type[k] == 0) {
          pos[chan_axis[k]] = row[k] * scale;
          has_pos = 1;
        } else {
          int m;
          rot(chan_axis[k], row[k], Rk);
          mul(L, Rk, T);
          for (m = 0; m < 9; ++m) L[m] = T[m];
        }
      }
      if (has_pos) {
        if (absolute[j]) { t[0] = pos[0]; t[1] = pos[1]; t[2] = pos[2]; }
        else { t[0] += pos[0]; t[1] += pos[1]; t[2] += pos[2]; }
      }
      if (parents[j] < 0) {
        for (k = 0; k < 9; ++k) Rj[k] = L[k];
        for (k = 0; k < 3; ++k) pj[k] = t[k];
      } else {
        const double* Rp = R + ((long)parents[j] * F + f) * 9;
        const double* pp = p + ((long)parents[j] * F + f) * 3;
        mul(Rp, L, Rj);
        for (k = 0; k < 3; ++k) pj[k] = pp[k] + Rp[k * 3] * t[0] + Rp[k * 3 + 1] * t[1] + Rp[k * 3 + 2] * t[2];
      }
    }
  }
}
