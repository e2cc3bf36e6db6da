/*
 * test_step.c -- step.c: the contact stiffness (eqs. 8-10) and the extra series
 * compliance of grind_step_compliant, in the static case.
 *
 * With a spring of stiffness kc between wheel and cut, the wheel's surface yields by
 * Fn/kc, the actual depth is a - Fn/kc and in the steady state Fn = Fn13(a - Fn/kc).  The
 * test solves that scalar equation itself (paper_fn_contact, bisection) and compares.
 */
#include <math.h>
#include <stdio.h>

#include "check.h"
#include "fixture.h"
#include "paper.h"

static void check_compliant_case(const cut_case* k, double kc_N_per_m, double extra_m_per_N) {
  grind_config c;
  fixture_config(&c, k);
  c.contact_stiffness_N_per_m = kc_N_per_m;
  grind_model m;
  grind_state* s;
  if (fixture_make(&c, &m, &s)) { CHECK(0); return; }
  grind_pass pass = fixture_pass(k);
  pass_mean pm;
  fixture_run_pass(&m, s, &pass, extra_m_per_N, &pm);

  /* series springs: total compliance 1/kc + c, in mm/N for the shop-unit oracle */
  const double compliance_mm_per_N = (1.0 / kc_N_per_m + extra_m_per_N) * 1e3;
  const double vs = paper_vs(PAPER_WHEEL_D_MM * 1e-3, k->rpm);
  const double fn_expected = paper_fn_contact(PAPER_WHEEL_B_MM, k->infeed_mm, fixture_vw(k),
                                              vs, 1.0 / compliance_mm_per_N);
  const double fn_rigid = paper_fn13(PAPER_WHEEL_B_MM, k->infeed_mm, fixture_vw(k), vs);
  const double defl_expected = fn_expected * compliance_mm_per_N * 1e-3; /* m */
  printf("a = %.3f mm, kc = %.0f N/um, extra c = %.3g um/N: Fn = %.3f N (expected %.3f N, "
         "rigid %.3f N), deflection %.4f um (expected %.4f um)\n", k->infeed_mm,
         kc_N_per_m * 1e-6, extra_m_per_N * 1e6, pm.fn, fn_expected, fn_rigid,
         pm.deflection * 1e6, defl_expected * 1e6);
  CHECK_EQ_INT(pm.failed_steps, 0);
  CHECK_CLOSE(pm.fn, fn_expected, 0.01);
  CHECK(fn_rigid - fn_expected > 0.02 * fn_rigid); /* the case really tests the yield */
  CHECK_CLOSE(pm.deflection, defl_expected, 0.01);
  CHECK_CLOSE(pm.ft, pm.fn / PAPER_MU, 1e-9);
  /* The depth actually cut is a - delta: in the middle of the workpiece (the ends, where
   * the force builds up and dies away, are cut deeper) the surface is at -(a - delta). */
  const double z_expected = -(k->infeed_mm * 1e-3 - defl_expected);
  double z_mid = 0;
  int nz = 0;
  for (int ix = 0; ix < m.nx; ix++)
    for (int iy = 3 * m.ny / 8; iy < 5 * m.ny / 8; iy++, nz++)
      z_mid += grind_zbuffer_height(&m, s, ix, iy);
  CHECK_CLOSE(z_mid / nz, z_expected, 0.01 * defl_expected / -z_expected + 1e-4);
  CHECK_EQ_INT(s->warnings[GRIND_WARN_CONTACT_NOCONV], 0);
  CHECK_EQ_INT(s->warnings[GRIND_WARN_NONFINITE], 0);
  grind_state_free(s);
}

/* A non-finite pose or a non-positive wheel speed skips the step and counts it. */
static void test_bad_pose(void) {
  const cut_case k = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &k);
  grind_model m;
  grind_state* s;
  if (fixture_make(&c, &m, &s)) { CHECK(0); return; }
  grind_pose p = {0, 0.01, NAN, 100};
  CHECK(grind_step(&m, s, &p) == GRIND_ENUMERIC);
  p.z_m = -1e-5;
  p.omega_rad_per_s = 0;
  CHECK(grind_step(&m, s, &p) == GRIND_ENUMERIC);
  p.omega_rad_per_s = 100;
  CHECK(grind_step_compliant(&m, s, &p, -1.0) == GRIND_ENUMERIC);
  CHECK_EQ_INT(s->warnings[GRIND_WARN_NONFINITE], 3);
  CHECK_EQ_INT(s->step, 0);
  CHECK(grind_zbuffer_removed_volume(&m, s) == 0);
  grind_state_free(s);
}

int main(void) {
  const cut_case k1 = {0.01, 5, 1322}, k2 = {0.02, 20, 1490}, k3 = {0.005, 10, 1277};
  check_compliant_case(&k1, 2e8, 0);          /* the paper's 200 N/um */
  check_compliant_case(&k2, 2e8, 0);
  check_compliant_case(&k3, 2e8, 0);
  check_compliant_case(&k1, 2e8, 1.0 / 3e7);  /* plus the machine's 30 N/um in series */
  check_compliant_case(&k2, INFINITY, 1.0 / 3e7);
  test_bad_pose();
  return check_status();
}
