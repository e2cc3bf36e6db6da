/*
 * test_effects.c -- the effect registry and interface (grind/effect.h, grind/loop.h).
 *
 * registry:  every descriptor the library lists has a unique name, is found by it, comes
 *            in application order, has defaults inside its own ranges; an out-of-range
 *            key value is refused with effects.NAME.KEY, the value and the range; only the
 *            extra mode changes the structure (test_mode.c), and nothing at the step.
 * parse:     the run configuration's "NAME KEY=VALUE ..." form: hexadecimal floats arrive
 *            bit for bit, a missing key takes its default, an unknown effect or key is
 *            refused naming what is known.
 * table:     the 17th effect and a state larger than the loop's room are errors, never
 *            a silent drop.
 * load:      the after hook receives the step's load: power = torque x the wheel speed
 *            the process saw, removed volume = MRR dt; a sees hook's wheel speed is the
 *            one the wheel turns by (a toy droop written here, outside the library).
 * wear:      removing V wears dR = V / (G 2 pi R b): the process sees the wheel dR higher.
 * droop:     under a constant torque T the wheel speed follows Omega0 - d T (1 - e^{-t/tau}),
 *            tau = J d; the unbalance force is M e Omega^2 at that actual speed.
 * compliance: the series compliance the process sees at y is shape(s) / k, s = (y - L/2) /
 *            (L/2) clamped to [-1, 1]: 1 - s^2 (middle) or s^2 (ends); a choice key by name.
 * thermal:   under a constant power P the growth follows the closed form
 *            delta(t) = g P (1 - exp(-t / tau)) and the process sees the wheel delta lower;
 *            delta -> g P.
 */
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "grind/loop.h"

static grind_model m;

/* A toy effect written outside the library: it records the load it is given and lets
 * the process see the wheel 10 % slower. */
typedef struct toy_state { double power_W, removed_m3, omega_seen; } toy_state;
static void toy_sees(const double* p, void* st, const grind_effect_ctx* c, grind_seen* s) {
  s->pose.omega_rad_per_s *= p[0];
}
static void toy_after(const double* p, void* st, const grind_effect_ctx* c, const grind_load* l) {
  toy_state* t = st;
  t->power_W = l->power_W;
  t->removed_m3 = l->removed_m3;
  t->omega_seen = l->seen->omega_rad_per_s;
}
static const grind_effect_param toy_params[] = {{"factor", "1", 1, 0, 2, 1, 0, 0.9, "speed factor", NULL}};
static const grind_effect_desc toy = {.name = "toy", .summary = "test", .order = 99,
                                      .nparams = 1, .params = toy_params,
                                      .state_bytes = sizeof(toy_state), .sees = toy_sees,
                                      .after = toy_after};

static void test_registry(void) {
  int n = grind_effect_count();
  CHECK(n >= 4);
  const char* expect[] = {"servo", "runout", "thermal", "unbalance", "wear", "droop",
                          "compliance", "grit", "mode"};
  for (size_t i = 0; i < sizeof expect / sizeof expect[0]; i++) CHECK(grind_effect_find(expect[i]) != NULL);
  CHECK(grind_effect_find("no-such-effect") == NULL);
  for (int i = 0; i < n; i++) {
    const grind_effect_desc* d = grind_effect_at(i);
    CHECK(d != NULL && grind_effect_find(d->name) == d);
    if (!d) continue;
    if (i > 0) {
      const grind_effect_desc* prev = grind_effect_at(i - 1);
      CHECK(prev->order < d->order || (prev->order == d->order && strcmp(prev->name, d->name) < 0));
    }
    CHECK(d->nparams >= 0 && d->nparams <= GRIND_EFFECT_MAX_PARAMS);
    CHECK((size_t)GRIND_LOOP_STATE_DOUBLES * sizeof(double) >= d->state_bytes);
    double keys[GRIND_EFFECT_MAX_PARAMS], si[GRIND_EFFECT_MAX_PARAMS];
    char err[256] = "";
    for (int k = 0; k < d->nparams; k++) keys[k] = d->params[k].dflt;
    CHECK_EQ_INT(grind_effect_params_si(d, keys, si, err, sizeof err), GRIND_OK);
    for (int k = 0; k < d->nparams; k++) CHECK(si[k] == keys[k] * d->params[k].to_si);
  }
  CHECK(grind_effect_at(n) == NULL && grind_effect_at(-1) == NULL);
  /* the servo before the wheel's effects: the axes' positions first */
  CHECK(grind_effect_find("servo")->order < grind_effect_find("unbalance")->order);
  /* the only structure hook is the extra mode's; the step's hooks are not its */
  for (int i = 0; i < n; i++) {
    const grind_effect_desc* d = grind_effect_at(i);
    CHECK((d->structure != NULL) == !strcmp(d->name, "mode"));
  }
  const grind_effect_desc* md = grind_effect_find("mode");
  CHECK(!md->sees && !md->force && !md->after && md->state_bytes == 0);

  const grind_effect_desc* ub = grind_effect_find("unbalance");
  double bad[3] = {-1, 14, 0}, si[3];
  char err[256] = "";
  CHECK_EQ_INT(grind_effect_params_si(ub, bad, si, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "effects.unbalance.eccentricity_um") && strstr(err, "-1") && strstr(err, ">= 0"));
  double nan3[3] = {80, NAN, 0};
  CHECK_EQ_INT(grind_effect_params_si(ub, nan3, si, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "wheel_mass_kg") != NULL);
}

