/*
 * check.h -- the C tests' assertions: print where and what, keep going, fail at the end.
 *
 * A failed check prints file:line, the expression, the expected and the actual value, and
 * counts; main ends with `return check_status();`, which is non-zero after any failure, so
 * ctest sees it.  Checks do not stop the test: one run shows every broken figure.
 * tests/c/test_check.c proves that a failing check does make main fail.
 */
#ifndef GRIND_TEST_CHECK_H
#define GRIND_TEST_CHECK_H

#include <math.h>
#include <stdio.h>

static int check_failures_ = 0;

static void check_fail_(const char* file, int line, const char* what) {
  fprintf(stderr, "%s:%d: FAILED %s\n", file, line, what);
  check_failures_++;
}

/* CHECK(cond): cond must hold. */
#define CHECK(cond)                                                  \
  do {                                                               \
    if (!(cond)) check_fail_(__FILE__, __LINE__, "CHECK(" #cond ")"); \
  } while (0)

/* CHECK_EQ_INT(actual, expected): integers equal. */
#define CHECK_EQ_INT(actual, expected)                                                  \
  do {                                                                                  \
    long long a_ = (long long)(actual), e_ = (long long)(expected);                     \
    if (a_ != e_) {                                                                     \
      check_fail_(__FILE__, __LINE__, "CHECK_EQ_INT(" #actual ", " #expected ")");      \
      fprintf(stderr, "    expected %lld, actual %lld\n", e_, a_);                      \
    }                                                                                   \
  } while (0)

/* CHECK_CLOSE(actual, expected, rel_tol): |actual - expected| <= rel_tol * |expected|.
 * A non-finite actual always fails. */
#define CHECK_CLOSE(actual, expected, rel_tol)                                          \
  do {                                                                                  \
    double a_ = (double)(actual), e_ = (double)(expected), t_ = (double)(rel_tol);      \
    double r_ = fabs(a_ - e_) / fabs(e_);                                               \
    if (!(isfinite(a_) && fabs(a_ - e_) <= t_ * fabs(e_))) {                            \
      check_fail_(__FILE__, __LINE__,                                                   \
                  "CHECK_CLOSE(" #actual ", " #expected ", " #rel_tol ")");             \
      fprintf(stderr, "    expected %.10g, actual %.10g, relative error %.3g > %.3g\n", \
              e_, a_, r_, t_);                                                          \
    }                                                                                   \
  } while (0)

/* CHECK_NEAR(actual, expected, abs_tol): |actual - expected| <= abs_tol. */
#define CHECK_NEAR(actual, expected, abs_tol)                                           \
  do {                                                                                  \
    double a_ = (double)(actual), e_ = (double)(expected), t_ = (double)(abs_tol);      \
    if (!(isfinite(a_) && fabs(a_ - e_) <= t_)) {                                       \
      check_fail_(__FILE__, __LINE__,                                                   \
                  "CHECK_NEAR(" #actual ", " #expected ", " #abs_tol ")");              \
      fprintf(stderr, "    expected %.10g, actual %.10g, difference %.3g > %.3g\n", e_, \
              a_, fabs(a_ - e_), t_);                                                   \
    }                                                                                   \
  } while (0)

/* What main returns: 0 when every check passed, 1 otherwise. */
static int check_status(void) {
  if (check_failures_) fprintf(stderr, "%d check(s) failed\n", check_failures_);
  return check_failures_ ? 1 : 0;
}

#endif
