/*
 * test_grit.c -- grit noise (effects/grit.c) and the process's energy scale
 * (grind_seen.energy_scale, grind_step_scaled), against closed forms.
 *
 * cut:        a long steady cut on a rigid machine with a rigid contact, through the loop
 *             with grit and without it: the pose and so the removal are the same, so
 *             x_k = (Fn_k / Fn_nominal,k - 1) / sigma is the OU sequence itself.  Its sample
 *             mean and variance against 0 and 1, its lag-one correlation against
 *             e^{-dt/tau}, each within 5 standard errors of a stationary Gaussian AR(1) of
 *             that correlation rho over N samples: mean sqrt((1 + rho) / ((1 - rho) N)),
 *             variance sqrt(2 (1 + rho^2) / ((1 - rho^2) N)), lag-one sqrt((1 - rho^2) / N).
 *             Ft and the torque scale as Fn does.
 * seeds:      x_0 over 20000 seeds (independent N(0, 1)): mean and variance within 5
 *             standard errors (sqrt(1/N), sqrt(2/N)).
 * repeat:     the same seed gives the same forces bit for bit (and after a reset); another
 *             seed differs; a loop snapshot restored half-way goes on bit for bit.
 * contact:    with a compliant contact and machine in series (c), a steady cut at a
 *             constant scale e has Fn = e Fn13(a - c Fn) (eqs. 8-10, 13; bisection here)
 *             and yields by c Fn: the contact solve sees the scaled force (not e times the
 *             unscaled fixed point); a scale of exactly 1 is grind_step_compliant;
 *             a negative or NaN scale is refused; 1 + sigma x is floored at 0.
 */
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "grind/loop.h"
#include "paper.h"

static char err[256];

