/*
 * test_mode.c -- the extra structural mode (effects/mode.c) and the loop's structure hook
 * (grind_loop_make_structure), against closed forms.
 *
 * example:   a 30 N/um machine (one Z mode, 100 Hz, zeta 0.05) with a mode of 173.57 Hz,
 *            zeta 0.019, 88.34 N/um: the main mode is stiffened to
 *            1 / (1/30 - 1/88.34) = 45.43 N/um; the structure the loop makes has the
 *            machine's static compliance to 1e-12 (relative) and 2 states more; its FRF is
 *            the closed-form sum of the two modes at several frequencies.
 * general:   the paper-like machine of examples/machine_paper.toml (two oblique mass modes,
 *            a residual D): G_zz and G_yy unchanged to 1e-12, G_yz scaled by sqrt(factor);
 *            at every frequency H' = S H S + the extra mode, S = diag(1, sqrt(factor)), H
 *            the original machine's FRF (grind_dyn_frf of the unchanged spec) and factor =
 *            (G_zz - 1/k) / G_zz.
 * steady:    a cut on the example machine with and without the mode: the same steady force
 *            (the static compliance sets it), within the transient left at the averaging
 *            window's start by the slowest open-loop mode's decay e^{-zeta w t} (the
 *            process only adds damping), times the force itself.
 * refusals:  a rigid machine, a dense and a sparse machine, a mode softer than the whole
 *            machine (1/k >= G_zz), each with its message; nothing is made; a machine
 *            the library refuses anyway is said at its mode's line, as without the effect;
 *            the loop's structure without structure effects is grind_dyn_make's own (bit
 *            for bit).
 */
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "grind/dynamics.h"
#include "grind/loop.h"
#include "grind/runconf.h"

static char err[512];

#define CHECK_MSG(needle) \
  do { \
    CHECK(strstr(err, needle) != NULL); \
    if (!strstr(err, needle)) fprintf(stderr, "    wanted '%s' in: %s\n", needle, err); \
  } while (0)

static double w_of(double f) { return 2 * M_PI * f; }

/* A mass mode of stiffness k (N/m) at f along dir. */
static grind_dyn_mode mass_mode(int body, double f, double zeta, double k, double dy, double dz) {
  grind_dyn_mode m = {body, GRIND_DYN_MODE_MASS, f, zeta, k / (w_of(f) * w_of(f)), {dy, dz},
                      {0, 0, 0, 0}};
  return m;
}

static grind_dyn_spec modal(const grind_dyn_mode* modes, int n, const double D[4]) {
  grind_dyn_spec s;
  grind_dyn_spec_init(&s);
  s.kind = GRIND_DYN_MODAL;
  s.nmodes = n;
  s.modes = modes;
  if (D) memcpy(s.D, D, sizeof s.D);
  return s;
}

/* The effect's SI parameters from key values (f_Hz, zeta, k_N_per_um). */
static void mode_params(double f, double zeta, double k_um, double si[3]) {
  const grind_effect_desc* d = grind_effect_find("mode");
  const double keys[3] = {f, zeta, k_um};
  CHECK(d != NULL);
  CHECK_EQ_INT(grind_effect_params_si(d, keys, si, err, sizeof err), GRIND_OK);
}

