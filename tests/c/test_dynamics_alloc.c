/*
 * test_dynamics_alloc.c -- grind_dyn_advance allocates nothing (dynamics.h's promise).
 *
 * malloc, calloc, realloc, free and the aligned allocators are defined here, forwarding to
 * glibc's own entry points and counting every call while `counting` is set.  The test
 * links the static library, so libgrind's calls bind to these; the SUNDIALS and KLU shared
 * libraries bind to them too, because an executable's definitions come first in the
 * dynamic symbol lookup.  Models are made first; then thousands of advances (with the
 * output calls a closed loop makes) run under the counter:
 *   - ZOH, two modes with cross terms: must be zero;
 *   - SUNDIALS CVODE + KLU, a 40-state chain: CVODE is restarted every step and its KLU
 *     solver kept factored (dynamics_sundials.c), so this must be zero too;
 *   - fixed-step ARKODE + KLU, the same chain: make takes a warm-up step (KLU's analysis
 *     and factorisation, ARKStep's vectors), then one ARKStep step per advance with the
 *     one KLU factor: zero from the very first advance; after grind_dyn_set_state ARKStep
 *     restarts from the new state (ARKStepReset and one refactorisation): zero too.
 * The counter is shown to work by counting one deliberate malloc, and by counting what
 * grind_dyn_make allocates.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "grind/dynamics.h"

#include "alloc_count.h"

#include "checkf.h"

/* `steps` advances of d with a held force that varies from step to step, under the
 * counter; returns the calls counted. */
static long counted_advances(grind_dyn* d, int steps) {
  double D[4], y[2];
  grind_dyn_feedthrough(d, D);
  alloc_calls = 0;
  counting = 1;
  for (int k = 0; k < steps; k++) {
    const double t = k * 1.2e-4;
    const double u[2] = {100 + 20 * sin(250 * t), 300 + 50 * sin(600 * t)};
    grind_dyn_output_free(d, y);
    if (grind_dyn_advance(d, u)) break;
    grind_dyn_output(d, u, y);
  }
  counting = 0;
  return alloc_calls;
}

