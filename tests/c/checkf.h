/*
 * checkf.h -- the machine-dynamics tests' harness: CHECK(cond, fmt, ...) prints why with a
 * printf message, CHECK_REL compares against a scale.  Both count into `failures`, which
 * main returns.  (check.h is the process tests' harness with typed comparisons; the two
 * coexist because their CHECK macros differ in shape.)
 */
#ifndef GRIND_TEST_CHECKF_H
#define GRIND_TEST_CHECKF_H

#include <math.h>
#include <stdio.h>

static int failures = 0;

#define CHECK(cond, ...)                                                       \
  do {                                                                         \
    if (!(cond)) {                                                             \
      failures++;                                                              \
      fprintf(stderr, "%s:%d: FAILED CHECK(%s): ", __FILE__, __LINE__, #cond); \
      fprintf(stderr, __VA_ARGS__);                                            \
      fputc('\n', stderr);                                                     \
    }                                                                          \
  } while (0)

/* |got - want| <= tol * scale, and got finite. */
#define CHECK_REL(got, want, scale, tol, what)                                            \
  do {                                                                                    \
    const double g_ = (got), w_ = (want), s_ = (scale), t_ = (tol);                       \
    if (!(isfinite(g_) && fabs(g_ - w_) <= t_ * s_)) {                                    \
      failures++;                                                                         \
      fprintf(stderr, "%s:%d: FAILED %s: got %.10g, want %.10g, error %.3g of %.3g > %.3g\n", \
              __FILE__, __LINE__, what, g_, w_, fabs(g_ - w_) / s_, s_, t_);              \
    }                                                                                     \
  } while (0)

#endif
