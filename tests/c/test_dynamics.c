/*
 * test_dynamics.c -- the machine dynamics (grind/dynamics.h) against closed-form answers.
 *
 * Every expected value is analytic: the damped single-degree-of-freedom oscillator's free
 * and step responses, its receptance |H(jw)| = 1/sqrt((k - m w^2)^2 + (c w)^2) and phase,
 * the modal sum H(jw) = sum_r R_r / (w_r^2 - w^2 + 2 j zeta_r w_r w) + D, the static
 * compliance sum_r R_r / w_r^2 + D, and the series springs of the chain.  The
 * comparisons that are not analytic are CVODE/KLU and the fixed-step ARKODE against the
 * exact zero-order hold on the same model (for ARKODE with a tolerance derived from the
 * method's order and error constant, and its order measured).  One executable, one ctest
 * per case (argv[1]); checks keep going and the run fails at the end if any failed.  The
 * harness is local (tests/c/check.h is another module's).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "grind/dynamics.h"

/* ---- harness ---------------------------------------------------------------------- */

#include "checkf.h"

static char err[512];

/* ---- models ----------------------------------------------------------------------- */

#define TWO_PI 6.283185307179586476925286766559

/* The single-degree-of-freedom machine: the paper's static stiffness, 30 N/um, in Z. */
static const double M1 = 10.0, K1 = 3e7, ZETA1 = 0.03;
static double w1(void) { return sqrt(K1 / M1); }
static double c1(void) { return 2 * ZETA1 * sqrt(K1 * M1); }

static grind_dyn_mode sdof_mode(void) {
  grind_dyn_mode md = {0};
  md.body = GRIND_DYN_WHEEL;
  md.kind = GRIND_DYN_MODE_MASS;
  md.f_hz = w1() / TWO_PI;
  md.zeta = ZETA1;
  md.mass_kg = M1;
  md.dir[0] = 0;
  md.dir[1] = 1;
  return md;
}

/* The same oscillator as dense matrices: x = [z, z'], u = [Fy, Fz], y = [0, z]. */
static double sdof_A[4], sdof_B[4], sdof_C[4];
static void sdof_dense(grind_dyn_spec* s) {
  const double A[4] = {0, 1, -K1 / M1, -c1() / M1};
  const double B[4] = {0, 0, 0, 1 / M1};
  const double C[4] = {0, 0, 1, 0};
  memcpy(sdof_A, A, sizeof A);
  memcpy(sdof_B, B, sizeof B);
  memcpy(sdof_C, C, sizeof C);
  grind_dyn_spec_init(s);
  s->kind = GRIND_DYN_DENSE;
  s->A = (grind_dyn_matrix){2, 2, sdof_A};
  s->B = (grind_dyn_matrix){2, 2, sdof_B};
  s->C = (grind_dyn_matrix){2, 2, sdof_C};
}

/* Two modes with cross terms: a wheel mode at 30 degrees from Y and a workpiece mode given
 * by a full-rank residue, plus a residual compliance. */
static grind_dyn_mode two_modes[2];
static void two_mode_spec(grind_dyn_spec* s) {
  grind_dyn_mode a = {0}, b = {0};
  a.body = GRIND_DYN_WHEEL;
  a.kind = GRIND_DYN_MODE_MASS;
  a.f_hz = 120;
  a.zeta = 0.05;
  a.mass_kg = 40;
  a.dir[0] = cos(M_PI / 6);
  a.dir[1] = sin(M_PI / 6);
  b.body = GRIND_DYN_WORKPIECE;
  b.kind = GRIND_DYN_MODE_RESIDUE;
  b.f_hz = 310;
  b.zeta = 0.04;
  b.residue[0] = 0.010;   /* m/N (rad/s)^2: static 0.010 / (2 pi 310)^2 = 2.6e-9 m/N */
  b.residue[1] = 0.006;
  b.residue[2] = 0.006;
  b.residue[3] = 0.030;
  two_modes[0] = a;
  two_modes[1] = b;
  grind_dyn_spec_init(s);
  s->kind = GRIND_DYN_MODAL;
  s->nmodes = 2;
  s->modes = two_modes;
  s->D[0] = 2e-9;
  s->D[1] = 0.5e-9;
  s->D[2] = 0.5e-9;
  s->D[3] = 4e-9;
}

/* Residue of a mode (mass modes: dir dir^T / m). */
static void mode_residue(const grind_dyn_mode* md, double R[4]) {
  if (md->kind == GRIND_DYN_MODE_MASS) {
    R[0] = md->dir[0] * md->dir[0] / md->mass_kg;
    R[1] = R[2] = md->dir[0] * md->dir[1] / md->mass_kg;
    R[3] = md->dir[1] * md->dir[1] / md->mass_kg;
  } else {
    memcpy(R, md->residue, 4 * sizeof(double));
  }
}

/* The closed-form modal sum at frequency f. */
static void modal_frf(const grind_dyn_spec* s, double f, double Hr[4], double Hi[4]) {
  const double w = TWO_PI * f;
  for (int e = 0; e < 4; e++) {
    Hr[e] = s->D[e];
    Hi[e] = 0;
  }
  for (int r = 0; r < s->nmodes; r++) {
    const double wr = TWO_PI * s->modes[r].f_hz, z = s->modes[r].zeta;
    double R[4];
    mode_residue(&s->modes[r], R);
    const double re = wr * wr - w * w, im = 2 * z * wr * w, den = re * re + im * im;
    for (int e = 0; e < 4; e++) {
      Hr[e] += R[e] * re / den;    /* R / (re + j im) = R (re - j im) / den */
      Hi[e] += -R[e] * im / den;
    }
  }
}

static grind_dyn_chain test_chain(int nodes) {
  grind_dyn_chain c = {0};
  c.nodes = nodes;
  c.node_mass_kg = 2.0;
  /* link stiffness scaled so that the tip sees about 30 N/um in Z whatever the length */
  c.link_stiffness_N_per_m[0] = nodes * 2.0e7;
  c.link_stiffness_N_per_m[1] = nodes * 0.5e7;
  c.link_stiffness_N_per_m[2] = nodes * 0.5e7;
  c.link_stiffness_N_per_m[3] = nodes * 3.0e7;
  c.alpha_s = 1e-5;
  c.beta_per_s = 5;
  c.D[0] = 1e-9;
  c.D[3] = 2e-9;
  return c;
}

static grind_dyn* make_or_die(const grind_dyn_spec* s, double dt, int method) {
  grind_dyn* d = NULL;
  int rc = grind_dyn_make(s, dt, method, &d, err, sizeof err);
  if (rc || !d) {
    fprintf(stderr, "grind_dyn_make (%s) failed: %d %s\n", grind_dyn_method_name(method), rc,
            err);
    exit(1);
  }
  return d;
}

