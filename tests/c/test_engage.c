/*
 * test_engage.c -- engage.c and the z-buffer: what the wheel removes and leaves behind.
 *
 * Conservation: a full pass at depth a removes a x b x L (the wheel is clear of the
 * workpiece at both ends of the stroke); the volume summed step by step (mrr dt, eq. 2)
 * and the volume read off the z-buffer must agree with it and with each other.  The
 * surface left behind is the wheel's lowest point: flat at z = -a under the wheel,
 * untouched beside it.  A wheel above the surface touches nothing, exactly.
 */
#include <math.h>
#include <stdio.h>

#include "check.h"
#include "fixture.h"
#include "paper.h"

/* A workpiece 13 mm wider than the wheel, which runs 5 mm from its edge: the columns
 * beside the wheel must stay at 0. */
static void test_volume_and_flatness(void) {
  const cut_case cases[] = {{0.01, 5, 1322}, {0.02, 20, 1490}, {0.005, 10, 1277}};
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
    const cut_case* k = &cases[i];
    grind_config c;
    fixture_config(&c, k);
    c.workpiece_width_m = 0.070;
    grind_model m;
    grind_state* s;
    if (fixture_make(&c, &m, &s)) { CHECK(0); continue; }
    grind_pass pass = fixture_pass(k);
    pass.x_m = 0.005;
    pass_mean pm;
    fixture_run_pass(&m, s, &pass, 0, &pm);

    const double a = k->infeed_mm * 1e-3, b = c.wheel_width_m, L = c.workpiece_length_m;
    const double v_zbuf = grind_zbuffer_removed_volume(&m, s);
    printf("a = %.3f mm: removed %.6e m^3 (z-buffer), %.6e m^3 (sum of mrr dt), a b L = "
           "%.6e m^3\n", k->infeed_mm, v_zbuf, s->removed_m3, a * b * L);
    CHECK_EQ_INT(pm.failed_steps, 0);
    CHECK_CLOSE(v_zbuf, a * b * L, 0.005);
    CHECK_CLOSE(s->removed_m3, v_zbuf, 0.005);
    /* eq. 12 in the steady state: MRR = Vw a b */
    CHECK_CLOSE(pm.mrr, fixture_vw(k) * a * b, 0.005);

    /* Columns whose centres lie under the wheel: x in [5 mm, 62 mm]. */
    int bad_under = 0, bad_beside = 0;
    double worst = 0;
    for (int ix = 0; ix < m.nx; ix++) {
      const double xc = (ix + 0.5) * c.dx_m;
      const int under = xc > pass.x_m && xc < pass.x_m + b;
      for (int iy = 0; iy < m.ny; iy++) {
        const double z = grind_zbuffer_height(&m, s, ix, iy);
        if (under) {
          if (fabs(z + a) > worst) worst = fabs(z + a);
          if (fabs(z + a) > 1e-4 * a) bad_under++;
        } else if (z != 0) {
          bad_beside++;
        }
      }
    }
    printf("    surface under the wheel within %.3g m of z = -a\n", worst);
    CHECK_EQ_INT(bad_under, 0);
    CHECK_EQ_INT(bad_beside, 0);
    grind_state_free(s);
  }
}

/* In the steady state the wheel shortens the segments under its arc ahead of the lowest
 * point: l_c / dy rows (l_c = sqrt(2 R a)) in each of the b / dx columns. */
static void test_engaged_cells(void) {
  const cut_case k = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &k);
  grind_model m;
  grind_state* s;
  if (fixture_make(&c, &m, &s)) { CHECK(0); return; }
  grind_pass pass = fixture_pass(&k);
  pass_mean pm;
  fixture_run_pass(&m, s, &pass, 0, &pm);
  const double R = 0.5 * c.wheel_diameter_m, a = k.infeed_mm * 1e-3;
  const double expected = paper_contact_length(R, a) / c.dy_m * (c.wheel_width_m / c.dx_m);
  printf("engaged segments per step %.1f, expected l_c/dy * b/dx = %.1f\n", pm.cells, expected);
  CHECK_CLOSE(pm.cells, expected, 0.02);
  grind_state_free(s);
}

/* A wheel above the surface (z > 0) or just touching it (z = 0) removes nothing: every
 * output is exactly zero at every step and the z-buffer stays flat. */
static void test_no_engagement(void) {
  const cut_case k = {0.01, 5, 1322};
  const double zs[] = {1e-6, 1e-3, 0.0};
  for (int i = 0; i < 3; i++) {
    grind_config c;
    fixture_config(&c, &k);
    grind_model m;
    grind_state* s;
    if (fixture_make(&c, &m, &s)) { CHECK(0); continue; }
    grind_pass pass = fixture_pass(&k);
    pass.z_m = zs[i];
    const int64_t n = grind_pass_steps(&m, &pass);
    int nonzero = 0;
    for (int64_t j = 0; j < n; j++) {
      grind_pose p;
      grind_pass_pose(&m, &pass, j, &p);
      CHECK(grind_step(&m, s, &p) == GRIND_OK);
      const grind_output* o = &s->out;
      if (o->fn_N != 0 || o->ft_N != 0 || o->fy_N != 0 || o->fz_N != 0 || o->fx_N != 0 ||
          o->torque_Nm != 0 || o->mrr_m3_per_s != 0 || o->engaged_cells != 0 ||
          o->contact_deflection_m != 0 || s->raw.fn_N != 0)
        nonzero++;
    }
    CHECK_EQ_INT(nonzero, 0);
    CHECK(grind_zbuffer_removed_volume(&m, s) == 0);
    CHECK(s->removed_m3 == 0);
    CHECK_EQ_INT(s->step, n);
    grind_state_free(s);
  }
}

/* A pass starts and ends clear of the workpiece: zero force at its first and last step,
 * in both directions, with the force positive in between. */
static void test_pass_ends(void) {
  const cut_case k = {0.02, 5, 1322};
  for (int dir = -1; dir <= 1; dir += 2) {
    grind_config c;
    fixture_config(&c, &k);
    grind_model m;
    grind_state* s;
    if (fixture_make(&c, &m, &s)) { CHECK(0); continue; }
    grind_pass pass = fixture_pass(&k);
    pass.direction = dir;
    const int64_t n = grind_pass_steps(&m, &pass);
    double first = NAN, last = NAN, mid = NAN;
    for (int64_t j = 0; j < n; j++) {
      grind_pose p;
      grind_pass_pose(&m, &pass, j, &p);
      grind_step(&m, s, &p);
      if (j == 0) first = s->out.fn_N + fabs(s->out.ft_N) + s->out.mrr_m3_per_s;
      if (j == n / 2) mid = s->out.fn_N;
      if (j == n - 1) last = s->out.fn_N + fabs(s->out.ft_N) + s->out.mrr_m3_per_s;
    }
    CHECK(first == 0);
    CHECK(last == 0);
    CHECK(mid > 0);
    grind_state_free(s);
  }
}

int main(void) {
  test_volume_and_flatness();
  test_engaged_cells();
  test_no_engagement();
  test_pass_ends();
  return check_status();
}
