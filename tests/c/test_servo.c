/*
 * test_servo.c -- the feed-drive effect (effects/servo.c) against the closed forms of
 * its continuous model, v_cmd = kv (x_set - x) + ff v_set, dv/dt = w_v (v_cmd - v):
 *   - a setpoint ramp at speed V: the following error settles to V (1 - ff) / kv
 *     (exact, also for the discrete stepping): -V/kv for ff = 0, zero for ff = 1;
 *   - a small setpoint step h from rest: x(t) = h (1 - (r2 e^{r1 t} - r1 e^{r2 t}) /
 *     (r2 - r1)), r1,2 the roots of s^2 + w_v s + w_v kv (overdamped here), within 1 % of
 *     h (the stepping's own error is O(w_v dt));
 *   - a step larger than v_max dt is a repositioning: no following error at all.
 * The pose the process sees is the commanded one moved by x - x_set (grind_loop_begin).
 */
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "grind/loop.h"

static grind_model m;
static grind_state* s;
static grind_loop_model lm;
static grind_loop_data ld;

/* The servo from the registry, with its parameters in the config's units (v_max 60 m/min
 * = 1 m/s): the conversion to SI is part of what is tested. */
static void setup(double kv, double fv, double ff) {
  char err[256];
  CHECK_EQ_INT(grind_loop_model_init(&lm, &m, NULL, err, sizeof err), GRIND_OK);
  const grind_effect_desc* d = grind_effect_find("servo");
  CHECK(d != NULL && d->nparams == 4);
  double keys[4] = {kv, fv, ff, 60.0}, si[4];
  CHECK_EQ_INT(grind_effect_params_si(d, keys, si, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_loop_add_effect(&lm, d, si, err, sizeof err), GRIND_OK);
  grind_loop_reset(&lm, &ld);
}

/* One loop step at the commanded (y, z): returns the pose the process sees. */
static grind_pose step(double y, double z) {
  grind_pose cmd = {0, y, z, 100.0};
  grind_seen seen;
  grind_loop_begin(&lm, &ld, &cmd, &seen);
  grind_output zero;
  memset(&zero, 0, sizeof zero);
  grind_loop_end(&lm, &ld, &zero);
  return seen.pose;
}

/* The servo's state is the loop's: [started, x_y, x_z, v_y, v_z, set_y, set_z]. */
static double velocity_y(void) { return ld.effect_state[lm.effects[0].state_offset + 3]; }

int main(void) {
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  if (fixture_make(&c, &m, &s)) return 1;
  const double dt = c.dt_s, kv = 30.0, fv = 60.0, V = 5.0 / 60.0;

  /* 1. ramp, no feed-forward: error -V/kv once settled (25 / kv: the slow pole, about
   * -kv here, has decayed to e^-27) */
  setup(kv, fv, 0.0);
  int64_t n = (int64_t)(25.0 / kv / dt);
  grind_pose p = {0};
  for (int64_t k = 0; k <= n; k++) p = step(V * dt * (double)k, 0);
  CHECK_CLOSE(p.y_m - V * dt * (double)n, -V / kv, 1e-9);
  CHECK_NEAR(p.z_m, 0, 1e-15);

  /* 2. ramp, full feed-forward: no steady error */
  setup(kv, fv, 1.0);
  for (int64_t k = 0; k <= n; k++) p = step(V * dt * (double)k, 0);
  CHECK_NEAR(p.y_m - V * dt * (double)n, 0, 1e-12);

  /* 3. a 10 um infeed step from rest against the continuous second-order response
   * (without feed-forward, which would add the step's derivative: an impulse) */
  setup(kv, fv, 0.0);
  const double h = -10e-6, wv = 2 * M_PI * fv;
  const double disc = sqrt(wv * wv - 4 * wv * kv);
  const double r1 = (-wv + disc) / 2, r2 = (-wv - disc) / 2;
  step(0, 0);                                  /* at rest at 0 */
  double worst = 0;
  for (int64_t k = 1; k <= (int64_t)(0.3 / dt); k++) {
    p = step(0, h);
    double t = (double)k * dt;
    double x = h * (1 - (r2 * exp(r1 * t) - r1 * exp(r2 * t)) / (r2 - r1));
    double e = fabs((p.z_m - h) + h - x);           /* the seen z is the axis position */
    if (e > worst) worst = e;
  }
  CHECK(worst < 0.01 * fabs(h));
  if (!(worst < 0.01 * fabs(h))) fprintf(stderr, "    worst %.3g of %.3g\n", worst, fabs(h));
  CHECK_NEAR(p.z_m, h, 1e-3 * fabs(h));             /* settled after 0.3 s (9 / kv) */

  /* 4. a 50 mm jump (a stroke elsewhere) is a repositioning: the axis is there, at rest */
  p = step(0.050, h);
  CHECK_NEAR(p.y_m, 0.050, 1e-15);
  CHECK(velocity_y() == 0);

  /* 5. reset clears the state: the first step after it has no error */
  grind_loop_reset(&lm, &ld);
  p = step(0.123, -0.001);
  CHECK_NEAR(p.y_m, 0.123, 1e-15);
  CHECK_NEAR(p.z_m, -0.001, 1e-15);

  grind_state_free(s);
  return check_status();
}
