/*
 * test_identify.c -- eq. 16 identification (libgrind/src/identify.c) against the paper.
 *
 * Expected values come from the paper (Table 1's plan, Table 2's parameters, eq. 13
 * written out here in the paper's mm units, independently of the library) and from the
 * closed form of a least squares with a common slope.  One case per ctest (argv[1]).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "check.h"
#include "grind/identify.h"

/* Table 2 */
#define K_J_PER_MM3 25.99
#define N_EXP 0.11569
#define MU 1.8572
/* §4: the wheel */
#define D_MM 400.0
#define B_MM 57.0

/* Eq. 13 in the paper's units: Fn[N] = K b (Vw a / Vs)^(1-n), K in N/mm^2 = 1000 J/mm^3. */
static double eq13_fn(double a_mm, double vw_m_per_min, double rpm) {
  const double vw = vw_m_per_min * 1000.0 / 60.0; /* mm/s */
  const double vs = M_PI * D_MM * rpm / 60.0;      /* mm/s */
  return K_J_PER_MM3 * 1000.0 * B_MM * pow(vw * a_mm / vs, 1.0 - N_EXP);
}

/* A pass in SI, as grind_identify takes it. */
static grind_id_pass pass_si(double a_mm, double vw_m_per_min, double rpm, double fn,
                             double ft) {
  grind_id_pass p = {fn, ft, vw_m_per_min / 60.0, M_PI * D_MM * 1e-3 * rpm / 60.0,
                     a_mm * 1e-3, B_MM * 1e-3};
  return p;
}

/* Table 1: 4 infeeds x 4 table speeds x 3 wheel speeds = 48 passes. */
static const double INFEED_MM[4] = {0.005, 0.01, 0.015, 0.02};
static const double SPEED[4] = {5, 10, 15, 20};
static const double RPM[3] = {1277, 1322, 1490};

static int table1(grind_id_pass* p) {
  int k = 0;
  for (int i = 0; i < 4; i++)
    for (int j = 0; j < 4; j++)
      for (int l = 0; l < 3; l++, k++) {
        const double fn = eq13_fn(INFEED_MM[i], SPEED[j], RPM[l]);
        p[k] = pass_si(INFEED_MM[i], SPEED[j], RPM[l], fn, fn / MU);
      }
  return k;
}

/* The README's reference case, worked by hand from Table 2: 148.7 N and 80.1 N. */
static void paper_numbers(void) {
  const double fn = eq13_fn(0.01, 5, 1322);
  CHECK_NEAR(fn, 148.7, 0.05);
  CHECK_NEAR(fn / MU, 80.1, 0.05);
  /* The library reproduces it from the fitted parameters (model values of an exact fit). */
  grind_id_pass p[48];
  const int n = table1(p);
  grind_id_result r;
  grind_id_residual q[48];
  char err[256] = "";
  CHECK_EQ_INT(grind_identify(p, n, NULL, &r, q, err, sizeof err), GRIND_OK);
  /* pass (0.01 mm, 5 m/min, 1322 rpm) is index 1*12 + 0*3 + 1 = 13 */
  CHECK_CLOSE(q[13].fn_model_N, 148.7, 5e-4);
  CHECK_CLOSE(q[13].ft_model_N, 80.1, 5e-4);
}

/* Noise-free eq. 13 data on the Table 1 plan give Table 2 back, with zero uncertainty. */
static void exact_recovery(void) {
  grind_id_pass p[48];
  const int n = table1(p);
  grind_id_options o;
  grind_id_options_default(&o);
  for (int method = GRIND_ID_OLS; method <= GRIND_ID_TUKEY; method++) {
    o.method = method;
    grind_id_result r;
    grind_id_residual q[48];
    char err[256] = "";
    CHECK_EQ_INT(grind_identify(p, n, &o, &r, q, err, sizeof err), GRIND_OK);
    CHECK_CLOSE(r.K_J_per_mm3, K_J_PER_MM3, 1e-10);
    CHECK_CLOSE(r.n, N_EXP, 1e-10);
    CHECK_CLOSE(r.eps, 1.0 - N_EXP, 1e-10);
    CHECK_CLOSE(r.mu, MU, 1e-10);
    CHECK(r.se_K_J_per_mm3 < 1e-9 * K_J_PER_MM3);
    CHECK(r.se_n < 1e-10 && r.se_mu < 1e-9);
    CHECK(r.ci_K_J_per_mm3[0] <= r.K_J_per_mm3 && r.K_J_per_mm3 <= r.ci_K_J_per_mm3[1]);
    CHECK_EQ_INT(r.dof, 2 * 48 - 3);
    CHECK_EQ_INT(r.npasses, 48);
    CHECK_EQ_INT(r.noutliers, 0);
    CHECK(r.converged);
    double worst = 0;
    for (int i = 0; i < n; i++) {
      worst = fmax(worst, fabs(q[i].ln_fn) + fabs(q[i].ln_ft));
      CHECK_CLOSE(q[i].fn_model_N, p[i].fn_N, 1e-10);
      CHECK_CLOSE(q[i].ft_model_N, p[i].ft_N, 1e-10);
    }
    CHECK(worst < 1e-12);
    printf("method %d: K = %.12g J/mm^3, n = %.12g, mu = %.12g, worst residual %.2g\n", method,
           r.K_J_per_mm3, r.n, r.mu, worst);
  }
}

