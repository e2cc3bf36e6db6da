/*
 * bench_util.h -- what the benchmarks share: a monotonic clock in seconds and the
 * reference cut (libgrind's default configuration, the paper's case, on a workpiece as
 * wide as the 57 mm wheel).
 */
#ifndef GRIND_BENCH_UTIL_H
#define GRIND_BENCH_UTIL_H

#include <stdio.h>
#include <time.h>

#include "grind/grind.h"

static inline double now_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Makes the reference cut's model and state; prints why and returns non-zero on error. */
static inline int reference_cut(grind_config* c, grind_model* m, grind_state** s) {
  char err[512];
  grind_config_default(c);
  c->workpiece_width_m = 0.057;
  if (grind_model_make(c, m, err, sizeof err)) {
    fprintf(stderr, "%s\n", err);
    return 1;
  }
  *s = grind_state_make(m, err, sizeof err);
  if (!*s) {
    fprintf(stderr, "%s\n", err);
    return 1;
  }
  return 0;
}

#endif