static void grit_loop(grind_loop_model* lm, const grind_model* m, double sigma, double tau,
                      double seed) {
  const grind_effect_desc* d = grind_effect_find("grit");
  const double keys[3] = {sigma, tau, seed};
  double si[3];
  CHECK(d != NULL);
  CHECK_EQ_INT(grind_loop_model_init(lm, m, NULL, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_effect_params_si(d, keys, si, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_loop_add_effect(lm, d, si, err, sizeof err), GRIND_OK);
}

/* A +Y pass through the loop lm; fn[k], ft[k] and torque[k] per step (raw). */
static void run(const grind_loop_model* lm, grind_loop_data* ld, grind_state* s,
                const grind_pass* p, int64_t k0, int64_t k1, double* fn, double* ft,
                double* tq) {
  for (int64_t k = k0; k < k1; k++) {
    grind_pose cmd;
    grind_pass_pose(lm->model, p, k, &cmd);
    CHECK_EQ_INT(grind_loop_step(lm, ld, s, &cmd), GRIND_OK);
    fn[k] = s->raw.fn_N;
    if (ft) ft[k] = s->raw.ft_N;
    if (tq) tq[k] = s->raw.torque_Nm;
  }
}

static void test_cut(void) {
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  c.workpiece_length_m = 0.260;                /* the paper's workpiece: ~26000 steps */
  grind_model m;
  grind_state *s0, *s1;
  if (fixture_make(&c, &m, &s0) || fixture_make(&c, &m, &s1)) {
    CHECK(0);
    return;
  }
  CHECK(m.contact_compliance_m_per_N == 0);    /* rigid contact: the removal is the pose's */
  const double sigma = 0.08, tau = 2e-4, dt = c.dt_s, rho = exp(-dt / tau);
  static grind_loop_model plain, lm;
  grind_loop_data ld0, ld1;
  CHECK_EQ_INT(grind_loop_model_init(&plain, &m, NULL, err, sizeof err), GRIND_OK);
  grit_loop(&lm, &m, sigma, tau, 1);
  grind_loop_reset(&plain, &ld0);
  grind_loop_reset(&lm, &ld1);
  grind_pass p = fixture_pass(&kc);
  const int64_t n = grind_pass_steps(&m, &p);
  double* f0 = calloc((size_t)n, sizeof *f0);
  double* f1 = calloc((size_t)n, sizeof *f1);
  double* t0 = calloc((size_t)n, sizeof *t0);
  double* t1 = calloc((size_t)n, sizeof *t1);
  double* q0 = calloc((size_t)n, sizeof *q0);
  double* q1 = calloc((size_t)n, sizeof *q1);
  run(&plain, &ld0, s0, &p, 0, n, f0, t0, q0);
  run(&lm, &ld1, s1, &p, 0, n, f1, t1, q1);
  /* the steady part: the wheel fully in (5 mm after the entry, 5 mm before the exit) */
  double sum = 0, sum2 = 0, lag = 0, prev = NAN, worst_ft = 0;
  int64_t cnt = 0, pairs = 0;
  for (int64_t k = 0; k < n; k++) {
    grind_pose cmd;
    grind_pass_pose(&m, &p, k, &cmd);
    if (cmd.y_m < 0.005 || cmd.y_m > c.workpiece_length_m - 0.005) {
      prev = NAN;
      continue;
    }
    const double ratio = f1[k] / f0[k];
    const double x = (ratio - 1) / sigma;
    worst_ft = fmax(worst_ft, fabs(t1[k] / t0[k] - ratio) + fabs(q1[k] / q0[k] - ratio));
    sum += x;
    sum2 += x * x;
    cnt++;
    if (isfinite(prev)) {
      lag += x * prev;
      pairs++;
    }
    prev = x;
  }
  const double N = (double)cnt, mean = sum / N, var = sum2 / N - mean * mean;
  const double r1 = (lag / (double)pairs - mean * mean) / var;
  const double se_mean = sqrt((1 + rho) / ((1 - rho) * N));
  const double se_var = sqrt(2 * (1 + rho * rho) / ((1 - rho * rho) * N));
  const double se_r1 = sqrt((1 - rho * rho) / N);
  fprintf(stderr, "  %lld samples: mean %.4f (se %.4f), variance %.4f (se %.4f), lag-one "
          "%.4f vs e^{-dt/tau} = %.4f (se %.4f)\n", (long long)cnt, mean, se_mean, var,
          se_var, r1, rho, se_r1);
  CHECK(cnt > 20000);
  CHECK_NEAR(mean, 0.0, 5 * se_mean);
  CHECK_NEAR(var, 1.0, 5 * se_var);
  CHECK_NEAR(r1, rho, 5 * se_r1);
  CHECK(worst_ft < 1e-12);                     /* Ft and the torque scale as Fn */
  free(f0);
  free(f1);
  free(t0);
  free(t1);
  free(q0);
  free(q1);
  grind_state_free(s0);
  grind_state_free(s1);
}

static void test_seeds(const grind_model* m) {
  static grind_loop_model lm;
  grind_loop_data ld;
  const int n = 20000;
  double sum = 0, sum2 = 0;
  for (int i = 0; i < n; i++) {
    grit_loop(&lm, m, 0.08, 2e-4, 1000 + i);
    grind_loop_reset(&lm, &ld);
    const double x = ld.effect_state[lm.effects[0].state_offset];
    sum += x;
    sum2 += x * x;
  }
  const double mean = sum / n, var = sum2 / n - mean * mean;
  CHECK_NEAR(mean, 0.0, 5 * sqrt(1.0 / n));
  CHECK_NEAR(var, 1.0, 5 * sqrt(2.0 / n));
  /* the seed must be a whole number */
  const grind_effect_desc* d = grind_effect_find("grit");
  const double keys[3] = {0.08, 2e-4, 1.5};
  double si[3];
  CHECK_EQ_INT(grind_effect_params_si(d, keys, si, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "effects.grit.seed = 1.5") && strstr(err, "whole number"));
}

static void test_repeat(void) {
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  c.contact_stiffness_N_per_m = 200e6;         /* the paper's: the solve is in play */
  grind_model m;
  grind_state *s, *s_half;
  if (fixture_make(&c, &m, &s) || fixture_make(&c, &m, &s_half)) {
    CHECK(0);
    return;
  }
  grind_pass p = fixture_pass(&kc);
  const int64_t n = grind_pass_steps(&m, &p), half = n / 2;
  double* a = calloc((size_t)n, sizeof *a);
  double* b = calloc((size_t)n, sizeof *b);
  double* o = calloc((size_t)n, sizeof *o);
  static grind_loop_model lm, other;
  grind_loop_data ld;
  grit_loop(&lm, &m, 0.1, 5e-4, 7);
  grit_loop(&other, &m, 0.1, 5e-4, 8);
  grind_loop_reset(&lm, &ld);
  run(&lm, &ld, s, &p, 0, n, a, NULL, NULL);
  grind_state_reset(&m, s);
  grind_loop_reset(&lm, &ld);                  /* a reset starts the same sequence again */
  run(&lm, &ld, s, &p, 0, half, b, NULL, NULL);
  unsigned char* snap = malloc(grind_loop_save_bytes(&lm));
  grind_loop_save(&lm, &ld, snap);
  grind_state_copy(&m, s_half, s);
  run(&lm, &ld, s, &p, half, n, b, NULL, NULL);
  CHECK(memcmp(a, b, (size_t)n * sizeof *a) == 0);
  memset(b + half, 0, (size_t)(n - half) * sizeof *b);
  CHECK_EQ_INT(grind_loop_restore(&lm, &ld, snap), GRIND_OK);
  grind_state_copy(&m, s, s_half);
  run(&lm, &ld, s, &p, half, n, b, NULL, NULL);  /* restored half-way: the same again */
  CHECK(memcmp(a, b, (size_t)n * sizeof *a) == 0);
  grind_state_reset(&m, s);
  grind_loop_reset(&other, &ld);
  run(&other, &ld, s, &p, 0, n, o, NULL, NULL);
  int64_t differ = 0;
  for (int64_t k = 0; k < n; k++) differ += a[k] > 0 && o[k] != a[k];
  CHECK(differ > n / 4);                       /* another seed: another sequence */
  free(a);
  free(b);
  free(o);
  free(snap);
  grind_state_free(s);
  grind_state_free(s_half);
}

/* Eqs. 8-10 and 13 in the static case with the specific energy scaled by e: the wheel
 * yields by c Fn, Fn = e Fn13(a - c Fn); bisection on [0, e Fn13(a)] (c in mm/N). */
static double fn_scaled(double e, double b_mm, double a_mm, double vw, double vs, double c) {
  double lo = 0, hi = e * paper_fn13(b_mm, a_mm, vw, vs);
  for (int it = 0; it < 200; it++) {
    double f = 0.5 * (lo + hi), depth = a_mm - f * c;
    double g = f - (depth > 0 ? e * paper_fn13(b_mm, depth, vw, vs) : 0.0);
    if (g < 0) lo = f; else hi = f;
  }
  return 0.5 * (lo + hi);
}

static void test_contact(void) {
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  c.contact_stiffness_N_per_m = 200e6;
  grind_model m;
  grind_state *s, *r;
  if (fixture_make(&c, &m, &s) || fixture_make(&c, &m, &r)) {
    CHECK(0);
    return;
  }
  grind_pass p = fixture_pass(&kc);
  const int64_t n = grind_pass_steps(&m, &p);
  const double cm = 1.0 / 30e6, ctot = cm + 1.0 / 200e6;   /* machine and contact, m/N */
  const double vs = paper_vs(PAPER_WHEEL_D_MM * 1e-3, kc.rpm);
  const double scales[2] = {1.0, 1.3};
  double fn[2];
  for (int i = 0; i < 2; i++) {
    /* a steady cut at a constant scale: the middle half of the pass */
    grind_state_reset(&m, s);
    double sum = 0, defl = 0;
    int64_t cnt = 0;
    for (int64_t k = 0; k < n; k++) {
      grind_pose pose;
      grind_pass_pose(&m, &p, k, &pose);
      CHECK_EQ_INT(grind_step_scaled(&m, s, &pose, cm, scales[i]), GRIND_OK);
      if (k >= n / 4 && k < 3 * n / 4) {
        sum += s->raw.fn_N;
        defl += s->raw.contact_deflection_m;
        cnt++;
      }
    }
    fn[i] = sum / (double)cnt;
    const double want = fn_scaled(scales[i], PAPER_WHEEL_B_MM, kc.infeed_mm, fixture_vw(&kc),
                                  vs, ctot * 1e3);
    CHECK_CLOSE(fn[i], want, 0.01);                          /* as test_step's 1 % */
    CHECK_CLOSE(defl / (double)cnt, ctot * want, 0.01);      /* it yields by c Fn, scaled */
    CHECK_EQ_INT(s->warnings[GRIND_WARN_CONTACT_NOCONV], 0);
  }
  /* the solve saw the scale: not 1.3 times the unscaled fixed point */
  CHECK(fn[1] < 0.95 * 1.3 * fn[0] && fn[1] > 1.05 * fn[0]);
  /* a scale of exactly 1 is grind_step_compliant, bit for bit */
  int same = 1;
  grind_state_reset(&m, s);
  grind_state_reset(&m, r);
  for (int64_t k = 0; k < n; k++) {
    grind_pose pose;
    grind_pass_pose(&m, &p, k, &pose);
    grind_step_scaled(&m, s, &pose, cm, 1.0);
    grind_step_compliant(&m, r, &pose, cm);
    same &= memcmp(&s->raw, &r->raw, sizeof s->raw) == 0 && memcmp(&s->out, &r->out, sizeof s->out) == 0;
  }
  CHECK(same);
  grind_pose pose;
  grind_pass_pose(&m, &p, n / 2, &pose);
  CHECK_EQ_INT(grind_step_scaled(&m, s, &pose, cm, -0.1), GRIND_ENUMERIC);
  CHECK_EQ_INT(grind_step_scaled(&m, s, &pose, cm, NAN), GRIND_ENUMERIC);
  CHECK_EQ_INT(grind_step_scaled(&m, s, &pose, cm, 0.0), GRIND_OK);
  CHECK(s->raw.fn_N == 0);                     /* no energy, no force */
  /* the floor: 1 + sigma x < 0 is seen as 0 */
  static grind_loop_model lm;
  grind_loop_data ld;
  grit_loop(&lm, &m, 0.25, 2e-4, 1);
  grind_loop_reset(&lm, &ld);
  ld.effect_state[lm.effects[0].state_offset] = -5;
  grind_seen seen;
  grind_loop_begin(&lm, &ld, &pose, &seen);
  CHECK(seen.energy_scale == 0);
  ld.effect_state[lm.effects[0].state_offset] = 2;
  grind_loop_begin(&lm, &ld, &pose, &seen);
  CHECK(seen.energy_scale == 1.5);
  /* without effects the scale is exactly 1 */
  CHECK_EQ_INT(grind_loop_model_init(&lm, &m, NULL, err, sizeof err), GRIND_OK);
  grind_loop_reset(&lm, &ld);
  grind_loop_begin(&lm, &ld, &pose, &seen);
  CHECK(seen.energy_scale == 1.0 && ld.out.energy_scale == 1.0);
  grind_state_free(s);
  grind_state_free(r);
}

int main(void) {
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  grind_model m;
  if (grind_model_make(&c, &m, err, sizeof err) < 0) {
    fprintf(stderr, "%s\n", err);
    return 1;
  }
  test_cut();
  test_seeds(&m);
  test_repeat();
  test_contact();
  return check_status();
}