/* ---- SDOF closed forms --------------------------------------------------------------- */

/* Free response from z(0) = z0, z'(0) = 0. */
static double sdof_free(double t, double z0) {
  const double w = w1(), wd = w * sqrt(1 - ZETA1 * ZETA1), s = ZETA1 * w;
  return exp(-s * t) * z0 * (cos(wd * t) + s / wd * sin(wd * t));
}

/* Response to a force F applied at t = 0 from rest. */
static double sdof_step(double t, double F) {
  const double w = w1(), wd = w * sqrt(1 - ZETA1 * ZETA1), s = ZETA1 * w;
  return F / K1 * (1 - exp(-s * t) * (cos(wd * t) + s / wd * sin(wd * t)));
}

/* ---- cases -------------------------------------------------------------------------- */

static void free_response(int method, const char* kind) {
  grind_dyn_spec s;
  grind_dyn_mode md = sdof_mode();
  if (!strcmp(kind, "dense")) {
    sdof_dense(&s);
  } else {
    grind_dyn_spec_init(&s);
    s.nmodes = 1;
    s.modes = &md;
  }
  const double dt = 1e-5, z0 = 1e-5;
  grind_dyn* d = make_or_die(&s, dt, method);
  CHECK(grind_dyn_nstates(d) == 2, "nstates %d", grind_dyn_nstates(d));
  const double x0[2] = {z0, 0};   /* both layouts: [z, z'] */
  CHECK(grind_dyn_set_state(d, x0) == 0, "set_state");
  const double u[2] = {0, 0};
  double worst = 0, worst_y = 0;
  for (int k = 0; k <= 10000; k++) {   /* 0.1 s, 27 periods */
    double y[2];
    grind_dyn_output_free(d, y);
    worst = fmax(worst, fabs(y[1] - sdof_free(k * dt, z0)));
    worst_y = fmax(worst_y, fabs(y[0]));
    CHECK(grind_dyn_advance(d, u) == 0, "advance %d", k);
  }
  printf("free response (%s, %s): max error %.3g of the peak\n", kind,
         grind_dyn_method_name(method), worst / z0);
  CHECK_REL(worst, 0, z0, 1e-3, "free response error");
  CHECK(worst_y == 0, "a Z mode moved Y by %g", worst_y);
  grind_dyn_free(d);
}

static void step_response(int method, const char* kind) {
  grind_dyn_spec s;
  grind_dyn_mode md = sdof_mode();
  if (!strcmp(kind, "dense")) {
    sdof_dense(&s);
  } else {
    grind_dyn_spec_init(&s);
    s.nmodes = 1;
    s.modes = &md;
  }
  /* The process step: ZOH is exact for a held force at any dt. */
  const double dt = 1.2e-4, F = 300;
  const double peak = F / K1 * (1 + exp(-ZETA1 * M_PI / sqrt(1 - ZETA1 * ZETA1)));
  grind_dyn* d = make_or_die(&s, dt, method);
  const double u[2] = {0, F};
  double worst = 0;
  for (int k = 0; k <= 2000; k++) {   /* 0.24 s */
    double y[2];
    grind_dyn_output_free(d, y);
    worst = fmax(worst, fabs(y[1] - sdof_step(k * dt, F)));
    CHECK(grind_dyn_advance(d, u) == 0, "advance %d", k);
  }
  printf("step response (%s, %s): max error %.3g of the peak\n", kind,
         grind_dyn_method_name(method), worst / peak);
  CHECK_REL(worst, 0, peak, 1e-3, "step response error");
  grind_dyn_free(d);
}

/* Fits y_k = a sin(w t_k) + b cos(w t_k) + c by least squares (3x3 normal equations). */
static void fit_sine(const double* t, const double* y, int n, double w, double* a, double* b) {
  double N[3][4] = {{0}};
  for (int k = 0; k < n; k++) {
    const double f[3] = {sin(w * t[k]), cos(w * t[k]), 1};
    for (int i = 0; i < 3; i++) {
      for (int j = 0; j < 3; j++) N[i][j] += f[i] * f[j];
      N[i][3] += f[i] * y[k];
    }
  }
  for (int p = 0; p < 3; p++)   /* Gauss-Jordan; N is well conditioned over whole periods */
    for (int i = 0; i < 3; i++) {
      if (i == p) continue;
      const double r = N[i][p] / N[p][p];
      for (int j = 0; j < 4; j++) N[i][j] -= r * N[p][j];
    }
  *a = N[0][3] / N[0][0];
  *b = N[1][3] / N[1][1];
}

/* Drives input `in` with F sin(w t) held over each step at its midpoint value, lets
 * transients decay for `settle_s`, and fits the free output C x_k of both outputs over
 * `periods` whole periods.  The held staircase sampled at the midpoints has no phase lag;
 * its fundamental is F sinc(w dt/2) sin(w t) (sinc = 1 - 4e-5 at 200 samples per period),
 * which is divided out: that is the zero-order hold's own, exactly known, effect.  The
 * feedthrough responds to the force at the sampling instant, so H = fit / (F sinc) + D. */
static void measure_frf(const grind_dyn_spec* s, int method, double f, int in, double settle_s,
                        int periods, double Hr[2], double Hi[2]) {
  const int P = 200;
  const double w = TWO_PI * f, dt = 1.0 / (f * P), F = 100;
  const double sinc = sin(0.5 * w * dt) / (0.5 * w * dt);
  grind_dyn* d = make_or_die(s, dt, method);
  double D[4];
  grind_dyn_feedthrough(d, D);
  const int settle = (int)ceil(settle_s / dt / P) * P, nfit = periods * P;
  double* t = malloc(sizeof(double) * nfit);
  double* y0 = malloc(sizeof(double) * nfit);
  double* y1 = malloc(sizeof(double) * nfit);
  for (int k = 0; k < settle + nfit; k++) {
    const double tk = k * dt;
    if (k >= settle) {
      double y[2];
      grind_dyn_output_free(d, y);
      t[k - settle] = tk;
      y0[k - settle] = y[0];
      y1[k - settle] = y[1];
    }
    double u[2] = {0, 0};
    u[in] = F * sin(w * (tk + 0.5 * dt));
    if (grind_dyn_advance(d, u)) {
      CHECK(0, "advance failed at step %d: %s", k, grind_dyn_last_error(d));
      break;
    }
  }
  double a, b;
  fit_sine(t, y0, nfit, w, &a, &b);
  Hr[0] = a / (F * sinc) + D[0 * 2 + in];
  Hi[0] = b / (F * sinc);
  fit_sine(t, y1, nfit, w, &a, &b);
  Hr[1] = a / (F * sinc) + D[1 * 2 + in];
  Hi[1] = b / (F * sinc);
  free(t);
  free(y0);
  free(y1);
  grind_dyn_free(d);
}