/* Eq. 16 is two regressions with a common slope: the Fn rows (intercept u = ln K) and the
 * Ft rows (intercept v = ln K - ln mu).  With X = x - mean(x), Sxx = sum X^2:
 *   eps = (sum X yn + sum X yt) / (2 Sxx),  u = mean(yn) - eps mean(x),
 *   ln mu = u - v = mean(yn) - mean(yt),
 *   var(eps) = s^2 / (2 Sxx), var(ln mu) = 2 s^2 / N, var(u) = s^2 (1/N + mean(x)^2 / (2 Sxx)),
 *   s^2 = RSS / (2N - 3). */
static void closed_form(void) {
  enum { N = 5 };
  /* arbitrary passes and forces (not eq. 13): the fit is what least squares says */
  const double a_mm[N] = {0.004, 0.012, 0.007, 0.02, 0.016};
  const double vw[N] = {6, 9, 17, 12, 20};
  const double rpm[N] = {1300, 1250, 1500, 1400, 1350};
  const double fn[N] = {90, 260, 240, 520, 650};
  const double ft[N] = {52, 131, 137, 270, 360};
  grind_id_pass p[N];
  double x[N], yn[N], yt[N], mx = 0, myn = 0, myt = 0;
  for (int i = 0; i < N; i++) {
    p[i] = pass_si(a_mm[i], vw[i], rpm[i], fn[i], ft[i]);
    const double h = (vw[i] * 1000 / 60) * a_mm[i] / (M_PI * D_MM * rpm[i] / 60);
    x[i] = log(h);
    yn[i] = log(fn[i] / B_MM);
    yt[i] = log(ft[i] / B_MM);
    mx += x[i] / N;
    myn += yn[i] / N;
    myt += yt[i] / N;
  }
  double sxx = 0, sxy = 0;
  for (int i = 0; i < N; i++) {
    sxx += (x[i] - mx) * (x[i] - mx);
    sxy += (x[i] - mx) * (yn[i] - myn) + (x[i] - mx) * (yt[i] - myt);
  }
  const double eps = sxy / (2 * sxx), u = myn - eps * mx, v = myt - eps * mx;
  double rss = 0;
  for (int i = 0; i < N; i++) {
    const double rn = yn[i] - u - eps * x[i], rt = yt[i] - v - eps * x[i];
    rss += rn * rn + rt * rt;
  }
  const double s2 = rss / (2 * N - 3);
  grind_id_result r;
  grind_id_residual q[N];
  char err[256] = "";
  CHECK_EQ_INT(grind_identify(p, N, NULL, &r, q, err, sizeof err), GRIND_OK);
  CHECK_CLOSE(r.eps, eps, 1e-12);
  CHECK_CLOSE(r.theta[0], u, 1e-12);
  CHECK_CLOSE(r.K_J_per_mm3, exp(u) / 1000, 1e-12);
  CHECK_CLOSE(r.mu, exp(u - v), 1e-12);
  CHECK_CLOSE(r.sigma, sqrt(s2), 1e-10);
  CHECK_CLOSE(r.se_eps, sqrt(s2 / (2 * sxx)), 1e-10);
  CHECK_CLOSE(r.cov[8], 2 * s2 / N, 1e-10);
  CHECK_CLOSE(r.cov[0], s2 * (1.0 / N + mx * mx / (2 * sxx)), 1e-10);
  CHECK_CLOSE(r.se_K_J_per_mm3, r.K_J_per_mm3 * sqrt(r.cov[0]), 1e-12); /* delta method */
  CHECK_CLOSE(r.se_mu, r.mu * sqrt(2 * s2 / N), 1e-10);
  /* the t quantile for 7 dof, 95 %: 2.364624251592785 (tables) */
  CHECK_EQ_INT(r.dof, 7);
  CHECK_CLOSE(r.t_quantile, 2.364624251592785, 1e-9);
  CHECK_CLOSE(r.ci_eps[1] - r.eps, 2.364624251592785 * r.se_eps, 1e-9);
  CHECK_CLOSE(r.ci_n[0], 1 - r.ci_eps[1], 1e-14);
  CHECK_CLOSE(r.ci_mu[0], exp(u - v - r.t_quantile * sqrt(2 * s2 / N)), 1e-10);
  for (int i = 0; i < N; i++) {
    CHECK_NEAR(q[i].ln_fn, yn[i] - u - eps * x[i], 1e-12);
    CHECK_NEAR(q[i].ln_ft, yt[i] - v - eps * x[i], 1e-12);
  }
  printf("closed form: eps = %.10g (se %.3g), K = %.6g J/mm^3, mu = %.6g\n", r.eps, r.se_eps,
         r.K_J_per_mm3, r.mu);
}