static void test_parse(void) {
  const grind_effect_desc* d = NULL;
  double si[GRIND_EFFECT_MAX_PARAMS];
  char err[512] = "";
  /* 80.1 um = 0x1.4066666666666p+6 (printed by Python's float.hex()) */
  CHECK_EQ_INT(grind_effect_parse("unbalance  phase_deg=90 eccentricity_um=0x1.4066666666666p+6",
                                  &d, si, err, sizeof err), GRIND_OK);
  CHECK(d == grind_effect_find("unbalance"));
  CHECK(si[0] == 80.1 * 1e-6);                       /* the key value, then * 1e-6 */
  CHECK(si[1] == 14.0);                              /* the default mass */
  CHECK(si[2] == 90 * (M_PI / 180.0));
  CHECK_EQ_INT(grind_effect_parse("wobble x=1", &d, si, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "wobble") && strstr(err, "unbalance") && strstr(err, "servo"));
  CHECK_EQ_INT(grind_effect_parse("runout amplitude=2", &d, si, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "amplitude_um") && strstr(err, "phase_deg"));
  CHECK_EQ_INT(grind_effect_parse("runout amplitude_um=two", &d, si, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "effects.runout.amplitude_um") != NULL);
  CHECK_EQ_INT(grind_effect_parse("runout phase_deg=400", &d, si, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "400") && strstr(err, "<= 360"));
  CHECK_EQ_INT(grind_effect_parse("", &d, si, err, sizeof err), GRIND_EINVAL);
}