static void harmonic(int method) {
  grind_dyn_spec s;
  grind_dyn_mode md = sdof_mode();
  grind_dyn_spec_init(&s);
  s.nmodes = 1;
  s.modes = &md;
  const double fs[2] = {200, 350};   /* below and above the 275.7 Hz resonance */
  for (int q = 0; q < 2; q++) {
    const double w = TWO_PI * fs[q];
    const double mag = 1 / sqrt(pow(K1 - M1 * w * w, 2) + pow(c1() * w, 2));
    const double phase = -atan2(c1() * w, K1 - M1 * w * w);
    double Hr[2], Hi[2];
    measure_frf(&s, method, fs[q], 1, 0.35, 20, Hr, Hi);
    const double m = hypot(Hr[1], Hi[1]), p = atan2(Hi[1], Hr[1]);
    printf("harmonic %s %.0f Hz: |H| %.6g m/N (closed form %.6g, error %.2g), phase %.6f rad "
           "(closed form %.6f)\n", grind_dyn_method_name(method), fs[q], m, mag,
           m / mag - 1, p, phase);
    CHECK_REL(m, mag, mag, 1e-3, "amplitude");
    CHECK_REL(p, phase, 1.0, 1e-3, "phase (rad)");
  }
}

static void frf_two_modes(void) {
  grind_dyn_spec s;
  two_mode_spec(&s);
  const double fs[4] = {60, 120, 200, 310};
  /* the API against the closed form, tightly */
  double Ar[16], Ai[16];
  int rc = grind_dyn_frf(&s, 4, fs, Ar, Ai, err, sizeof err);
  CHECK(rc == 0, "grind_dyn_frf: %s", err);
  for (int q = 0; q < 4; q++) {
    double Hr[4], Hi[4];
    modal_frf(&s, fs[q], Hr, Hi);
    for (int e = 0; e < 4; e++) {
      const double mag = hypot(Hr[e], Hi[e]);
      CHECK_REL(Ar[4 * q + e], Hr[e], mag, 1e-9, "grind_dyn_frf real part");
      CHECK_REL(Ai[4 * q + e], Hi[e], mag, 1e-9, "grind_dyn_frf imaginary part");
    }
  }
  /* time domain: harmonic forcing in Y, then Z, all four entries */
  for (int q = 0; q < 4; q++) {
    double Hr[4], Hi[4];
    modal_frf(&s, fs[q], Hr, Hi);
    for (int in = 0; in < 2; in++) {
      double mr[2], mi[2];
      measure_frf(&s, GRIND_DYN_ZOH, fs[q], in, 0.5, 20, mr, mi);
      for (int out = 0; out < 2; out++) {
        const int e = 2 * out + in;
        const double mag = hypot(Hr[e], Hi[e]);
        const double rel = hypot(mr[out] - Hr[e], mi[out] - Hi[e]) / mag;
        printf("FRF %3.0f Hz H[%d][%d] = %+.5e %+.5ej m/N (closed form %+.5e %+.5ej), error "
               "%.2g\n", fs[q], out, in, mr[out], mi[out], Hr[e], Hi[e], rel);
        CHECK(rel <= 5e-3, "FRF %.0f Hz H[%d][%d]: relative error %.3g > 0.5%%", fs[q], out, in,
              rel);
      }
    }
  }
}

/* The same 40-state chain through the exact ZOH and through CVODE/KLU: the outputs must
 * agree to 1e-6 of their peak at the default tolerances, and the difference must shrink
 * with the tolerance (it is integration error, not a difference in semantics). */
static double cvode_vs_zoh_run(double rtol, int steps) {
  grind_dyn_spec* s = NULL;
  grind_dyn_chain c = test_chain(10);   /* 40 states */
  CHECK(grind_dyn_chain_spec(&c, &s, err, sizeof err) == 0, "chain: %s", err);
  s->cvode_rtol = rtol;
  const double dt = 1.2e-4;
  grind_dyn* z = make_or_die(s, dt, GRIND_DYN_ZOH);
  grind_dyn* v = make_or_die(s, dt, GRIND_DYN_SUNDIALS);
  CHECK(grind_dyn_nstates(z) == 40 && grind_dyn_nstates(v) == 40, "40 states");
  double peak = 0, worst = 0;
  for (int k = 0; k < steps; k++) {
    const double t = k * dt;
    /* held force with harmonic variation and a jump at k = 1500 */
    const double u[2] = {120 + 30 * sin(TWO_PI * 40 * t) + (k >= 1500 ? 80 : 0),
                         300 + 60 * sin(TWO_PI * 95 * t)};
    double yz[2], yv[2];
    grind_dyn_output(z, u, yz);
    grind_dyn_output(v, u, yv);
    for (int o = 0; o < 2; o++) {
      peak = fmax(peak, fabs(yz[o]));
      worst = fmax(worst, fabs(yz[o] - yv[o]));
    }
    CHECK(grind_dyn_advance(z, u) == 0, "zoh advance %d", k);
    CHECK(grind_dyn_advance(v, u) == 0, "cvode advance %d: %s", k, grind_dyn_last_error(v));
  }
  grind_dyn_stats st;
  grind_dyn_info info;
  grind_dyn_get_stats(v, &st);
  grind_dyn_get_info(v, &info);
  printf("chain 40 states, %d steps, rtol %g atol %.3g: CVODE vs ZOH max difference %.3g of "
         "the peak %.4g m; CVODE %.1f internal steps, %.1f rhs, %.2f KLU setups per step\n",
         steps, info.rtol, info.atol, worst / peak, peak, (double)st.solver_steps / st.steps,
         (double)st.rhs_evals / st.steps, (double)st.lin_setups / st.steps);
  CHECK(st.failures == 0, "failures %lld", (long long)st.failures);
  grind_dyn_free(z);
  grind_dyn_free(v);
  grind_dyn_spec_free(s);
  return worst / peak;
}

