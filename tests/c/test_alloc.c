/*
 * test_alloc.c -- the step allocates nothing (grind.h's promise, STYLE.md).
 *
 * Linked against the static library, so that libgrind's calls to the allocator bind to
 * the definitions below; they forward to glibc's own entry points and count every call
 * made while `counting` is set.  The model and states are made first, then thousands of
 * steps run under the counter: rigid, with a finite contact stiffness (the implicit
 * solve), with an extra series compliance, with the output filter, and through
 * grind_pass_run into a recorder buffer allocated beforehand.  The counter is shown to
 * work by counting one deliberate malloc.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "fixture.h"

#include "alloc_count.h"

/* Runs `steps` steps of a pass under the counter and returns the calls counted. */
static long counted_steps(const grind_model* m, grind_state* s, const grind_pass* pass,
                          int64_t steps, double extra_compliance) {
  const int64_t n = grind_pass_steps(m, pass);
  grind_pose p;
  alloc_calls = 0;
  counting = 1;
  for (int64_t j = 0; j < steps; j++) {
    grind_pass_pose(m, pass, j % n, &p);
    if (extra_compliance > 0)
      grind_step_compliant(m, s, &p, extra_compliance);
    else
      grind_step(m, s, &p);
  }
  counting = 0;
  return alloc_calls;
}

int main(void) {
  const cut_case k = {0.01, 5, 1322};
  grind_config rigid, soft;
  fixture_config(&rigid, &k);
  fixture_config(&soft, &k);
  soft.contact_stiffness_N_per_m = 2e8;
  soft.filter_tau_s = 5 * soft.dt_s;
  grind_model mr, ms;
  grind_state *sr, *ss, *copy;
  if (fixture_make(&rigid, &mr, &sr) || fixture_make(&soft, &ms, &ss) ||
      fixture_make(&rigid, &mr, &copy))
    return 1;
  const grind_pass pass = fixture_pass(&k);
  const int64_t n = grind_pass_steps(&mr, &pass);
  double* rec = __libc_malloc((size_t)n * GRIND_REC_NCOLS * sizeof *rec);
  if (!rec) return 1;

  const long rigid_calls = counted_steps(&mr, sr, &pass, 3 * n, 0);
  const double fn_rigid = sr->out.fn_N + sr->removed_m3; /* something was computed */
  const long soft_calls = counted_steps(&ms, ss, &pass, 2 * n, 0);
  const long compliant_calls = counted_steps(&ms, ss, &pass, n, 1.0 / 3e7);

  grind_state_reset(&mr, sr);
  alloc_calls = 0;
  counting = 1;
  grind_state_reset(&mr, sr);
  const int64_t ran = grind_pass_run(&mr, sr, &pass, 0, n, 0.0, rec);
  grind_state_copy(&mr, copy, sr);
  counting = 0;
  const long run_calls = alloc_calls;

  printf("allocator calls over %lld rigid steps: %ld; %lld soft steps: %ld; %lld compliant "
         "steps: %ld; grind_pass_run of %lld steps (and reset, copy): %ld\n",
         (long long)(3 * n), rigid_calls, (long long)(2 * n), soft_calls, (long long)n,
         compliant_calls, (long long)ran, run_calls);
  CHECK_EQ_INT(rigid_calls, 0);
  CHECK_EQ_INT(soft_calls, 0);
  CHECK_EQ_INT(compliant_calls, 0);
  CHECK_EQ_INT(run_calls, 0);
  CHECK_EQ_INT(ran, n);
  CHECK(fn_rigid > 0);
  CHECK(ss->removed_m3 > 0 && rec[(size_t)(n / 2) * GRIND_REC_NCOLS + GRIND_REC_FN] > 0);

  /* The counter sees an allocation: otherwise the zeros above would prove nothing.  The
   * pointer goes through a volatile so that the compiler cannot elide the pair. */
  static void* volatile probe;
  alloc_calls = 0;
  counting = 1;
  probe = malloc(16);
  counting = 0;
  CHECK_EQ_INT(alloc_calls, 1);
  CHECK(probe != NULL);
  free(probe);
  /* and the states' own making is counted too (it does allocate) */
  alloc_calls = 0;
  counting = 1;
  grind_state* extra = grind_state_make(&mr, NULL, 0);
  counting = 0;
  CHECK(alloc_calls >= 1);
  grind_state_free(extra);

  __libc_free(rec);
  grind_state_free(sr);
  grind_state_free(ss);
  grind_state_free(copy);
  return check_status();
}
