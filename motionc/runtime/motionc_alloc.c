/* motionc allocation cache for the compiled library's QP solver (linked with
 * -Wl,--wrap=malloc,--wrap=free,--wrap=calloc,--wrap=realloc,--wrap=clock_gettime; motionc.solver.build).
 *
 * DAQP's setup allocates its workspace (about a dozen small arrays) and frees it again on every QP
 * solve, several QPs per HQP iteration: glibc's malloc and free were ~14 % of a collision-avoiding
 * step (perf, Ruina's static IK). Small blocks (up to MC_CLASSES x 16 bytes) freed here are kept on
 * per-size free lists and handed out again; larger ones go to the system allocator. DAQP's timers
 * (clock_gettime around setup and solve: another ~5 %) only fill its result's solve/setup times,
 * which nothing reads: the wrapped clock returns 0. Arithmetic is untouched, so results are bit for
 * bit those of the unwrapped library. The wrap applies to the objects of this one link (the
 * generated step, motionc's runtime, libdaqpstat.a), never to the host process. Thread-safe: the
 * lists are per thread (a block freed by another thread joins that thread's lists; a spin lock cost
 * most of the gain). */
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

void* __real_malloc(size_t n);
void __real_free(void* p);

#define MC_ALIGN 16
#define MC_CLASSES 64 /* blocks up to 64 x 16 = 1024 bytes are cached */

typedef struct mc_head {
  size_t cls;  /* size class (1..MC_CLASSES), 0 for a block of the system allocator */
  size_t size; /* bytes asked for */
} mc_head;     /* 16 bytes: the block after it stays 16-byte aligned */

static __thread void* mc_free[MC_CLASSES + 1];

void* __wrap_malloc(size_t n) {
  size_t c = n ? (n + MC_ALIGN - 1) / MC_ALIGN : 1;
  mc_head* h = NULL;
  if (c <= MC_CLASSES && mc_free[c]) {
    h = (mc_head*)mc_free[c];
    mc_free[c] = *(void**)(h + 1);
  }
  if (!h) {
    if (n > (size_t)-1 - sizeof(mc_head) - MC_ALIGN) return NULL;
    h = (mc_head*)__real_malloc(sizeof(mc_head) + (c <= MC_CLASSES ? c * MC_ALIGN : n));
    if (!h) return NULL;
    h->cls = c <= MC_CLASSES ? c : 0;
  }
  h->size = n;
  return h + 1;
}

void __wrap_free(void* p) {
  mc_head* h;
  if (!p) return;
  h = (mc_head*)p - 1;
  if (!h->cls) {
    __real_free(h);
    return;
  }
  *(void**)p = mc_free[h->cls];
  mc_free[h->cls] = h;
}

void* __wrap_calloc(size_t k, size_t n) {
  void* p;
  if (n && k > (size_t)-1 / n) return NULL;
  p = __wrap_malloc(k * n);
  if (p) memset(p, 0, k * n);
  return p;
}

void* __wrap_realloc(void* p, size_t n) {
  void* q;
  size_t have;
  if (!p) return __wrap_malloc(n);
  if (!n) {
    __wrap_free(p);
    return NULL;
  }
  have = ((mc_head*)p - 1)->size;
  q = __wrap_malloc(n);
  if (!q) return NULL;
  memcpy(q, p, have < n ? have : n);
  __wrap_free(p);
  return q;
}

int __wrap_clock_gettime(clockid_t id, struct timespec* ts) {
  (void)id;
  if (ts) {
    ts->tv_sec = 0;
    ts->tv_nsec = 0;
  }
  return 0;
}
