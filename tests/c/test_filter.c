/*
 * test_filter.c -- filter.c: eq. 11's time constant and the first-order output filter.
 *
 * The filter must pass mean forces unchanged (unit static gain) and answer a step as a
 * first-order low-pass does, y = F (1 - exp(-t/tau)).  A step is made by lifting the
 * wheel clear (raw force exactly 0) for many time constants and then lowering it back onto
 * the cut it left, where the raw force returns at once to its steady value.
 */
#include <math.h>
#include <stdio.h>

#include "check.h"
#include "fixture.h"

/* Eq. 11: f_cell = Vw / dy, cut-off at sqrt(f_cell f_keep), refused below min_ratio. */
static void test_tau_eq11(void) {
  const double vw = 5.0 / 60.0, dy = 1e-5, keep = 40.0;
  const double f_cell = vw / dy, expected = 1.0 / (2 * M_PI * sqrt(f_cell * keep));
  double tau = 0, ratio = 0;
  CHECK(grind_filter_tau_eq11(vw, dy, keep, 10, &tau, &ratio) == GRIND_OK);
  CHECK_CLOSE(tau, expected, 1e-12);
  CHECK_CLOSE(ratio, f_cell / keep, 1e-12);
  printf("Vw = 5 m/min, dy = 10 um, keep 40 Hz: f_cell = %.1f Hz, tau = %.4g s, ratio %.1f\n",
         f_cell, tau, ratio);

  /* f_cell / keep = 8333 / 1000 = 8.3 < 10: refused */
  CHECK(grind_filter_tau_eq11(vw, dy, 1000.0, 10, &tau, &ratio) == GRIND_EINVAL);
  CHECK_CLOSE(ratio, f_cell / 1000.0, 1e-12);
  /* just above and just below min_ratio */
  CHECK(grind_filter_tau_eq11(vw, dy, f_cell / 10.001, 10, &tau, &ratio) == GRIND_OK);
  CHECK(grind_filter_tau_eq11(vw, dy, f_cell / 9.999, 10, &tau, &ratio) == GRIND_EINVAL);
  /* non-positive or non-finite inputs */
  CHECK(grind_filter_tau_eq11(0, dy, keep, 10, &tau, &ratio) == GRIND_EINVAL);
  CHECK(grind_filter_tau_eq11(vw, -dy, keep, 10, &tau, &ratio) == GRIND_EINVAL);
  CHECK(grind_filter_tau_eq11(vw, dy, 0, 10, &tau, &ratio) == GRIND_EINVAL);
  CHECK(grind_filter_tau_eq11(vw, dy, keep, 0, &tau, &ratio) == GRIND_EINVAL);
  CHECK(grind_filter_tau_eq11(INFINITY, dy, keep, 10, &tau, &ratio) == GRIND_EINVAL);
  CHECK(grind_filter_tau_eq11(vw, dy, NAN, 10, &tau, &ratio) == GRIND_EINVAL);
}

/* The filtered pass's steady mean equals the raw one (unit static gain). */
static void test_static_gain(double tau_s, const cut_case* k) {
  grind_config c;
  fixture_config(&c, k);
  c.filter_tau_s = tau_s;
  grind_model m;
  grind_state* s;
  if (fixture_make(&c, &m, &s)) { CHECK(0); return; }
  grind_pass pass = fixture_pass(k);
  pass_mean pm;
  fixture_run_pass(&m, s, &pass, 0, &pm);
  printf("tau = %.3g s (%.1f steps): mean Fn filtered %.4f N, raw %.4f N\n", tau_s,
         tau_s / c.dt_s, pm.fn, pm.fn_raw);
  CHECK(pm.fn_raw > 0);
  CHECK_CLOSE(pm.fn, pm.fn_raw, 1e-3);
  CHECK_CLOSE(pm.ft, pm.ft_raw, 1e-3);
  grind_state_free(s);
}

/* Step down and step up, compared with exp(-t/tau) and 1 - exp(-t/tau) at t = j dt
 * (the exact discretisation of a held input is exact at the samples). */