int main(void) {
  char err[256];

  /* the counter counts */
  alloc_calls = 0;
  counting = 1;
  void* p = malloc(16);
  counting = 0;
  free(p);
  CHECK(alloc_calls == 1, "the counter saw %ld calls for one malloc", alloc_calls);

  /* ZOH: two modes, cross terms, residual */
  grind_dyn_mode modes[2] = {{0}, {0}};
  modes[0].body = GRIND_DYN_WHEEL;
  modes[0].kind = GRIND_DYN_MODE_MASS;
  modes[0].f_hz = 120;
  modes[0].zeta = 0.05;
  modes[0].mass_kg = 40;
  modes[0].dir[0] = 0.8;
  modes[0].dir[1] = 0.6;
  modes[1].body = GRIND_DYN_WORKPIECE;
  modes[1].kind = GRIND_DYN_MODE_MASS;
  modes[1].f_hz = 310;
  modes[1].zeta = 0.04;
  modes[1].mass_kg = 25;
  modes[1].dir[1] = 1;
  grind_dyn_spec s;
  grind_dyn_spec_init(&s);
  s.nmodes = 2;
  s.modes = modes;
  s.D[0] = 1e-9;
  s.D[3] = 2e-9;
  grind_dyn* z = NULL;
  alloc_calls = 0;
  counting = 1;
  int rc = grind_dyn_make(&s, 1.2e-4, GRIND_DYN_ZOH, &z, err, sizeof err);
  counting = 0;
  CHECK(rc == 0, "make (zoh): %s", err);
  CHECK(alloc_calls > 0, "make allocated nothing? (%ld)", alloc_calls);
  const long zoh = counted_advances(z, 20000);
  printf("ZOH, 2 modes: %ld allocator calls in 20000 advances (make: see above)\n", zoh);
  CHECK(zoh == 0, "the ZOH advance allocated %ld times", zoh);
  grind_dyn_free(z);

  /* SUNDIALS: a 40-state chain */
  grind_dyn_chain c = {0};
  c.nodes = 10;
  c.node_mass_kg = 2;
  c.link_stiffness_N_per_m[0] = 2e8;
  c.link_stiffness_N_per_m[1] = 5e7;
  c.link_stiffness_N_per_m[2] = 5e7;
  c.link_stiffness_N_per_m[3] = 3e8;
  c.alpha_s = 1e-5;
  c.beta_per_s = 5;
  grind_dyn_spec* cs = NULL;
  CHECK(grind_dyn_chain_spec(&c, &cs, err, sizeof err) == 0, "%s", err);
  grind_dyn* v = NULL;
  rc = grind_dyn_make(cs, 1.2e-4, GRIND_DYN_SUNDIALS, &v, err, sizeof err);
  CHECK(rc == 0, "make (sundials): %s", err);
  /* the first advance does KLU's symbolic analysis and first factorisation */
  const long first = counted_advances(v, 1);
  const long cvode = counted_advances(v, 5000);
  grind_dyn_stats st;
  grind_dyn_get_stats(v, &st);
  printf("SUNDIALS, 40-state chain: %ld allocator calls in the first advance (KLU analysis and "
         "factorisation), %ld in the next 5000 (%lld CVODE steps, %lld KLU refactorisations)\n",
         first, cvode, (long long)st.solver_steps, (long long)st.lin_setups);
  CHECK(st.failures == 0, "failures: %s", grind_dyn_last_error(v));
  CHECK(cvode == 0, "the CVODE advance allocated %ld times in 5000 steps", cvode);
  grind_dyn_free(v);

  /* fixed-step ARKODE: the same chain */
  grind_dyn* a = NULL;
  alloc_calls = 0;
  counting = 1;
  rc = grind_dyn_make(cs, 1.2e-4, GRIND_DYN_SUNDIALS_FIXED, &a, err, sizeof err);
  counting = 0;
  const long amake = alloc_calls;
  CHECK(rc == 0, "make (arkode-fixed): %s", err);
  const long afirst = counted_advances(a, 1);
  const long ark = counted_advances(a, 5000);
  grind_dyn_get_stats(a, &st);
  printf("ARKODE fixed step, 40-state chain: %ld allocator calls in make, %ld in the first "
         "advance, %ld in the next 5000 (%lld ARKStep steps, %lld KLU factorisations, %lld "
         "Jacobian copies)\n", amake, afirst, ark, (long long)st.solver_steps,
         (long long)st.lin_setups, (long long)st.jac_evals);
  CHECK(st.failures == 0, "failures: %s", grind_dyn_last_error(a));
  CHECK(afirst == 0, "the first ARKODE advance allocated %ld times", afirst);
  CHECK(ark == 0, "the ARKODE advance allocated %ld times in 5000 steps", ark);
  CHECK(st.lin_setups == 1, "%lld KLU factorisations in 5001 steps: must be 1",
        (long long)st.lin_setups);
  /* a state set from outside: ARKStep restarts from it at the next advance */
  double x0[40];
  grind_dyn_get_state(a, x0);
  CHECK(grind_dyn_set_state(a, x0) == 0, "set_state");
  const long restart = counted_advances(a, 1);
  const long after = counted_advances(a, 1000);
  grind_dyn_get_stats(a, &st);
  printf("ARKODE fixed step after set_state: %ld allocator calls in the restarting advance, "
         "%ld in the next 1000 (%lld KLU factorisations in all)\n", restart, after,
         (long long)st.lin_setups);
  CHECK(restart == 0 && after == 0, "the ARKODE advance allocated %ld times in the restart, "
        "%ld after it", restart, after);
  grind_dyn_free(a);
  grind_dyn_spec_free(cs);

  if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
  return failures ? 1 : 0;
}
