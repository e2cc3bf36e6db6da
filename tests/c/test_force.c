/*
 * test_force.c -- force.c: the strip force model against eq. 13, mesh independence, and
 * the eq. 7 projection onto the machine frame.
 *
 * Expected values are eq. 13 in the paper's shop units (paper.h) and the geometry of a
 * steady cut; nothing is taken from a run of the library.
 */
#include <math.h>
#include <stdio.h>

#include "check.h"
#include "fixture.h"
#include "paper.h"

/* Eq. 13 for the rigid static cut of case k with the fixture's 57 mm wheel, in N. */
static double expected_fn(const cut_case* k) {
  return paper_fn13(PAPER_WHEEL_B_MM, k->infeed_mm, fixture_vw(k),
                    paper_vs(PAPER_WHEEL_D_MM * 1e-3, k->rpm));
}

/* Rigid, unfiltered: the steady mean Fn is eq. 13 and Ft = Fn / mu (Table 1 levels). */
static void test_eq13_static_rigid(void) {
  const cut_case cases[] = {
      {0.005, 5, 1277}, {0.01, 5, 1322}, {0.015, 10, 1490}, {0.02, 20, 1322}, {0.01, 15, 1277},
      {0.02, 5, 1490},
  };
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
    const cut_case* k = &cases[i];
    grind_config c;
    fixture_config(&c, k);
    grind_model m;
    grind_state* s;
    if (fixture_make(&c, &m, &s)) { CHECK(0); continue; }
    grind_pass pass = fixture_pass(k);
    pass_mean pm;
    fixture_run_pass(&m, s, &pass, 0, &pm);
    const double fn13 = expected_fn(k);
    printf("a = %.3f mm, Vw = %2.0f m/min, %4.0f rpm: Fn = %8.3f N (eq. 13: %8.3f N), "
           "Ft = %8.3f N (Fn13/mu: %8.3f N)\n", k->infeed_mm, k->table_m_per_min, k->rpm,
           pm.fn, fn13, pm.ft, fn13 / PAPER_MU);
    CHECK_EQ_INT(pm.failed_steps, 0);
    CHECK_CLOSE(pm.fn, fn13, 0.01);
    CHECK_CLOSE(pm.ft, fn13 / PAPER_MU, 0.01);
    CHECK_CLOSE(pm.ft, pm.fn / PAPER_MU, 1e-9);
    grind_state_free(s);
  }
}

/* Halving dx, dy and dt together must not move the steady mean Fn by 1 %; nor must a
 * coarser traverse mesh (3 mm, 19 columns under the 57 mm wheel). */
static void test_mesh_independence(void) {
  const cut_case k = {0.01, 5, 1322};
  const double dxs[] = {1e-3, 0.5e-3, 3e-3}, dys[] = {1e-5, 0.5e-5, 1e-5};
  double fn[3];
  for (int i = 0; i < 3; i++) {
    grind_config c;
    fixture_config(&c, &k);
    c.dx_m = dxs[i];
    c.dy_m = dys[i];
    c.dt_s = c.dy_m / fixture_vw(&k);
    grind_model m;
    grind_state* s;
    fn[i] = NAN;
    if (fixture_make(&c, &m, &s)) { CHECK(0); continue; }
    grind_pass pass = fixture_pass(&k);
    pass_mean pm;
    fixture_run_pass(&m, s, &pass, 0, &pm);
    fn[i] = pm.fn;
    printf("dx = %.1f mm, dy = %.3f mm, dt = %.3g s: Fn = %.4f N\n", c.dx_m * 1e3,
           c.dy_m * 1e3, c.dt_s, pm.fn);
    grind_state_free(s);
  }
  CHECK_CLOSE(fn[1], fn[0], 0.01);
  CHECK_CLOSE(fn[2], fn[0], 0.01);
}

/* Eq. 7.  In a steady up/down cut the wheel removes, per row of its arc, a height
 * proportional to the local slope u/R (the arc moves by Vw dt per step), for u from 0 to
 * l_c = sqrt(2 R a) ahead of the lowest point.  The removal-weighted mean sine of the
 * contact angle is then  int u * u du / int u du / R = (2/3) l_c / R, ahead of the lowest
 * point in the direction of travel.  The force of the workpiece on the wheel has
 *   Fy = -Fn sin(b) - spin Ft cos(b),   Fz = Fn cos(b) - spin Ft sin(b),
 * so Fy + spin Ft ~ -dir Fn (2/3) l_c / R and Fz ~ Fn - spin dir Ft (2/3) l_c / R. */
static void test_projection(void) {
  const cut_case k = {0.01, 5, 1322};
  const double R = 0.5 * PAPER_WHEEL_D_MM * 1e-3, a = k.infeed_mm * 1e-3;
  const double sin_mean = (2.0 / 3.0) * paper_contact_length(R, a) / R;
  const int spins[] = {1, -1, 1, -1}, dirs[] = {1, 1, -1, -1};
  for (int i = 0; i < 4; i++) {
    const int spin = spins[i], dir = dirs[i];
    grind_config c;
    fixture_config(&c, &k);
    c.wheel_spin = spin;
    grind_model m;
    grind_state* s;
    if (fixture_make(&c, &m, &s)) { CHECK(0); continue; }
    grind_pass pass = fixture_pass(&k);
    pass.direction = dir;
    pass_mean pm;
    fixture_run_pass(&m, s, &pass, 0, &pm);
    const double correction = -dir * pm.fn * sin_mean; /* expected Fy + spin Ft */
    printf("spin %+d, direction %+d: Fn %.3f Ft %.3f Fy %.4f Fz %.4f; Fy + spin Ft = %.4f "
           "(expected %.4f)\n", spin, dir, pm.fn, pm.ft, pm.fy, pm.fz, pm.fy + spin * pm.ft,
           correction);
    CHECK(pm.fy * spin < 0);                 /* the wheel is dragged against its spin */
    CHECK_CLOSE(fabs(pm.fy), pm.ft, 0.02);
    CHECK_CLOSE(pm.fz, pm.fn, 0.01);
    CHECK_CLOSE(pm.fy + spin * pm.ft, correction, 0.10);
    CHECK_CLOSE(pm.fz, pm.fn - spin * dir * pm.ft * sin_mean, 2e-3);
    CHECK(pm.fn > 0 && s->out.fx_N == 0);
    grind_state_free(s);
  }
}

int main(void) {
  test_eq13_static_rigid();
  test_mesh_independence();
  test_projection();
  return check_status();
}
