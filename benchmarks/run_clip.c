/* Runs one clip through a compiled motionc library once: for instruction counts under callgrind
   (benchmarks/run.py, collision cost). Input file: int32 N, int32 nq, float64 dt, q0[nq], targets[N*30]. */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

typedef int (*run_t)(int, double, double, const double*, const double*, double*, int*, double*);

int main(int argc, char** argv) {
  if (argc != 3) { fprintf(stderr, "usage: run_clip LIBRARY CLIP.bin\n"); return 2; }
  void* h = dlopen(argv[1], RTLD_NOW);
  if (!h) { fprintf(stderr, "%s\n", dlerror()); return 1; }
  run_t run = (run_t) dlsym(h, "motionc_run_clip");
  FILE* f = fopen(argv[2], "rb");
  int N, n;
  double dt;
  if (!f || fread(&N, 4, 1, f) != 1 || fread(&n, 4, 1, f) != 1 || fread(&dt, 8, 1, f) != 1) return 1;
  double *q0 = malloc(8 * n), *T = malloc(8 * 30 * (size_t) N), *Q = malloc(8 * (size_t) n * N), *sl = malloc(8 * N);
  int* st = malloc(4 * N);
  if (fread(q0, 8, n, f) != (size_t) n || fread(T, 8, 30 * (size_t) N, f) != 30 * (size_t) N) return 1;
  fclose(f);
  int failed = run(N, dt, 1.0, q0, T, Q, st, sl);
  printf("%d frames, %d failed\n", N, failed);
  return 0;
}