/* One pass's Fn 50 % high among exact ones: every method flags it; Tukey gives it weight
 * 0 and Table 2 back exactly, Huber nearly, OLS is dragged. */
static void robust(void) {
  grind_id_pass p[48];
  const int n = table1(p);
  p[7].fn_N *= 1.5;
  grind_id_options o;
  grind_id_options_default(&o);
  for (int method = GRIND_ID_OLS; method <= GRIND_ID_TUKEY; method++) {
    o.method = method;
    grind_id_result r;
    grind_id_residual q[48];
    char err[256] = "";
    CHECK_EQ_INT(grind_identify(p, n, &o, &r, q, err, sizeof err), GRIND_OK);
    CHECK_EQ_INT(r.noutliers, 1);
    CHECK_EQ_INT(q[7].outlier, 1);
    printf("method %d: K = %.8g, n = %.8g, mu = %.8g, z_fn[7] = %.3g, w_fn[7] = %.3g, %d it\n",
           method, r.K_J_per_mm3, r.n, r.mu, q[7].z_fn, q[7].w_fn, r.iterations);
    if (method == GRIND_ID_TUKEY) {
      CHECK_CLOSE(r.K_J_per_mm3, K_J_PER_MM3, 1e-8);
      CHECK_CLOSE(r.n, N_EXP, 1e-8);
      CHECK_CLOSE(r.mu, MU, 1e-8);
      CHECK(q[7].w_fn == 0.0);
      CHECK(r.converged);
    } else if (method == GRIND_ID_HUBER) {
      CHECK_CLOSE(r.K_J_per_mm3, K_J_PER_MM3, 1e-3);
      CHECK_CLOSE(r.n, N_EXP, 1e-3);
      CHECK_CLOSE(r.mu, MU, 1e-3);
      CHECK(q[7].w_fn < 0.01);
    } else {
      CHECK(fabs(r.mu / MU - 1) > 1e-3); /* the plain fit is pulled */
    }
  }
}

/* Closed forms: dof 1 is Cauchy (tan), dof 2 is t = (2p - 1) / sqrt(2 p (1 - p)); large
 * dof tends to the normal; 10 dof from tables. */
static void t_quantile(void) {
  const double ps[] = {0.6, 0.9, 0.975, 0.995, 0.9995};
  for (size_t i = 0; i < sizeof ps / sizeof ps[0]; i++) {
    const double p = ps[i];
    CHECK_CLOSE(grind_id_student_t_quantile(p, 1), tan(M_PI * (p - 0.5)), 1e-10);
    CHECK_CLOSE(grind_id_student_t_quantile(p, 2), (2 * p - 1) / sqrt(2 * p * (1 - p)), 1e-10);
    CHECK_CLOSE(grind_id_student_t_quantile(1 - p, 2), -(2 * p - 1) / sqrt(2 * p * (1 - p)),
                1e-10);
  }
  CHECK_CLOSE(grind_id_student_t_quantile(0.975, 1e9), 1.959963984540054, 1e-8);
  CHECK_CLOSE(grind_id_student_t_quantile(0.975, 10), 2.228138851986274, 1e-10);
  CHECK_CLOSE(grind_id_student_t_quantile(0.975, 93), 1.985801814, 1e-8);
  CHECK(grind_id_student_t_quantile(0.5, 5) == 0.0);
  CHECK(isnan(grind_id_student_t_quantile(1.0, 5)));
  CHECK(isnan(grind_id_student_t_quantile(0.9, 0)));
}

/* Uniform (0, 1] and standard normals from a fixed 64-bit LCG: the draws are repeatable. */
static uint64_t rng_state = 0x9E3779B97F4A7C15ull;
static double uniform(void) {
  rng_state = rng_state * 6364136223846793005ull + 1442695040888963407ull;
  return ((rng_state >> 11) + 1.0) / 9007199254740993.0;
}
static double normal(void) {
  return sqrt(-2 * log(uniform())) * cos(2 * M_PI * uniform());
}

