/* motionc bundle example: run the generated HQP step over a clip's targets.
 *
 *   motionc_example targets.csv q0.csv DT out.csv [REPEATS]
 *
 * targets.csv: a header line, then one row of 30 comma-separated values per frame (see
 * motionc_clip.h); q0.csv: a header line, then one row of nq joint positions (rad); DT: the frame
 * time (s). Writes out.csv: a header line, then one row of nq joint positions per frame, and prints
 * the time per frame (median over REPEATS runs of the whole clip, default 5) to stderr.
 * Exit codes: 0 all frames solved, 1 some frames held their configuration (a failed step), 2 bad
 * input (it prints why: the file, or the argument and the API's error, motionc_strerror).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "motionc_clip.h"

static int read_rows(const char* path, int cols, double** out) {
  FILE* f = fopen(path, "r");
  char line[65536];
  int n = 0, cap = 1024;
  if (!f) return -1;
  *out = (double*)malloc(sizeof(double) * (size_t)cap * (size_t)cols);
  if (!*out) { fclose(f); return -1; }
  if (!fgets(line, sizeof line, f)) { fclose(f); return -1; } /* header */
  while (fgets(line, sizeof line, f)) {
    char* p = line;
    int c;
    if (line[0] == '\n' || line[0] == '\0') continue;
    if (n == cap) {
      double* bigger;
      if (cap > (1 << 24)) { fclose(f); return -1; } /* more than 33 million rows: refuse */
      cap *= 2;
      bigger = (double*)realloc(*out, sizeof(double) * (size_t)cap * (size_t)cols);
      if (!bigger) { fclose(f); return -1; }
      *out = bigger;
    }
    for (c = 0; c < cols; ++c) {
      char* end;
      (*out)[(size_t)n * cols + c] = strtod(p, &end);
      if (end == p) { fclose(f); return -1; }
      p = end;
      while (*p == ',' || *p == ' ') ++p;
    }
    ++n;
  }
  fclose(f);
  return n;
}

static int cmp(const void* a, const void* b) {
  double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
}

int main(int argc, char** argv) {
  int nq = motionc_nq(), n, r, k, j, repeats = 5, failed = 0;
  double *targets, *q0, *q, dt, times[101];
  char* end;
  FILE* f;
  if (argc < 5) {
    fprintf(stderr, "usage: %s targets.csv q0.csv DT out.csv [REPEATS]\n", argv[0]);
    return 2;
  }
  n = read_rows(argv[1], MOTIONC_TARGET_SIZE, &targets);
  if (n < 1) { fprintf(stderr, "%s: cannot read targets\n", argv[1]); return 2; }
  if (read_rows(argv[2], nq, &q0) != 1) { fprintf(stderr, "%s: need one row of %d values\n", argv[2], nq); return 2; }
  dt = strtod(argv[3], &end);
  if (end == argv[3] || *end != '\0' || !isfinite(dt) || dt <= 0.0) {
    fprintf(stderr, "DT '%s': the frame time must be a finite number of seconds > 0\n", argv[3]);
    return 2;
  }
  if (argc > 5) repeats = atoi(argv[5]);
  if (repeats < 1) repeats = 1;
  if (repeats > 101) repeats = 101;
  q = (double*)malloc(sizeof(double) * (size_t)n * (size_t)nq);
  if (!q) { fprintf(stderr, "out of memory for %d frames\n", n); return 2; }
  for (r = 0; r < repeats; ++r) {
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    failed = motionc_run_clip(n, dt, 1.0, q0, targets, q, NULL, NULL);
    clock_gettime(CLOCK_MONOTONIC, &b);
    if (failed < 0) {
      fprintf(stderr, "motionc_run_clip: %s (error %d)\n", motionc_strerror(failed), failed);
      return 2;
    }
    times[r] = ((double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec)) / n;
  }
  qsort(times, (size_t)repeats, sizeof(double), cmp);
  f = fopen(argv[4], "w");
  if (!f) { fprintf(stderr, "%s: cannot write\n", argv[4]); return 2; }
  for (j = 0; j < nq; ++j) fprintf(f, "%sq%d", j ? "," : "", j);
  fprintf(f, "\n");
  for (k = 0; k < n; ++k) {
    for (j = 0; j < nq; ++j) fprintf(f, "%s%.17g", j ? "," : "", q[(size_t)k * nq + j]);
    fprintf(f, "\n");
  }
  fclose(f);
  fprintf(stderr, "frames %d  failed steps %d  time per frame %.3f us (median of %d runs)\n", n, failed,
          times[repeats / 2] * 1e6, repeats);
  free(targets);
  free(q0);
  free(q);
  return failed ? 1 : 0;
}
