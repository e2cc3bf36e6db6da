/*
 * test_zbuffer.c -- zbuffer.c: heights relative to a datum, and moving the datum.
 *
 * Rebasing only changes how heights are stored: the absolute heights, the removed volume
 * and the forces that follow must not change (beyond single-precision rounding of the
 * stored heights: |z| <= 20 um relative to either datum here, an ulp below 2e-12 m).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "check.h"
#include "fixture.h"

static double max_abs_diff(const double* x, const double* y, size_t n) {
  double worst = 0;
  for (size_t i = 0; i < n; i++) worst = fmax(worst, fabs(x[i] - y[i]));
  return worst;
}

static void test_rebase(void) {
  const cut_case k = {0.01, 5, 1322};
  const double a = k.infeed_mm * 1e-3;
  grind_config c;
  fixture_config(&c, &k);
  grind_model m;
  grind_state *s, *ref;
  if (fixture_make(&c, &m, &s) || fixture_make(&c, &m, &ref)) { CHECK(0); return; }
  const size_t cells = (size_t)m.nx * (size_t)m.ny;
  double* before = malloc(cells * sizeof *before);
  double* after = malloc(cells * sizeof *after);
  if (!before || !after) { CHECK(0); return; }

  grind_pass pass = fixture_pass(&k);
  const int64_t n = grind_pass_steps(&m, &pass);
  grind_pose p;
  for (int64_t j = 0; j < n / 2; j++) {
    grind_pass_pose(&m, &pass, j, &p);
    grind_step(&m, s, &p);
  }
  grind_state_copy(&m, ref, s);
  grind_zbuffer_heights(&m, s, before);
  const double v_before = grind_zbuffer_removed_volume(&m, s);
  /* the accessor agrees with the bulk copy, column-major [ix][iy] */
  CHECK(grind_zbuffer_height(&m, s, 3, 7) == before[3 * (size_t)m.ny + 7]);
  CHECK(before[cells - 1] == 0);                     /* not cut yet at the far end */
  CHECK_NEAR(before[(size_t)m.ny / 8], -a, 1e-10);   /* cut at the near end */

  grind_zbuffer_rebase(&m, s, -a);
  CHECK(s->z_datum_m == -a);
  grind_zbuffer_heights(&m, s, after);
  const double worst = max_abs_diff(before, after, cells);
  printf("rebase to -a: heights moved by at most %.3g m; removed volume %.9e -> %.9e m^3\n",
         worst, v_before, grind_zbuffer_removed_volume(&m, s));
  CHECK(worst <= 1e-12);
  CHECK_CLOSE(grind_zbuffer_removed_volume(&m, s), v_before, 1e-6);

  /* Continue both.  The first step after a rebase sees the old cut re-rounded to the new
   * datum: up to half an ulp of |z| <= a per segment, over the ~l_c/dy rows of the arc,
   * against a column removal of a per step; so it may differ by up to
   * eps (l_c/dy) ulp(a)/2 / a (8e-6 here).  Every later step must agree within 1e-6. */
  const double R = 0.5 * c.wheel_diameter_m, lc = sqrt(2 * R * a);
  const double first_bound = (1 - c.n) * (lc / c.dy_m) * 0.5 * (nextafterf((float)a, 1.0f) - (float)a) / a;
  double worst_first = 0, worst_later = 0, f_ref = 0;
  int64_t since_rebase = 0;
  for (int64_t j = n / 2; j < n; j++) {
    grind_pass_pose(&m, &pass, j, &p);
    grind_step(&m, s, &p);
    grind_step(&m, ref, &p);
    if (j == n / 2) f_ref = ref->out.fn_N; /* steady: the wheel is mid-workpiece */
    const double d = fabs(s->out.fn_N - ref->out.fn_N) / f_ref;
    if (since_rebase++ == 0) worst_first = fmax(worst_first, d);
    else worst_later = fmax(worst_later, d);
    if (j == 5 * n / 8) { /* and back to the top face, then half way down, mid-pass */
      grind_zbuffer_rebase(&m, s, 0.0);
      grind_zbuffer_rebase(&m, s, -0.5 * a);
      since_rebase = 0;
    }
  }
  printf("forces after rebasing differ by at most %.3g of Fn at the first step (bound %.3g), "
         "%.3g later\n", worst_first, first_bound, worst_later);
  CHECK(f_ref > 0);
  CHECK(worst_first <= first_bound);
  CHECK(worst_later <= 1e-6);
  grind_zbuffer_heights(&m, s, before);
  grind_zbuffer_heights(&m, ref, after);
  CHECK(max_abs_diff(before, after, cells) <= 1e-12);
  CHECK_CLOSE(s->removed_m3, ref->removed_m3, 1e-6);
  free(before);
  free(after);
  grind_state_free(s);
  grind_state_free(ref);
}

int main(void) {
  test_rebase();
  return check_status();
}