/* Honest intervals: with 2 % independent log-normal noise on every mean force, the 95 %
 * interval holds the true value in about 95 % of the draws (binomial: 4 sigma). */
static void coverage(void) {
  enum { DRAWS = 2000 };
  grind_id_pass exact[48], p[48];
  const int n = table1(exact);
  int hit[3] = {0, 0, 0};
  double se_eps_sum = 0;
  for (int d = 0; d < DRAWS; d++) {
    for (int i = 0; i < n; i++) {
      p[i] = exact[i];
      p[i].fn_N *= exp(0.02 * normal());
      p[i].ft_N *= exp(0.02 * normal());
    }
    grind_id_result r;
    char err[256] = "";
    if (grind_identify(p, n, NULL, &r, NULL, err, sizeof err) != GRIND_OK) {
      CHECK(!"grind_identify failed");
      fprintf(stderr, "    %s\n", err);
      return;
    }
    hit[0] += r.ci_K_J_per_mm3[0] <= K_J_PER_MM3 && K_J_PER_MM3 <= r.ci_K_J_per_mm3[1];
    hit[1] += r.ci_n[0] <= N_EXP && N_EXP <= r.ci_n[1];
    hit[2] += r.ci_mu[0] <= MU && MU <= r.ci_mu[1];
    se_eps_sum += r.se_eps;
  }
  const double tol = 4 * sqrt(0.95 * 0.05 / DRAWS);
  printf("coverage over %d draws: K %.3f, n %.3f, mu %.3f (tolerance %.3f); mean se(n) %.4g\n",
         DRAWS, (double)hit[0] / DRAWS, (double)hit[1] / DRAWS, (double)hit[2] / DRAWS, tol,
         se_eps_sum / DRAWS);
  for (int k = 0; k < 3; k++) CHECK_NEAR((double)hit[k] / DRAWS, 0.95, tol);
}

static void errors(void) {
  grind_id_pass p[48];
  const int n = table1(p);
  grind_id_result r;
  char err[256] = "";
  CHECK_EQ_INT(grind_identify(p, 2, NULL, &r, NULL, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "2 passes") && strstr(err, "at least 3"));
  printf("%s\n", err);

  grind_id_pass bad[48];
  memcpy(bad, p, sizeof p);
  bad[5].fn_N = 0;
  CHECK_EQ_INT(grind_identify(bad, n, NULL, &r, NULL, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "pass 5: fn_N = 0") != NULL);
  printf("%s\n", err);
  memcpy(bad, p, sizeof p);
  bad[9].ft_N = -3;
  CHECK_EQ_INT(grind_identify(bad, n, NULL, &r, NULL, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "pass 9: ft_N = -3") != NULL);
  memcpy(bad, p, sizeof p);
  bad[0].infeed_m = NAN;
  CHECK_EQ_INT(grind_identify(bad, n, NULL, &r, NULL, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "pass 0: infeed_m") != NULL);

  /* same chip thickness everywhere: eps is not identifiable */
  for (int i = 0; i < 6; i++) bad[i] = p[0];
  bad[3].fn_N *= 1.1;
  CHECK_EQ_INT(grind_identify(bad, 6, NULL, &r, NULL, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "same chip thickness") != NULL);
  printf("%s\n", err);

  grind_id_options o;
  grind_id_options_default(&o);
  o.confidence = 1.0;
  CHECK_EQ_INT(grind_identify(p, n, &o, &r, NULL, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "confidence") != NULL);
  grind_id_options_default(&o);
  o.method = 7;
  CHECK_EQ_INT(grind_identify(p, n, &o, &r, NULL, err, sizeof err), GRIND_EINVAL);
  CHECK_EQ_INT(grind_identify(NULL, n, NULL, &r, NULL, err, sizeof err), GRIND_EINVAL);
}

int main(int argc, char** argv) {
  const struct { const char* name; void (*fn)(void); } cases[] = {
      {"paper", paper_numbers}, {"exact", exact_recovery}, {"closed_form", closed_form},
      {"robust", robust},       {"t_quantile", t_quantile}, {"coverage", coverage},
      {"errors", errors}};
  int ran = 0;
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
    if (argc < 2 || strcmp(argv[1], cases[i].name) == 0) {
      cases[i].fn();
      ran++;
    }
  if (!ran) {
    fprintf(stderr, "unknown case %s\n", argv[1]);
    return 2;
  }
  return check_status();
}