static void cvode_vs_zoh(void) {
  const double tight = cvode_vs_zoh_run(1e-9, 3000);
  CHECK(tight <= 1e-6, "CVODE against ZOH at rtol 1e-9: %.3g > 1e-6", tight);
  const double tighter = cvode_vs_zoh_run(1e-10, 3000);
  CHECK(tighter <= 1e-7, "CVODE against ZOH at rtol 1e-10: %.3g > 1e-7", tighter);
  /* the defaults (rtol 1e-8) land near 1e-6 (about 80 rtol: the lightly damped modes
   * accumulate phase error); held to a looser bound */
  const double dflt = cvode_vs_zoh_run(0, 3000);
  CHECK(dflt <= 3e-6, "CVODE against ZOH at the default tolerances: %.3g > 3e-6", dflt);
}

/* ---- the fixed-step ARKODE (GRIND_DYN_SUNDIALS_FIXED) -------------------------------- */

/* The method is ESDIRK3(2)5L[2]SA: order p = 3.  On a mode x' = lambda x its one-step
 * propagator R(z), z = lambda h, differs from the exact exp(z) by about C z^4 with
 * C = 5.4e-4 (computed from the Butcher table: 5.45e-4 at |z| = 0.05, 7e-4 at 0.4).  The
 * error made in one step persists for the mode's memory, 1 / (1 - |exp(z)|) = 1 / (zeta w h)
 * steps, so the global error of a mode at w = 2 pi f with damping ratio zeta is about
 *   e = C (w h)^3 / zeta   of its amplitude,
 * and twice that bounds the held force's own share of the local error (same order).  The
 * tests below assert against that bound (and against 1e-3 of the peak), and measure the
 * order itself by halving h. */
#define FIXED_C4 5.5e-4
static double fixed_bound(double f_hz, double zeta, double dt) {
  const double wh = TWO_PI * f_hz * dt;
  return 2 * FIXED_C4 * wh * wh * wh / zeta;
}

/* The same model through ZOH and the fixed-step ARKODE at dt over sim_s, with the
 * cvode_vs_zoh force (harmonics and a jump half-way); returns max |y difference| / peak. */
static double fixed_vs_zoh_run(const grind_dyn_spec* s, double dt, double sim_s,
                               const char* what) {
  const int steps = (int)llround(sim_s / dt);
  grind_dyn* z = make_or_die(s, dt, GRIND_DYN_ZOH);
  grind_dyn* a = make_or_die(s, dt, GRIND_DYN_SUNDIALS_FIXED);
  grind_dyn_info info;
  grind_dyn_get_info(a, &info);
  CHECK(info.method == GRIND_DYN_SUNDIALS_FIXED && info.rtol == 0 && info.atol == 0,
        "info: method %d, rtol %g, atol %g", info.method, info.rtol, info.atol);
  double peak = 0, worst = 0;
  for (int k = 0; k < steps; k++) {
    const double t = k * dt;
    const double u[2] = {120 + 30 * sin(TWO_PI * 40 * t) + (k >= steps / 2 ? 80 : 0),
                         300 + 60 * sin(TWO_PI * 95 * t)};
    double yz[2], ya[2];
    grind_dyn_output(z, u, yz);
    grind_dyn_output(a, u, ya);
    for (int o = 0; o < 2; o++) {
      peak = fmax(peak, fabs(yz[o]));
      worst = fmax(worst, fabs(yz[o] - ya[o]));
    }
    CHECK(grind_dyn_advance(z, u) == 0, "zoh advance %d", k);
    if (grind_dyn_advance(a, u)) {
      CHECK(0, "arkode-fixed advance %d: %s", k, grind_dyn_last_error(a));
      break;
    }
  }
  grind_dyn_stats st;
  grind_dyn_get_stats(a, &st);
  printf("%s, dt %.3g s, %d steps: arkode-fixed vs ZOH max difference %.3g of the peak %.4g "
         "m; %.2f solver steps, %.2f rhs per step, %lld Jacobian copies, %lld KLU "
         "factorisations\n", what, dt, steps, worst / peak, peak,
         (double)st.solver_steps / st.steps, (double)st.rhs_evals / st.steps,
         (long long)st.jac_evals, (long long)st.lin_setups);
  /* one fixed step per advance, the Jacobian copied and KLU factored once for the run */
  CHECK(st.failures == 0 && st.steps == steps, "failures %lld, steps %lld",
        (long long)st.failures, (long long)st.steps);
  CHECK(st.solver_steps == steps, "%lld ARKStep steps for %d advances",
        (long long)st.solver_steps, steps);
  CHECK(st.lin_setups == 1 && st.jac_evals == 1, "%lld KLU factorisations, %lld Jacobian "
        "copies: must be 1 each", (long long)st.lin_setups, (long long)st.jac_evals);
  grind_dyn_free(z);
  grind_dyn_free(a);
  return worst / peak;
}

/* One Z mode: 10 kg, zeta 0.03, at the frequency where 2 pi f dt = wh. */
static grind_dyn_mode fixed_mode(double wh, double dt) {
  grind_dyn_mode md = sdof_mode();
  md.f_hz = wh / (TWO_PI * dt);
  return md;
}

static void fixed_vs_zoh(void) {
  const double dt = 1.2e-4;

  /* one mode at 2 pi f dt = 0.05 (66.3 Hz at the process step) */
  grind_dyn_spec s;
  grind_dyn_mode md = fixed_mode(0.05, dt);
  grind_dyn_spec_init(&s);
  s.nmodes = 1;
  s.modes = &md;
  const double b1 = fixed_bound(md.f_hz, md.zeta, dt);
  const double e1 = fixed_vs_zoh_run(&s, dt, 0.5, "one mode 66.3 Hz, 2 pi f dt = 0.05");
  printf("  bound 2 C (w h)^3 / zeta = %.3g\n", b1);
  CHECK(e1 <= b1 && e1 <= 1e-3, "one mode: %.3g > bound %.3g (or 1e-3)", e1, b1);
  /* the order: the same mode at twice the step (2 pi f dt = 0.1) */
  const double e2 = fixed_vs_zoh_run(&s, 2 * dt, 0.5, "one mode 66.3 Hz, 2 pi f dt = 0.1");
  printf("  error ratio for h x 2: %.2f (order 3: 8), observed order %.2f\n", e2 / e1,
         log2(e2 / e1));
  CHECK(log2(e2 / e1) > 2.6 && log2(e2 / e1) < 3.4, "observed order %.2f: must be near 3",
        log2(e2 / e1));

  /* the 40-state chain of cvode_vs_zoh: its output is dominated by two modes, 225 Hz
   * (zeta 0.009) and 301 Hz (zeta 0.011), the next at 668 Hz and 896 Hz carry about 1/20
   * of the amplitude and the rest (to about 2.5 kHz) less.  At dt = 25 us the dominant
   * modes have 2 pi f dt <= 0.05; at the process step 1.2e-4 s, 0.23. */
  grind_dyn_spec* cs = NULL;
  grind_dyn_chain c = test_chain(10);
  CHECK(grind_dyn_chain_spec(&c, &cs, err, sizeof err) == 0, "chain: %s", err);
  const double bc = fixed_bound(301, 0.0108, 25e-6);
  const double ec = fixed_vs_zoh_run(cs, 25e-6, 0.36, "chain 40 states, 2 pi f dt <= 0.05");
  printf("  bound for the 301 Hz mode: %.3g\n", bc);
  CHECK(ec <= bc && ec <= 1e-3, "chain at 25 us: %.3g > bound %.3g (or 1e-3)", ec, bc);
  const double bp = fixed_bound(301, 0.0108, dt);
  const double ep = fixed_vs_zoh_run(cs, dt, 0.36, "chain 40 states, the process step");
  printf("  bound for the 301 Hz mode: %.3g; error ratio against 25 us %.1f (order 3: "
         "(1.2e-4 / 25e-6)^3 = %.0f)\n", bp, ep / ec, pow(dt / 25e-6, 3));
  CHECK(ep <= bp && ep <= 1e-3, "chain at the process step: %.3g > bound %.3g (or 1e-3)", ep,
        bp);
  grind_dyn_spec_free(cs);
}