static void test_table(void) {
  grind_loop_model lm;
  char err[256] = "";
  CHECK_EQ_INT(grind_loop_model_init(&lm, &m, NULL, err, sizeof err), GRIND_OK);
  const grind_effect_desc* ro = grind_effect_find("runout");
  const double si[2] = {0, 0};
  for (int i = 0; i < GRIND_LOOP_MAX_EFFECTS; i++)
    CHECK_EQ_INT(grind_loop_add_effect(&lm, ro, si, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_loop_add_effect(&lm, ro, si, err, sizeof err), GRIND_ERANGE);
  CHECK(strstr(err, "runout") && strstr(err, "16"));
  CHECK_EQ_INT(lm.neffects, GRIND_LOOP_MAX_EFFECTS);

  grind_effect_desc big = toy;
  big.state_bytes = (GRIND_LOOP_STATE_DOUBLES + 1) * sizeof(double);
  CHECK_EQ_INT(grind_loop_model_init(&lm, &m, NULL, err, sizeof err), GRIND_OK);
  const double f[1] = {0.9};
  CHECK_EQ_INT(grind_loop_add_effect(&lm, &big, f, err, sizeof err), GRIND_ERANGE);
  CHECK(strstr(err, "does not fit") != NULL);
  const double inf[1] = {INFINITY};
  CHECK_EQ_INT(grind_loop_add_effect(&lm, &toy, inf, err, sizeof err), GRIND_EINVAL);
  CHECK_EQ_INT(lm.neffects, 0);
}

/* One split step with a fake process output: torque T, MRR q. */
static grind_seen split_step(const grind_loop_model* lm, grind_loop_data* ld, double omega,
                             double T, double q) {
  grind_pose cmd = {0, 0.01, -1e-5, omega};
  grind_seen seen;
  grind_loop_begin(lm, ld, &cmd, &seen);
  grind_output raw;
  memset(&raw, 0, sizeof raw);
  raw.torque_Nm = T;
  raw.mrr_m3_per_s = q;
  CHECK_EQ_INT(grind_loop_end(lm, ld, &raw), GRIND_OK);
  return seen;
}

static void test_load(void) {
  grind_loop_model lm;
  grind_loop_data ld;
  char err[256] = "";
  CHECK_EQ_INT(grind_loop_model_init(&lm, &m, NULL, err, sizeof err), GRIND_OK);
  const double f[1] = {0.9};
  CHECK_EQ_INT(grind_loop_add_effect(&lm, &toy, f, err, sizeof err), GRIND_OK);
  grind_loop_reset(&lm, &ld);
  const double w = 138.0, T = 4.5, q = 2e-7, dt = m.cfg.dt_s;
  grind_seen s = split_step(&lm, &ld, w, T, q);
  const toy_state* t = (const toy_state*)(ld.effect_state + lm.effects[0].state_offset);
  CHECK_CLOSE(s.pose.omega_rad_per_s, 0.9 * w, 1e-15);
  CHECK_CLOSE(t->omega_seen, 0.9 * w, 1e-15);
  CHECK_CLOSE(t->power_W, T * 0.9 * w, 1e-15);
  CHECK_CLOSE(t->removed_m3, q * dt, 1e-15);
  /* the wheel turned by the speed the process saw */
  CHECK_CLOSE(ld.wheel_angle_rad, m.cfg.wheel_spin * 0.9 * w * dt, 1e-15);
}

static void test_thermal(void) {
  grind_loop_model lm;
  grind_loop_data ld;
  char err[256] = "";
  CHECK_EQ_INT(grind_loop_model_init(&lm, &m, NULL, err, sizeof err), GRIND_OK);
  const grind_effect_desc* th = grind_effect_find("thermal");
  const double keys[2] = {3.0, 0.2}, g = 3e-9, tau = 0.2; /* um/kW -> m/W */
  double si[2];
  CHECK_EQ_INT(grind_effect_params_si(th, keys, si, err, sizeof err), GRIND_OK);
  CHECK_CLOSE(si[0], g, 1e-15);
  CHECK_EQ_INT(grind_loop_add_effect(&lm, th, si, err, sizeof err), GRIND_OK);
  grind_loop_reset(&lm, &ld);
  const double w = 138.4, T = 7.2, P = T * w, dt = m.cfg.dt_s;
  const int64_t n = (int64_t)(8 * tau / dt);
  double worst = 0;
  for (int64_t k = 0; k < n; k++) {
    grind_seen s = split_step(&lm, &ld, w, T, 0);
    /* at step k the process sees the growth of the k steps before it */
    double delta = g * P * -expm1(-(double)k * dt / tau);
    double e = fabs((-1e-5 - s.pose.z_m) - delta);
    if (e > worst) worst = e;
  }
  CHECK(worst < 1e-12 * g * P + 1e-18);
  if (!(worst < 1e-12 * g * P + 1e-18)) fprintf(stderr, "    worst %.3g of %.3g\n", worst, g * P);
  double final = ld.effect_state[lm.effects[0].state_offset];
  CHECK_CLOSE(final, g * P, 1e-3);          /* e^-8 of the way left */
  grind_loop_reset(&lm, &ld);
  CHECK(ld.effect_state[lm.effects[0].state_offset] == 0);
}

/* One effect from the registry at key values, in a fresh rigid loop. */
static void one_effect(grind_loop_model* lm, grind_loop_data* ld, const char* name,
                       const double* keys) {
  char err[256] = "";
  CHECK_EQ_INT(grind_loop_model_init(lm, &m, NULL, err, sizeof err), GRIND_OK);
  const grind_effect_desc* d = grind_effect_find(name);
  CHECK(d != NULL);
  double si[GRIND_EFFECT_MAX_PARAMS];
  CHECK_EQ_INT(grind_effect_params_si(d, keys, si, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_loop_add_effect(lm, d, si, err, sizeof err), GRIND_OK);
  grind_loop_reset(lm, ld);
}

static void test_wear(void) {
  grind_loop_model lm;
  grind_loop_data ld;
  const double G = 40.0, q = 3.3e-7, dt = m.cfg.dt_s; /* m^3/s removed */
  one_effect(&lm, &ld, "wear", &G);
  const double R = m.cfg.wheel_diameter_m / 2, b = m.cfg.wheel_width_m;
  double worst = 0;
  for (int k = 0; k < 5000; k++) {
    grind_seen s = split_step(&lm, &ld, 138.0, 0, q);
    double dR = (double)k * q * dt / (G * 2 * M_PI * R * b);
    double e = fabs((s.pose.z_m - -1e-5) - dR);
    if (e > worst) worst = e;
  }
  CHECK(worst < 1e-12 * 5000 * q * dt / (G * 2 * M_PI * R * b));
}

static void test_droop(void) {
  grind_loop_model lm;
  grind_loop_data ld;
  const double keys[2] = {3.0, 0.02};                    /* rpm per N m, kg m^2 */
  const double d = 3.0 * 2 * M_PI / 60, tau = 0.02 * d, w0 = 138.4, T = 16.0, dt = m.cfg.dt_s;
  one_effect(&lm, &ld, "droop", keys);
  const int64_t n = (int64_t)(10 * tau / dt);
  double worst = 0;
  grind_seen s;
  for (int64_t k = 0; k < n; k++) {
    s = split_step(&lm, &ld, w0, T, 0);
    double want = w0 - d * T * -expm1(-(double)k * dt / tau);
    double e = fabs(s.pose.omega_rad_per_s - want);
    if (e > worst) worst = e;
  }
  CHECK(worst < 1e-12 * w0);
  CHECK_CLOSE(s.pose.omega_rad_per_s, w0 - d * T, 1e-4);  /* settled: e^-10 left */
  /* the unbalance after the droop spins at the actual speed */
  char err[256];
  const grind_effect_desc* ub = grind_effect_find("unbalance");
  double ub_si[3];
  const double ub_keys[3] = {80, 14, 0};
  CHECK_EQ_INT(grind_effect_params_si(ub, ub_keys, ub_si, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_loop_add_effect(&lm, ub, ub_si, err, sizeof err), GRIND_OK);
  grind_pose cmd = {0, 0.01, -1e-5, w0};
  grind_loop_begin(&lm, &ld, &cmd, &s);
  double f = hypot(ld.u_effects[0], ld.u_effects[1]), w = s.pose.omega_rad_per_s;
  CHECK(w < w0 - 0.99 * d * T);
  CHECK_CLOSE(f, 14 * 80e-6 * w * w, 1e-12);
}

static void test_compliance(void) {
  const double L = m.cfg.workpiece_length_m, k = 25e6;
  for (int prof = 0; prof < 2; prof++) {
    grind_loop_model lm;
    grind_loop_data ld;
    const double keys[2] = {25.0, prof};
    one_effect(&lm, &ld, "compliance", keys);
    const double ys[] = {-0.3 * L, 0, 0.2 * L, 0.5 * L, 0.9 * L, L, 1.4 * L};
    for (size_t i = 0; i < sizeof ys / sizeof ys[0]; i++) {
      grind_pose cmd = {0, ys[i], -1e-5, 138.0};
      grind_seen s;
      grind_loop_begin(&lm, &ld, &cmd, &s);
      double u = (ys[i] - L / 2) / (L / 2);
      u = u > 1 ? 1 : u < -1 ? -1 : u;
      double want = (prof ? u * u : 1 - u * u) / k;
      CHECK_NEAR(s.compliance_m_per_N, want, 1e-15 / k);
    }
  }
  const grind_effect_desc* d = NULL;
  double si[GRIND_EFFECT_MAX_PARAMS];
  char err[256] = "";
  CHECK_EQ_INT(grind_effect_parse("compliance profile=ends", &d, si, err, sizeof err), GRIND_OK);
  CHECK(si[1] == 1 && si[0] == 30e6);
  CHECK_EQ_INT(grind_effect_parse("compliance profile=0x1.8p+0", &d, si, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "middle|ends") != NULL);
}

int main(void) {
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  char err[256];
  if (grind_model_make(&c, &m, err, sizeof err) < 0) {
    fprintf(stderr, "%s\n", err);
    return 1;
  }
  test_registry();
  test_parse();
  test_table();
  test_load();
  test_thermal();
  test_wear();
  test_droop();
  test_compliance();
  return check_status();
}