static void test_step_response(double tau_s) {
  const cut_case k = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &k);
  c.filter_tau_s = tau_s;
  grind_model m;
  grind_state* s;
  if (fixture_make(&c, &m, &s)) { CHECK(0); return; }
  grind_pass pass = fixture_pass(&k);
  const int64_t n = grind_pass_steps(&m, &pass), k_mid = n / 2;
  const double dt = c.dt_s;
  const int hold = (int)ceil(40 * tau_s / dt), probe = (int)ceil(5 * tau_s / dt);
  grind_pose p;
  /* settle: the first half of the pass, then the raw steady force over 20 tau */
  double f_ss = 0;
  int nss = 0;
  for (int64_t j = 0; j < k_mid; j++) {
    grind_pass_pose(&m, &pass, j, &p);
    grind_step(&m, s, &p);
    if (j >= k_mid - hold / 2) { f_ss += s->raw.fn_N; nss++; }
  }
  f_ss /= nss;
  const double y0 = s->out.fn_N;
  /* step down: lift the wheel where it stands */
  grind_pass_pose(&m, &pass, k_mid - 1, &p);
  p.z_m = 1e-3;
  double worst_down = 0;
  for (int j = 1; j <= hold; j++) {
    grind_step(&m, s, &p);
    CHECK(s->raw.fn_N == 0);
    const double expected = y0 * exp(-j * dt / tau_s);
    if (j <= probe) worst_down = fmax(worst_down, fabs(s->out.fn_N - expected) / y0);
  }
  /* step up: continue the pass from where it stopped */
  const double y_rest = s->out.fn_N;
  double worst_up = 0;
  for (int j = 1; j <= probe; j++) {
    grind_pass_pose(&m, &pass, k_mid - 1 + j, &p);
    grind_step(&m, s, &p);
    const double expected = f_ss * (1 - exp(-j * dt / tau_s));
    worst_up = fmax(worst_up, fabs(s->out.fn_N - expected) / f_ss);
  }
  printf("tau = %.3g s (%.1f steps): step down worst %.2e of F, step up worst %.2e of F "
         "(F = %.3f N, rest %.2e N)\n", tau_s, tau_s / dt, worst_down, worst_up, f_ss, y_rest);
  CHECK(worst_down < 1e-9);
  CHECK(y_rest < 1e-12 * f_ss);
  CHECK(worst_up < 0.01);
  grind_state_free(s);
}

/* grind_lowpass1: a unit step from rest is 1 - (1 - alpha)^(k+1) (the recurrence's closed
 * form); two blocks with the state carried equal one. */
static void test_lowpass1(void) {
  enum { N = 2000 };
  static double x[N], y[N], y2[N];
  const double alpha = -expm1(-2 * M_PI * 40.0 * 120e-6);
  for (int k = 0; k < N; k++) x[k] = 1.0;
  double st = 0;
  grind_lowpass1(x, y, N, alpha, &st);
  double worst = 0;
  for (int k = 0; k < N; k++) worst = fmax(worst, fabs(y[k] - (1 - pow(1 - alpha, k + 1))));
  CHECK(worst < 1e-13);
  CHECK(st == y[N - 1]);
  double s2 = 0;
  grind_lowpass1(x, y2, 700, alpha, &s2);
  grind_lowpass1(x + 700, y2 + 700, N - 700, alpha, &s2);
  for (int k = 0; k < N; k++) CHECK(y2[k] == y[k]);
}

int main(void) {
  test_tau_eq11();
  test_lowpass1();
  const cut_case k1 = {0.01, 5, 1322}, k2 = {0.02, 20, 1490};
  double tau40 = 0, ratio = 0;
  CHECK(grind_filter_tau_eq11(fixture_vw(&k1), 1e-5, 40, 10, &tau40, &ratio) == GRIND_OK);
  test_static_gain(tau40, &k1);
  test_static_gain(tau40 / 4, &k2);
  test_static_gain(20 * 1e-5 / fixture_vw(&k1), &k1);
  test_step_response(tau40);
  test_step_response(30 * 1e-5 / fixture_vw(&k1)); /* 30 steps: the shape, finely */
  return check_status();
}