/* Steady state: under a constant force every Runge-Kutta method has the equilibrium
 * x* = -A^-1 B u as a fixed point (all stages equal x*, f = 0), and an L-stable one
 * converges to it for every decaying mode, so y must reach G u = (D - C A^-1 B) u to
 * rounding.  And a mode far above 1/dt is damped out within a few steps (|R(z)| -> 0 as
 * z -> -inf): it leaves only its static deflection. */
static void fixed_settles(const grind_dyn_spec* s, double dt, int steps, const char* what) {
  double G[4];
  CHECK(grind_dyn_static_compliance(s, G, err, sizeof err) == 0, "%s", err);
  grind_dyn* d = make_or_die(s, dt, GRIND_DYN_SUNDIALS_FIXED);
  const double u[2] = {50, 200};
  for (int k = 0; k < steps; k++) CHECK(grind_dyn_advance(d, u) == 0, "advance %d", k);
  double y[2];
  grind_dyn_output(d, u, y);
  const double want[2] = {G[0] * u[0] + G[1] * u[1], G[2] * u[0] + G[3] * u[1]};
  const double scale = fmax(fabs(want[0]), fabs(want[1]));
  printf("%s: after %d steps of %.3g s, y = (%.12g, %.12g) m, G u = (%.12g, %.12g) m, "
         "relative error %.2g\n", what, steps, dt, y[0], y[1], want[0], want[1],
         fmax(fabs(y[0] - want[0]), fabs(y[1] - want[1])) / scale);
  CHECK_REL(y[0], want[0], scale, 1e-9, "settled dy");
  CHECK_REL(y[1], want[1], scale, 1e-9, "settled dz");
  grind_dyn_free(d);
}

static void fixed_static(void) {
  const double dt = 1.2e-4;
  grind_dyn_spec s;
  /* one mode, 66 Hz, zeta 0.03: decays at zeta w = 12.5 /s, 1e-10 after 1.9 s */
  grind_dyn_mode md = fixed_mode(0.05, dt);
  grind_dyn_spec_init(&s);
  s.nmodes = 1;
  s.modes = &md;
  fixed_settles(&s, dt, 20000, "one mode 66 Hz");
  /* the two modes with cross terms and a residual compliance */
  two_mode_spec(&s);
  fixed_settles(&s, dt, 20000, "two modes, cross terms, residual");
  /* the 40-state chain: slowest decay 12.6 /s (the 225 Hz mode) */
  grind_dyn_spec* cs = NULL;
  grind_dyn_chain c = test_chain(10);
  CHECK(grind_dyn_chain_spec(&c, &cs, err, sizeof err) == 0, "chain: %s", err);
  fixed_settles(cs, dt, 20000, "chain 40 states");
  grind_dyn_spec_free(cs);

  /* a stiff mode: 50 kHz at dt = 1.2e-4 (w h = 38), zeta 0.05.  The exact response
   * decays by exp(-zeta w h) = 0.15 per step; the L-stable step by |R(z)| = 0.25 at
   * z = 38 (-0.05 + 0.999 i) (|R| ~ 9.4 / |z| for large |z|, from the Butcher table), so
   * from rest it is static to 1e-9 after 15 steps: 20 are taken. */
  grind_dyn_mode stiff = sdof_mode();
  stiff.f_hz = 5e4;
  stiff.zeta = 0.05;
  grind_dyn_spec_init(&s);
  s.nmodes = 1;
  s.modes = &stiff;
  fixed_settles(&s, dt, 20, "stiff mode 50 kHz (w dt = 38)");
}

static void static_compliance(void) {
  /* the paper's machine: 30 N/um in Z */
  grind_dyn_spec s;
  grind_dyn_mode md = sdof_mode();
  grind_dyn_spec_init(&s);
  s.nmodes = 1;
  s.modes = &md;
  double G[4];
  CHECK(grind_dyn_static_compliance(&s, G, err, sizeof err) == 0, "%s", err);
  CHECK_REL(G[3], 1 / 3e7, 1 / 3e7, 1e-12, "G_zz of the 30 N/um machine");
  CHECK(G[0] == 0 && G[1] == 0 && G[2] == 0, "only Z: %g %g %g", G[0], G[1], G[2]);

  /* two modes with cross terms + residual: sum R_r / w_r^2 + D */
  two_mode_spec(&s);
  double want[4];
  memcpy(want, s.D, sizeof want);
  for (int r = 0; r < s.nmodes; r++) {
    double R[4];
    mode_residue(&s.modes[r], R);
    const double wr = TWO_PI * s.modes[r].f_hz;
    for (int e = 0; e < 4; e++) want[e] += R[e] / (wr * wr);
  }
  CHECK(grind_dyn_static_compliance(&s, G, err, sizeof err) == 0, "%s", err);
  for (int e = 0; e < 4; e++) CHECK_REL(G[e], want[e], want[3], 1e-12, "modal static compliance");
  grind_dyn* d = make_or_die(&s, 1e-4, GRIND_DYN_ZOH);
  grind_dyn_info info;
  grind_dyn_get_info(d, &info);
  CHECK(info.nstates == 6, "mass mode 2 states + rank-2 residue 4: %d", info.nstates);
  for (int e = 0; e < 4; e++)
    CHECK_REL(info.static_compliance[e], want[e], want[3], 1e-12, "info.static_compliance");
  /* and the discretised model settles there under a held force */
  const double u[2] = {50, 200};
  for (int k = 0; k < 20000; k++) grind_dyn_advance(d, u);   /* 2 s, > 30 time constants */
  double y[2];
  grind_dyn_output(d, u, y);
  CHECK_REL(y[0], want[0] * u[0] + want[1] * u[1], fabs(y[1]), 1e-9, "settled dy");
  CHECK_REL(y[1], want[2] * u[0] + want[3] * u[1], fabs(y[1]), 1e-9, "settled dz");
  grind_dyn_free(d);

  /* the chain: N links in series, N K^-1 + D */
  grind_dyn_chain c = test_chain(25);
  grind_dyn_spec* cs = NULL;
  CHECK(grind_dyn_chain_spec(&c, &cs, err, sizeof err) == 0, "%s", err);
  CHECK(grind_dyn_static_compliance(cs, G, err, sizeof err) == 0, "%s", err);
  const double* K = c.link_stiffness_N_per_m;
  const double det = K[0] * K[3] - K[1] * K[2];
  const double inv[4] = {K[3] / det, -K[1] / det, -K[2] / det, K[0] / det};
  for (int e = 0; e < 4; e++)
    CHECK_REL(G[e], c.nodes * inv[e] + c.D[e], G[3], 1e-10, "chain static compliance");
  printf("static: 30 N/um machine G_zz = %.6g m/N; chain G_zz = %.6g m/N (%.4g N/um)\n",
         1 / 3e7, G[3], 1e-6 / G[3]);
  grind_dyn_spec_free(cs);
}