/* A rigid loop of model m with the mode effect registered. */
static void loop_with_mode(grind_loop_model* lm, const grind_model* m, const double si[3]) {
  CHECK_EQ_INT(grind_loop_model_init(lm, m, NULL, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_loop_add_effect(lm, grind_effect_find("mode"), si, err, sizeof err),
               GRIND_OK);
}

/* The modes the hook makes of spec (room for them in out, n of them). */
static int hooked(const grind_dyn_spec* spec, const double si[3], grind_dyn_spec* out,
                  grind_dyn_mode* room, int room_n) {
  *out = *spec;
  memcpy(room, spec->modes, (size_t)spec->nmodes * sizeof *room);
  out->modes = room;
  return grind_effect_find("mode")->structure(si, out, room, room_n, err, sizeof err);
}

static grind_model model_for(double dt) {
  grind_config c;
  grind_config_default(&c);
  c.dt_s = dt;
  grind_model m;
  if (grind_model_make(&c, &m, err, sizeof err) < 0) fprintf(stderr, "%s\n", err);
  return m;
}

static void test_example(void) {
  const double k0 = 30e6, f0 = 100, z0 = 0.05, f1 = 173.57, z1 = 0.019, k1 = 88.34e6;
  grind_dyn_mode machine = mass_mode(GRIND_DYN_WHEEL, f0, z0, k0, 0, 1);
  grind_dyn_spec spec = modal(&machine, 1, NULL);
  double si[3];
  mode_params(f1, z1, 88.34, si);
  grind_dyn_spec out;
  grind_dyn_mode room[1 + GRIND_EFFECT_STRUCTURE_MODES];
  CHECK_EQ_INT(hooked(&spec, si, &out, room, 1 + GRIND_EFFECT_STRUCTURE_MODES), GRIND_OK);
  CHECK_EQ_INT(out.nmodes, 2);
  /* the main mode, stiffened: 1 / (1/k0 - 1/k1), 45.43 N/um as the brief's figure says */
  const double w0 = w_of(f0), w1 = w_of(f1);
  const double k_main = room[0].mass_kg * w0 * w0, want = 1.0 / (1.0 / k0 - 1.0 / k1);
  CHECK_CLOSE(k_main, want, 1e-12);
  CHECK_NEAR(k_main * 1e-6, 45.43, 0.005);
  CHECK(room[0].f_hz == f0 && room[0].zeta == z0 && room[0].dir[0] == 0 && room[0].dir[1] == 1);
  /* the extra mode: along Z, m = k / w^2 */
  CHECK(room[1].kind == GRIND_DYN_MODE_MASS && room[1].dir[0] == 0 && room[1].dir[1] == 1);
  CHECK(room[1].f_hz == f1 && room[1].zeta == z1);
  CHECK_CLOSE(room[1].mass_kg * w1 * w1, k1, 1e-12);

  /* the loop's structure: static compliance 1/k0 kept, two states more */
  const grind_model m = model_for(1.2e-4);
  static grind_loop_model lm;
  loop_with_mode(&lm, &m, si);
  grind_dyn* dyn = NULL;
  CHECK_EQ_INT(grind_loop_make_structure(&lm, &spec, GRIND_DYN_ZOH, &dyn, err, sizeof err),
               GRIND_OK);
  CHECK(dyn != NULL && lm.dyn == dyn);
  if (!dyn) return;
  grind_dyn_info info;
  grind_dyn_get_info(dyn, &info);
  CHECK_EQ_INT(info.nstates, 4);
  CHECK_CLOSE(info.static_compliance[3], 1.0 / k0, 1e-12);
  CHECK(info.static_compliance[0] == 0 && info.static_compliance[1] == 0);
  grind_dyn_free(dyn);

  /* the FRF of the stiffened structure: the sum of the two modes, in closed form */
  const double fs[] = {0, 20, 100, 140, 173.57, 250, 900};
  const int nf = (int)(sizeof fs / sizeof fs[0]);
  double Hr[4 * 7], Hi[4 * 7];
  CHECK_EQ_INT(grind_dyn_frf(&out, nf, fs, Hr, Hi, err, sizeof err), GRIND_OK);
  for (int q = 0; q < nf; q++) {
    const double w = w_of(fs[q]);
    /* (1/m) / (w_r^2 - w^2 + 2 j zeta w_r w), with 1/m = w_r^2 / k_r */
    double re = 0, im = 0;
    const double kr[2] = {want, k1}, wr[2] = {w0, w1}, zr[2] = {z0, z1};
    for (int r = 0; r < 2; r++) {
      const double a = wr[r] * wr[r] - w * w, b = 2 * zr[r] * wr[r] * w;
      const double g = wr[r] * wr[r] / kr[r] / (a * a + b * b);
      re += g * a;
      im -= g * b;
    }
    const double mag = hypot(re, im);
    CHECK_NEAR(Hr[4 * q + 3], re, 1e-10 * mag);
    CHECK_NEAR(Hi[4 * q + 3], im, 1e-10 * mag);
    CHECK(Hr[4 * q + 0] == 0 && Hr[4 * q + 1] == 0 && Hi[4 * q + 2] == 0);
  }
}

/* examples/machine_paper.toml's machine: two oblique modes (stiffness along dir) and D. */
static void paper_machine(grind_dyn_mode modes[2], double D[4]) {
  const double n1 = hypot(0.25, 0.97), n2 = hypot(-0.2, 0.98);
  modes[0] = mass_mode(GRIND_DYN_WHEEL, 85, 0.04, 62.514e6, 0.25 / n1, 0.97 / n1);
  modes[1] = mass_mode(GRIND_DYN_WORKPIECE, 160, 0.06, 96.002e6, -0.2 / n2, 0.98 / n2);
  const double d[4] = {0.010e-6, 0, 0, 0.0083333333e-6};
  memcpy(D, d, sizeof d);
}

static void test_general(void) {
  grind_dyn_mode modes[2];
  double D[4];
  paper_machine(modes, D);
  grind_dyn_spec spec = modal(modes, 2, D);
  double G[4];
  CHECK_EQ_INT(grind_dyn_static_compliance(&spec, G, err, sizeof err), GRIND_OK);
  CHECK_CLOSE(1.0 / G[3], 30e6, 1e-4);         /* the file's 30 N/um */
  const double f1 = 210, z1 = 0.03, k1 = 75e6;
  const double factor = (G[3] - 1.0 / k1) / G[3], r = sqrt(factor);
  double si[3];
  mode_params(f1, z1, 75, si);
  grind_dyn_spec out;
  grind_dyn_mode room[2 + GRIND_EFFECT_STRUCTURE_MODES];
  CHECK_EQ_INT(hooked(&spec, si, &out, room, 2 + GRIND_EFFECT_STRUCTURE_MODES), GRIND_OK);
  CHECK_EQ_INT(out.nmodes, 3);
  double G2[4];
  CHECK_EQ_INT(grind_dyn_static_compliance(&out, G2, err, sizeof err), GRIND_OK);
  CHECK_CLOSE(G2[3], G[3], 1e-12);
  CHECK_CLOSE(G2[0], G[0], 1e-12);
  CHECK_CLOSE(G2[1], r * G[1], 1e-12);
  CHECK_CLOSE(G2[2], r * G[2], 1e-12);
  /* the realised structure too (grind_runconf_loop's path: the run configuration) */
  char text[2048];
  int len = snprintf(text, sizeof text,
                     "cfg.dt_s = 1.2e-4\nmachine.kind = modal\nmachine.method = 1\n"
                     "machine.D = %a 0 0 %a\n"
                     "mode = 0 0 85 0.04 %a %a %a 0 0 0 0\n"
                     "mode = 1 0 160 0.06 %a %a %a 0 0 0 0\n"
                     "effect = mode f_Hz=210 zeta=0.03 k_N_per_um=75\n",
                     D[0], D[3], modes[0].mass_kg, modes[0].dir[0], modes[0].dir[1],
                     modes[1].mass_kg, modes[1].dir[0], modes[1].dir[1]);
  grind_runconf c;
  grind_model m;
  static grind_loop_model lm;
  grind_dyn* dyn = NULL;
  CHECK_EQ_INT(grind_runconf_parse(&c, text, (size_t)len, "m.conf", err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_runconf_model(&c, &m, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_runconf_loop(&c, &m, &lm, &dyn, err, sizeof err), GRIND_OK);
  CHECK(dyn != NULL && lm.dyn == dyn && lm.neffects == 1);
  if (dyn) {
    grind_dyn_info info;
    grind_dyn_get_info(dyn, &info);
    CHECK_EQ_INT(info.nstates, 6);
    CHECK_CLOSE(info.static_compliance[3], G[3], 1e-12);
    CHECK_CLOSE(info.static_compliance[0], G[0], 1e-12);
    CHECK_CLOSE(lm.D[3], factor * D[3], 1e-15);  /* the residual stiffened, the loop's D */
  }
  grind_dyn_free(dyn);
  grind_runconf_free(&c);

  /* H' = S H S + the extra mode, H the original machine's own FRF */
  const double fs[] = {0, 40, 85, 120, 160, 210, 400, 2000};
  const int nf = (int)(sizeof fs / sizeof fs[0]);
  double Hr[4 * 8], Hi[4 * 8], Ar[4 * 8], Ai[4 * 8];
  CHECK_EQ_INT(grind_dyn_frf(&spec, nf, fs, Hr, Hi, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_dyn_frf(&out, nf, fs, Ar, Ai, err, sizeof err), GRIND_OK);
  const double s[2] = {1, r}, w1 = w_of(f1);
  for (int q = 0; q < nf; q++) {
    const double w = w_of(fs[q]), a = w1 * w1 - w * w, b = 2 * z1 * w1 * w;
    const double g = w1 * w1 / k1 / (a * a + b * b);
    for (int e = 0; e < 4; e++) {
      double re = s[e / 2] * s[e % 2] * Hr[4 * q + e], im = s[e / 2] * s[e % 2] * Hi[4 * q + e];
      if (e == 3) {
        re += g * a;
        im -= g * b;
      }
      const double mag = hypot(Hr[4 * q + 3], Hi[4 * q + 3]) + hypot(g * a, g * b);
      CHECK_NEAR(Ar[4 * q + e], re, 1e-10 * mag);
      CHECK_NEAR(Ai[4 * q + e], im, 1e-10 * mag);
    }
  }
}

/* Mean raw Fn over y in [y0, y1] of a +Y pass through the loop. */
static double steady_fn(const grind_loop_model* lm, grind_state* s, const grind_pass* p,
                        double y0, double y1) {
  grind_loop_data ld;
  grind_loop_reset(lm, &ld);
  grind_state_reset(lm->model, s);
  const int64_t n = grind_pass_steps(lm->model, p);
  double sum = 0;
  int64_t cnt = 0;
  for (int64_t k = 0; k < n; k++) {
    grind_pose cmd;
    grind_pass_pose(lm->model, p, k, &cmd);
    CHECK_EQ_INT(grind_loop_step(lm, &ld, s, &cmd), GRIND_OK);
    if (cmd.y_m >= y0 && cmd.y_m <= y1) {
      sum += s->raw.fn_N;
      cnt++;
    }
  }
  return cnt ? sum / (double)cnt : NAN;
}

static void test_steady(void) {
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  c.workpiece_length_m = 0.100;
  grind_model m;
  grind_state* s;
  if (fixture_make(&c, &m, &s)) {
    CHECK(0);
    return;
  }
  const double k0 = 30e6, f0 = 100, z0 = 0.05, f1 = 173.57, z1 = 0.019;
  grind_dyn_mode machine = mass_mode(GRIND_DYN_WHEEL, f0, z0, k0, 0, 1);
  grind_dyn_spec spec = modal(&machine, 1, NULL);
  static grind_loop_model plain, with;
  grind_dyn *d0 = NULL, *d1 = NULL;
  CHECK_EQ_INT(grind_dyn_make(&spec, c.dt_s, GRIND_DYN_ZOH, &d0, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_loop_model_init(&plain, &m, d0, err, sizeof err), GRIND_OK);
  double si[3];
  mode_params(f1, z1, 88.34, si);
  loop_with_mode(&with, &m, si);
  CHECK_EQ_INT(grind_loop_make_structure(&with, &spec, GRIND_DYN_ZOH, &d1, err, sizeof err),
               GRIND_OK);
  if (!d0 || !d1) return;
  grind_pass p = fixture_pass(&kc);
  /* The window: the workpiece's second half, its last 10 mm aside.  The transient of the
   * entry (the wheel is fully engaged within its contact length, ~2 mm: counted as 4 mm)
   * decays at least as fast as the slowest open-loop mode, e^{-zeta w t} (the cut adds
   * damping); from then to the window's start the table moves 46 mm in t0. */
  const double y0 = 0.050, y1 = 0.090;
  const double t0 = (y0 - 0.004) / fixture_vw(&kc);
  const double slow = fmin(z0 * w_of(f0), z1 * w_of(f1));
  const double settle = exp(-slow * t0);
  const double fa = steady_fn(&plain, s, &p, y0, y1), fb = steady_fn(&with, s, &p, y0, y1);
  CHECK(fa > 10);
  CHECK(settle < 2e-5);   /* the window starts 11 time constants after the entry */
  CHECK_NEAR(fb, fa, settle * fa + 1e-9 * fa);
  fprintf(stderr, "  steady Fn: %.9g N without, %.9g N with the mode (tolerance %.3g N)\n", fa,
          fb, settle * fa);
  grind_dyn_free(d0);
  grind_dyn_free(d1);
  grind_state_free(s);
}

static void test_refusals(void) {
  const grind_model m = model_for(1.2e-4);
  static grind_loop_model lm;
  double si[3];
  grind_dyn* dyn = (grind_dyn*)&lm;
  /* rigid */
  mode_params(170, 0.02, 90, si);
  loop_with_mode(&lm, &m, si);
  CHECK_EQ_INT(grind_loop_make_structure(&lm, NULL, GRIND_DYN_ZOH, &dyn, err, sizeof err),
               GRIND_EINVAL);
  CHECK(dyn == NULL && lm.dyn == NULL);
  CHECK_MSG("effects.mode");
  CHECK_MSG("rigid");
  CHECK_MSG("machine file");
  /* softer than the whole machine: 1/k >= G_zz (30 N/um) */
  grind_dyn_mode machine = mass_mode(GRIND_DYN_WHEEL, 100, 0.05, 30e6, 0, 1);
  grind_dyn_spec spec = modal(&machine, 1, NULL);
  const double soft[] = {20, 30};
  for (int i = 0; i < 2; i++) {
    mode_params(170, 0.02, soft[i], si);
    loop_with_mode(&lm, &m, si);
    dyn = (grind_dyn*)&lm;
    CHECK_EQ_INT(grind_loop_make_structure(&lm, &spec, GRIND_DYN_ZOH, &dyn, err, sizeof err),
                 GRIND_EINVAL);
    CHECK(dyn == NULL && lm.dyn == NULL);
    CHECK_MSG("effects.mode.k_N_per_um = ");
    CHECK_MSG(i ? "= 30:" : "= 20:");
    CHECK_MSG("allowed is k_N_per_um > 30");
  }
  /* dense and sparse state-space machines */
  const double A[4] = {-1, 0, 0, -2}, B[4] = {1, 0, 0, 1}, C[4] = {1, 0, 0, 1};
  grind_dyn_spec dense;
  grind_dyn_spec_init(&dense);
  dense.kind = GRIND_DYN_DENSE;
  dense.A = (grind_dyn_matrix){2, 2, A};
  dense.B = (grind_dyn_matrix){2, 2, B};
  dense.C = (grind_dyn_matrix){2, 2, C};
  mode_params(170, 0.02, 90, si);
  loop_with_mode(&lm, &m, si);
  CHECK_EQ_INT(grind_loop_make_structure(&lm, &dense, GRIND_DYN_ZOH, &dyn, err, sizeof err),
               GRIND_EINVAL);
  CHECK(dyn == NULL);
  CHECK_MSG("effects.mode: the machine is a dense state-space model");
  CHECK_MSG("allowed: a modal machine file");
  const int rowptr[3] = {0, 1, 2}, colind[2] = {0, 1};
  const double vals[2] = {-1, -2};
  grind_dyn_spec sparse = dense;
  sparse.kind = GRIND_DYN_SPARSE;
  sparse.A_csr = (grind_dyn_csr){2, 2, rowptr, colind, vals};
  CHECK_EQ_INT(grind_loop_make_structure(&lm, &sparse, GRIND_DYN_ZOH, &dyn, err, sizeof err),
               GRIND_EINVAL);
  CHECK_MSG("sparse state-space model");

  /* through the run configuration: the refusal at the effect's line */
  const char* text = "machine.kind = none\neffect = mode\n";
  grind_runconf c;
  CHECK_EQ_INT(grind_runconf_parse(&c, text, strlen(text), "r.conf", err, sizeof err), GRIND_OK);
  dyn = (grind_dyn*)&lm;
  CHECK_EQ_INT(grind_runconf_loop(&c, &m, &lm, &dyn, err, sizeof err), GRIND_EINVAL);
  CHECK(dyn == NULL);
  CHECK_MSG("r.conf:2: effect = 'mode'");
  CHECK_MSG("machine file");
  grind_runconf_free(&c);
  /* a machine refused anyway: said at its mode's line, as without the effect */
  const char* bad = "machine.kind = modal\nmachine.D = 0 0 0 0\n"
                    "mode = 0 0 100 -0.05 76 0 1 0 0 0 0\neffect = mode\n";
  CHECK_EQ_INT(grind_runconf_parse(&c, bad, strlen(bad), "r.conf", err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_runconf_loop(&c, &m, &lm, &dyn, err, sizeof err), GRIND_EINVAL);
  CHECK(dyn == NULL);
  CHECK_MSG("r.conf:3: mode 0 (wheel): zeta = -0.05");
  grind_runconf_free(&c);

  /* without structure effects the loop's structure is grind_dyn_make's, bit for bit */
  CHECK_EQ_INT(grind_loop_model_init(&lm, &m, NULL, err, sizeof err), GRIND_OK);
  grind_dyn *a = NULL, *b = NULL;
  CHECK_EQ_INT(grind_loop_make_structure(&lm, &spec, GRIND_DYN_ZOH, &a, err, sizeof err),
               GRIND_OK);
  CHECK_EQ_INT(grind_dyn_make(&spec, m.cfg.dt_s, GRIND_DYN_ZOH, &b, err, sizeof err), GRIND_OK);
  if (a && b) {
    const double u[2] = {-40, 120};
    double ya[2], yb[2];
    for (int k = 0; k < 50; k++) {
      grind_dyn_advance(a, u);
      grind_dyn_advance(b, u);
    }
    grind_dyn_output(a, u, ya);
    grind_dyn_output(b, u, yb);
    CHECK(memcmp(ya, yb, sizeof ya) == 0 && ya[1] != 0);
    CHECK(memcmp(lm.D, (double[4]){0, 0, 0, 0}, sizeof lm.D) == 0);
  }
  grind_dyn_free(a);
  grind_dyn_free(b);
  CHECK_EQ_INT(grind_loop_make_structure(&lm, NULL, GRIND_DYN_ZOH, &a, err, sizeof err),
               GRIND_OK);
  CHECK(a == NULL && lm.dyn == NULL);   /* rigid stays rigid */
}

int main(void) {
  test_example();
  test_general();
  test_steady();
  test_refusals();
  return check_status();
}