/* One bad spec: must fail with GRIND_EINVAL, leave *out NULL and name `expect`. */
static void expect_error(const grind_dyn_spec* s, double dt, int method, const char* expect) {
  grind_dyn* d = (grind_dyn*)&failures;   /* any non-NULL value: make must clear it */
  err[0] = 0;
  const int rc = grind_dyn_make(s, dt, method, &d, err, sizeof err);
  CHECK(rc == GRIND_EINVAL, "expected GRIND_EINVAL for '%s', got %d", expect, rc);
  CHECK(d == NULL, "out not cleared for '%s'", expect);
  CHECK(strstr(err, expect) != NULL, "message '%s' does not contain '%s'", err, expect);
  printf("refused: %s\n", err);
  if (s) {
    char e2[512];
    CHECK(grind_dyn_validate(s, e2, sizeof e2) != 0 || strstr(expect, "dt_s") ||
              strstr(expect, "method"), "validate accepted '%s'", expect);
  }
}

static void validation(void) {
  grind_dyn_spec s;
  grind_dyn_mode modes[2];
  const double dt = 1e-4;

  /* modal entries */
  two_mode_spec(&s);
  memcpy(modes, two_modes, sizeof modes);
  s.modes = modes;
  modes[1].body = GRIND_DYN_WHEEL;
  modes[1].zeta = -0.01;
  expect_error(&s, dt, GRIND_DYN_AUTO, "mode 1 (wheel): zeta = -0.01: must be >= 0");
  memcpy(modes, two_modes, sizeof modes);
  modes[0].body = GRIND_DYN_WORKPIECE;
  modes[0].mass_kg = 0;
  expect_error(&s, dt, GRIND_DYN_AUTO, "mode 0 (workpiece): mass_kg = 0: must be > 0");
  memcpy(modes, two_modes, sizeof modes);
  modes[0].f_hz = 0;
  expect_error(&s, dt, GRIND_DYN_AUTO, "mode 0 (wheel): f_hz = 0");
  memcpy(modes, two_modes, sizeof modes);
  modes[0].dir[0] = 0.6;
  modes[0].dir[1] = 0.6;
  expect_error(&s, dt, GRIND_DYN_AUTO, "mode 0 (wheel): dir = (0.6, 0.6): must be a unit");
  memcpy(modes, two_modes, sizeof modes);
  modes[1].residue[1] = 0.02;   /* 0.02^2 > 0.01 * 0.03, and not symmetric */
  expect_error(&s, dt, GRIND_DYN_AUTO, "mode 1 (workpiece): residue[0][1] = 0.02");
  modes[1].residue[2] = 0.02;   /* symmetric, but indefinite */
  expect_error(&s, dt, GRIND_DYN_AUTO, "mode 1 (workpiece): residue: eigenvalues");
  memcpy(modes, two_modes, sizeof modes);
  modes[1].residue[3] = NAN;
  expect_error(&s, dt, GRIND_DYN_AUTO, "mode 1 (workpiece): residue[1][1] = nan");
  memcpy(modes, two_modes, sizeof modes);
  s.D[1] = s.D[2] = 1e-8;       /* indefinite residual compliance */
  expect_error(&s, dt, GRIND_DYN_AUTO, "D: eigenvalues");
  two_mode_spec(&s);
  expect_error(&s, 0, GRIND_DYN_AUTO, "dt_s = 0");
  expect_error(&s, dt, 7, "method = 7");
  s.cvode_rtol = 2;
  expect_error(&s, dt, GRIND_DYN_AUTO, "cvode_rtol = 2");

  /* dense entries */
  sdof_dense(&s);
  s.A.cols = 3;
  expect_error(&s, dt, GRIND_DYN_AUTO, "A: 2 x 3: must be square");
  sdof_dense(&s);
  s.B.cols = 1;
  expect_error(&s, dt, GRIND_DYN_AUTO, "B: 2 x 1: must be n x 2 = 2 x 2");
  sdof_dense(&s);
  sdof_A[2] = NAN;
  expect_error(&s, dt, GRIND_DYN_AUTO, "A[1][0] = nan: must be finite");
  sdof_dense(&s);
  sdof_B[3] = INFINITY;
  expect_error(&s, dt, GRIND_DYN_AUTO, "B[1][1] = inf: must be finite");
  sdof_dense(&s);
  sdof_A[3] = +c1() / M1;        /* negative damping: unstable */
  expect_error(&s, dt, GRIND_DYN_AUTO, "A: largest real part of its eigenvalues");
  sdof_dense(&s);
  sdof_A[3] = 0;                 /* undamped: not asymptotically stable */
  expect_error(&s, dt, GRIND_DYN_AUTO, "A: largest real part of its eigenvalues");
  sdof_dense(&s);
  s.D[2] = NAN;
  expect_error(&s, dt, GRIND_DYN_AUTO, "D[1][0] = nan");

  /* sparse entries */
  int rowptr[3] = {0, 2, 4}, colind[4] = {0, 1, 0, 1};
  double values[4] = {0, 1, -K1 / M1, -c1() / M1};
  sdof_dense(&s);
  s.kind = GRIND_DYN_SPARSE;
  s.A_csr = (grind_dyn_csr){2, 4, rowptr, colind, values};
  {
    grind_dyn* d = NULL;
    CHECK(grind_dyn_make(&s, dt, GRIND_DYN_SUNDIALS, &d, err, sizeof err) == 0, "%s", err);
    grind_dyn_free(d);
  }
  colind[3] = 2;
  expect_error(&s, dt, GRIND_DYN_AUTO, "A_csr.colind[3] = 2 (row 1): must be in [0, 2)");
  colind[3] = 0;
  expect_error(&s, dt, GRIND_DYN_AUTO, "A_csr: row 1 has column 0 twice");
  colind[3] = 1;
  rowptr[2] = 3;
  expect_error(&s, dt, GRIND_DYN_AUTO, "A_csr.rowptr[2] = 3: must equal nnz = 4");
  rowptr[2] = 4;
  values[1] = NAN;
  expect_error(&s, dt, GRIND_DYN_AUTO, "A[0][1] = nan (A_csr.values[1]): must be finite");
  values[1] = 1;
  values[3] = 0.1;
  expect_error(&s, dt, GRIND_DYN_AUTO, "A: largest real part of its eigenvalues");

  /* the chain helper */
  grind_dyn_chain c = test_chain(3);
  c.link_stiffness_N_per_m[1] = c.link_stiffness_N_per_m[2] = 1e9;
  grind_dyn_spec* cs = (grind_dyn_spec*)&s;
  CHECK(grind_dyn_chain_spec(&c, &cs, err, sizeof err) == GRIND_EINVAL && cs == NULL,
        "indefinite link accepted");
  CHECK(strstr(err, "chain.link_stiffness_N_per_m") != NULL, "%s", err);
  printf("refused: %s\n", err);
}

static void nonfinite(int method) {
  grind_dyn_spec* s = NULL;
  grind_dyn_chain c = test_chain(3);
  CHECK(grind_dyn_chain_spec(&c, &s, err, sizeof err) == 0, "%s", err);
  grind_dyn* d = make_or_die(s, 1.2e-4, method);
  const int n = grind_dyn_nstates(d);
  const double u[2] = {10, 100};
  for (int k = 0; k < 10; k++) grind_dyn_advance(d, u);
  double before[64], after[64];
  grind_dyn_get_state(d, before);
  const double bad[2] = {NAN, 100};
  CHECK(grind_dyn_advance(d, bad) == GRIND_ENUMERIC, "NaN force accepted");
  grind_dyn_get_state(d, after);
  CHECK(!memcmp(before, after, n * sizeof(double)), "state changed by a refused step");
  /* a state so large that the step overflows */
  double huge[64];
  for (int i = 0; i < n; i++) huge[i] = 1e308;
  CHECK(grind_dyn_set_state(d, huge) == 0, "set_state");
  const int rc = grind_dyn_advance(d, u);
  CHECK(rc == GRIND_ENUMERIC, "overflowing step returned %d", rc);
  grind_dyn_get_state(d, after);
  CHECK(!memcmp(huge, after, n * sizeof(double)), "state changed by a refused step");
  grind_dyn_stats st;
  grind_dyn_get_stats(d, &st);
  CHECK(st.failures == 2 && st.steps == 10, "failures %lld, steps %lld", (long long)st.failures,
        (long long)st.steps);
  CHECK(st.nonfinite + st.solver_failures == 2, "counted %lld + %lld",
        (long long)st.nonfinite, (long long)st.solver_failures);
  printf("nonfinite (%s): refused and counted: nonfinite %lld, solver %lld; last: %s\n",
         grind_dyn_method_name(method), (long long)st.nonfinite, (long long)st.solver_failures,
         grind_dyn_last_error(d));
  CHECK(grind_dyn_last_error(d)[0] != 0, "no reason given");
  double nanx[64];
  memcpy(nanx, before, sizeof nanx);
  nanx[1] = NAN;
  CHECK(grind_dyn_set_state(d, nanx) == GRIND_EINVAL, "NaN state accepted");
  /* reset recovers */
  grind_dyn_reset(d);
  CHECK(grind_dyn_advance(d, u) == 0, "advance after reset");
  grind_dyn_free(d);
  grind_dyn_spec_free(s);
}

static void api(void) {
  /* AUTO: small models take ZOH, large ones the fixed-step ARKODE; the threshold is an
   * option; CVODE is there on request */
  grind_dyn_spec* s = NULL;
  grind_dyn_chain c = test_chain(60);   /* 240 states */
  CHECK(grind_dyn_chain_spec(&c, &s, err, sizeof err) == 0, "%s", err);
  grind_dyn* d = make_or_die(s, 1.2e-4, GRIND_DYN_AUTO);
  grind_dyn_info info;
  grind_dyn_get_info(d, &info);
  CHECK(info.method == GRIND_DYN_ZOH && info.nstates == 240, "auto chose %s for %d",
        grind_dyn_method_name(info.method), info.nstates);
  CHECK(info.rtol == 0 && info.atol == 0, "ZOH has no tolerances");
  grind_dyn_free(d);
  s->auto_zoh_max_states = 100;
  d = make_or_die(s, 1.2e-4, GRIND_DYN_AUTO);
  grind_dyn_get_info(d, &info);
  CHECK(info.method == GRIND_DYN_SUNDIALS_FIXED, "auto with a 100 threshold chose %s",
        grind_dyn_method_name(info.method));
  CHECK(!strcmp(grind_dyn_method_name(info.method), "arkode-fixed"), "name %s",
        grind_dyn_method_name(info.method));
  CHECK(info.rtol == 0 && info.atol == 0, "no error control: tolerances %g %g", info.rtol,
        info.atol);
  CHECK(info.max_real_eig < 0, "max real eig %g", info.max_real_eig);
  printf("auto, 240 states, threshold 100: %s, max Re(eig) %.4g\n",
         grind_dyn_method_name(info.method), info.max_real_eig);
  grind_dyn_free(d);
  d = make_or_die(s, 1.2e-4, GRIND_DYN_SUNDIALS);
  grind_dyn_get_info(d, &info);
  CHECK(info.method == GRIND_DYN_SUNDIALS, "asked for CVODE, got %s",
        grind_dyn_method_name(info.method));
  CHECK(info.rtol == 1e-8 && info.atol > 0 && info.atol < 1e-14, "tolerances %g %g", info.rtol,
        info.atol);
  printf("sundials on request: rtol %g, atol %g (state-scaled)\n", info.rtol, info.atol);
  grind_dyn_free(d);

  /* fixed-step ARKODE: copy (the copy restarts from the state it receives) and reset */
  {
    grind_dyn *p = make_or_die(s, 1.2e-4, GRIND_DYN_SUNDIALS_FIXED),
              *q = make_or_die(s, 1.2e-4, GRIND_DYN_SUNDIALS_FIXED);
    const double f[2] = {40, 250};
    for (int k = 0; k < 100; k++) grind_dyn_advance(p, f);
    CHECK(grind_dyn_copy(q, p) == 0, "copy (arkode-fixed)");
    double yp[2], yq[2];
    for (int k = 0; k < 50; k++) {
      grind_dyn_advance(p, f);
      grind_dyn_advance(q, f);
    }
    grind_dyn_output_free(p, yp);
    grind_dyn_output_free(q, yq);
    CHECK(fabs(yp[0] - yq[0]) <= 1e-13 * fabs(yp[1]) && fabs(yp[1] - yq[1]) <= 1e-13 * fabs(yp[1]),
          "arkode-fixed copies diverged: (%.17g, %.17g) against (%.17g, %.17g)", yp[0], yp[1],
          yq[0], yq[1]);
    /* after reset, the same 50 steps from rest as a fresh model */
    grind_dyn* r0 = make_or_die(s, 1.2e-4, GRIND_DYN_SUNDIALS_FIXED);
    grind_dyn_reset(p);
    for (int k = 0; k < 50; k++) {
      grind_dyn_advance(p, f);
      grind_dyn_advance(r0, f);
    }
    grind_dyn_output_free(p, yp);
    grind_dyn_output_free(r0, yq);
    CHECK(fabs(yp[0] - yq[0]) <= 1e-13 * fabs(yp[1]) && fabs(yp[1] - yq[1]) <= 1e-13 * fabs(yp[1]),
          "arkode-fixed after reset: (%.17g, %.17g), fresh (%.17g, %.17g)", yp[0], yp[1], yq[0],
          yq[1]);
    grind_dyn_stats st;
    grind_dyn_get_stats(p, &st);
    CHECK(st.steps == 50 && st.lin_setups == 1, "after reset: %lld steps, %lld KLU setups",
          (long long)st.steps, (long long)st.lin_setups);
    grind_dyn_free(r0);
    grind_dyn_free(p);
    grind_dyn_free(q);
  }
  grind_dyn_spec_free(s);

  /* copy and reset (checkpoints) */
  grind_dyn_spec m;
  two_mode_spec(&m);
  grind_dyn *a = make_or_die(&m, 1e-4, GRIND_DYN_ZOH), *b = make_or_die(&m, 1e-4, GRIND_DYN_ZOH);
  const double u[2] = {30, 200};
  for (int k = 0; k < 100; k++) grind_dyn_advance(a, u);
  CHECK(grind_dyn_copy(b, a) == 0, "copy");
  for (int k = 0; k < 50; k++) {
    grind_dyn_advance(a, u);
    grind_dyn_advance(b, u);
  }
  double ya[2], yb[2];
  grind_dyn_output_free(a, ya);
  grind_dyn_output_free(b, yb);
  CHECK(ya[0] == yb[0] && ya[1] == yb[1], "copies diverged");
  grind_dyn_reset(a);
  grind_dyn_output_free(a, ya);
  grind_dyn_stats st;
  grind_dyn_get_stats(a, &st);
  CHECK(ya[0] == 0 && ya[1] == 0 && st.steps == 0, "reset");
  double D[4];
  grind_dyn_feedthrough(a, D);
  CHECK(!memcmp(D, m.D, sizeof D), "feedthrough is D");
  grind_dyn* other = make_or_die(&m, 2e-4, GRIND_DYN_ZOH);
  CHECK(grind_dyn_copy(other, a) == GRIND_EINVAL, "copy across dt accepted");
  grind_dyn_free(other);
  grind_dyn_free(a);
  grind_dyn_free(b);

  /* residual compliance only: no states, y = D u */
  grind_dyn_spec r;
  grind_dyn_spec_init(&r);
  r.D[3] = 1 / 3e7;
  d = make_or_die(&r, 1e-4, GRIND_DYN_AUTO);
  CHECK(grind_dyn_nstates(d) == 0, "D only: %d states", grind_dyn_nstates(d));
  CHECK(grind_dyn_advance(d, u) == 0, "advance");
  double y[2];
  grind_dyn_output(d, u, y);
  CHECK(y[0] == 0 && y[1] == u[1] / 3e7, "D only: y = %g %g", y[0], y[1]);
  grind_dyn_free(d);
  grind_dyn_free(NULL);
}

int main(int argc, char** argv) {
  const char* c = argc > 1 ? argv[1] : "all";
  const int all = !strcmp(c, "all");
  int ran = 0;
#define CASE(name) (all || !strcmp(c, name)) && ++ran
  if (CASE("free")) {
    free_response(GRIND_DYN_ZOH, "modal");
    free_response(GRIND_DYN_ZOH, "dense");
    free_response(GRIND_DYN_SUNDIALS, "modal");
    free_response(GRIND_DYN_SUNDIALS, "dense");
    free_response(GRIND_DYN_SUNDIALS_FIXED, "modal");   /* after set_state: a restart */
    free_response(GRIND_DYN_SUNDIALS_FIXED, "dense");
  }
  if (CASE("step")) {
    step_response(GRIND_DYN_ZOH, "modal");
    step_response(GRIND_DYN_ZOH, "dense");
    step_response(GRIND_DYN_SUNDIALS, "modal");
    step_response(GRIND_DYN_SUNDIALS, "dense");
    step_response(GRIND_DYN_SUNDIALS_FIXED, "modal");
    step_response(GRIND_DYN_SUNDIALS_FIXED, "dense");
  }
  if (CASE("harmonic")) {
    harmonic(GRIND_DYN_ZOH);
    harmonic(GRIND_DYN_SUNDIALS);
    harmonic(GRIND_DYN_SUNDIALS_FIXED);
  }
  if (CASE("frf")) frf_two_modes();
  if (CASE("cvode_vs_zoh")) cvode_vs_zoh();
  if (CASE("fixed_vs_zoh")) fixed_vs_zoh();
  if (CASE("fixed_static")) fixed_static();
  if (CASE("static")) static_compliance();
  if (CASE("validate")) validation();
  if (CASE("nonfinite")) {
    nonfinite(GRIND_DYN_ZOH);
    nonfinite(GRIND_DYN_SUNDIALS);
    nonfinite(GRIND_DYN_SUNDIALS_FIXED);
  }
  if (CASE("api")) api();
  if (!ran) {
    fprintf(stderr, "unknown case '%s'\n", c);
    return 2;
  }
  if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
  return failures ? 1 : 0;
}
