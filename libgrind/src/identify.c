/*
 * identify.c -- eq. 16: K, eps (n) and mu from the mean forces of stable passes.
 *
 * The paper identifies its force model with a log-linear least squares over stable
 * passes (§3, eqs. 12-16).  This file builds that over-determined system, solves it
 * through the Eigen shim's SVD least squares (linalg.h), optionally re-weights it
 * robustly so that a bad pass cannot drag the fit (Huber or Tukey IRLS), and turns the
 * solution of the linear unknowns into the paper's parameters with honest uncertainties:
 * standard errors from the residual variance and (M^T W M)^-1, the delta method for K and
 * mu, Student-t intervals.  The Student-t quantile is computed here (incomplete beta) so
 * that the library needs nothing beyond libm and Eigen.
 *
 * Units: see identify.h.  Everything in the regression is in mm, as the paper's K.
 */
#include "grind/identify.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"
#include "linalg.h"

#define NPAR 3
/* The smallest residual scale (log units, i.e. a relative force error of 1 ppm, far below
 * any dynamometer's noise) that standardised residuals and robust weights are measured
 * against: a fit exact to the simulator's rounding then flags nothing and weighs every row
 * fully, in every build (an unoptimised or sanitizer build rounds differently: with a
 * floor of 1e-9 its noise-free residuals of a few 1e-9 made a dozen rows outliers). */
#define SCALE_FLOOR 1e-6

/* ---- Student's t quantile ------------------------------------------------------------ */

/* Continued fraction of the regularised incomplete beta function (modified Lentz), valid
 * for x < (a + 1) / (a + b + 2). */
static double beta_cf(double a, double b, double x) {
  const double tiny = 1e-300;
  double c = 1.0, d = 1.0 - (a + b) * x / (a + 1.0);
  if (fabs(d) < tiny) d = tiny;
  d = 1.0 / d;
  double h = d;
  for (int m = 1; m <= 1000; m++) {
    const double m2 = 2.0 * m;
    double aa = m * (b - m) * x / ((a + m2 - 1.0) * (a + m2));
    d = 1.0 + aa * d;
    if (fabs(d) < tiny) d = tiny;
    c = 1.0 + aa / c;
    if (fabs(c) < tiny) c = tiny;
    d = 1.0 / d;
    h *= d * c;
    aa = -(a + m) * (a + b + m) * x / ((a + m2) * (a + m2 + 1.0));
    d = 1.0 + aa * d;
    if (fabs(d) < tiny) d = tiny;
    c = 1.0 + aa / c;
    if (fabs(c) < tiny) c = tiny;
    d = 1.0 / d;
    const double del = d * c;
    h *= del;
    if (fabs(del - 1.0) < 1e-16) break;
  }
  return h;
}

/* ln Gamma(a + 1/2) - ln Gamma(a).  For large a the difference of two lgamma values loses
 * the digits that matter (lgamma(5e8) ~ 1e10), so it uses the asymptotic series
 * 0.5 ln a - 1/(8a) + 1/(192 a^3), whose next term is below 1e-17 for a > 1000. */
static double lgamma_half_ratio(double a) {
  if (a > 1000.0) return 0.5 * log(a) - 1.0 / (8.0 * a) + 1.0 / (192.0 * a * a * a);
  return lgamma(a + 0.5) - lgamma(a);
}

/* I_x(a, 1/2), the regularised incomplete beta function, with x and 1 - x both given so
 * that neither is rounded (x is near 1 when dof is large). */
static double beta_inc_half(double a, double x, double one_minus_x) {
  const double b = 0.5;
  if (x <= 0.0) return 0.0;
  if (one_minus_x <= 0.0) return 1.0;
  /* ln(x^a (1-x)^b / B(a, b)), B(a, 1/2) = Gamma(a) Gamma(1/2) / Gamma(a + 1/2) */
  const double lfront = lgamma_half_ratio(a) - lgamma(0.5) + a * log1p(-one_minus_x) +
                        b * log(one_minus_x);
  if (x < (a + 1.0) / (a + b + 2.0)) return exp(lfront) * beta_cf(a, b, x) / a;
  return 1.0 - exp(lfront) * beta_cf(b, a, one_minus_x) / b;
}

/* P(T > t) for t >= 0: (1/2) I_{dof / (dof + t^2)}(dof / 2, 1 / 2). */
static double t_upper_tail(double t, double dof) {
  const double t2 = t * t;
  return 0.5 * beta_inc_half(0.5 * dof, dof / (dof + t2), t2 / (dof + t2));
}

double grind_id_student_t_quantile(double p, double dof) {
  if (!(p > 0.0 && p < 1.0) || !(dof > 0.0) || isnan(dof)) return NAN;
  if (p == 0.5) return 0.0;
  const double tail = p > 0.5 ? 1.0 - p : p; /* the upper tail probability wanted */
  double lo = 0.0, hi = 1.0;
  while (t_upper_tail(hi, dof) > tail && hi < 1e300) {
    lo = hi;
    hi *= 2.0;
  }
  /* Bisection: the tail is monotone in t; 200 halvings reach the double resolution. */
  for (int i = 0; i < 200 && hi - lo > 1e-15 * hi; i++) {
    const double mid = 0.5 * (lo + hi);
    if (t_upper_tail(mid, dof) > tail)
      lo = mid;
    else
      hi = mid;
  }
  const double t = 0.5 * (lo + hi);
  return p > 0.5 ? t : -t;
}

/* ---- eq. 16 -------------------------------------------------------------------------- */

void grind_id_options_default(grind_id_options* opt) {
  memset(opt, 0, sizeof *opt);
  opt->method = GRIND_ID_OLS;
  opt->confidence = 0.95;
  opt->tuning = 0.0;
  opt->outlier_z = 3.0;
  opt->max_iter = 100;
  opt->tol = 1e-12;
}

static int positive(double v) { return isfinite(v) && v > 0.0; }

static int cmp_double(const void* a, const void* b) {
  const double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
}

/* 1.4826 median |r|: the normal-consistent median absolute residual. */
static double mad_scale(const double* r, int m, double* scratch) {
  for (int i = 0; i < m; i++) scratch[i] = fabs(r[i]);
  qsort(scratch, (size_t)m, sizeof *scratch, cmp_double);
  const double med = (m % 2) ? scratch[m / 2] : 0.5 * (scratch[m / 2 - 1] + scratch[m / 2]);
  return 1.4826 * med;
}

static double robust_weight(int method, double r, double c_s) {
  const double u = fabs(r) / c_s;
  if (method == GRIND_ID_HUBER) return u <= 1.0 ? 1.0 : 1.0 / u;
  if (u >= 1.0) return 0.0; /* Tukey */
  const double v = 1.0 - u * u;
  return v * v;
}

/* Weighted least squares: theta minimising sum w (y - M theta)^2, and (M^T W M)^-1. */
static int wls(int m, const double* M, const double* y, const double* w, double* Mw,
               double* yw, double* theta, double* cov_unscaled) {
  for (int i = 0; i < m; i++) {
    const double sw = sqrt(w[i]);
    for (int j = 0; j < NPAR; j++) Mw[NPAR * i + j] = sw * M[NPAR * i + j];
    yw[i] = sw * y[i];
  }
  return grind_la_lstsq(m, NPAR, Mw, yw, theta, cov_unscaled);
}

static void residuals(int m, const double* M, const double* y, const double* theta, double* r) {
  for (int i = 0; i < m; i++)
    r[i] = y[i] - (M[NPAR * i] * theta[0] + M[NPAR * i + 1] * theta[1] +
                   M[NPAR * i + 2] * theta[2]);
}

int grind_identify(const grind_id_pass* passes, int npasses, const grind_id_options* opt,
                   grind_id_result* res, grind_id_residual* resid, char* err, size_t errsz) {
  if (!passes || !res)
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_identify: NULL passes or result");
  grind_id_options o;
  if (opt)
    o = *opt;
  else
    grind_id_options_default(&o);
  if (o.method < GRIND_ID_OLS || o.method > GRIND_ID_TUKEY)
    return grind_fail(err, errsz, GRIND_EINVAL, "method = %d: allowed are 0 (OLS), 1 (Huber), 2 (Tukey)",
                o.method);
  if (!(o.confidence > 0.0 && o.confidence < 1.0))
    return grind_fail(err, errsz, GRIND_EINVAL, "confidence = %g: must be in (0, 1)", o.confidence);
  if (!(o.outlier_z > 0.0) || !(o.tuning >= 0.0) || !isfinite(o.tuning) || o.max_iter < 1 ||
      !(o.tol > 0.0))
    return grind_fail(err, errsz, GRIND_EINVAL,
                "outlier_z = %g, tuning = %g, max_iter = %d, tol = %g: need outlier_z > 0, "
                "tuning >= 0 (0: default), max_iter >= 1, tol > 0",
                o.outlier_z, o.tuning, o.max_iter, o.tol);
  if (npasses < NPAR)
    return grind_fail(err, errsz, GRIND_EINVAL,
                "%d pass%s: eq. 16 has 3 unknowns (ln K, eps, ln mu); at least 3 passes "
                "are needed",
                npasses, npasses == 1 ? "" : "es");
  for (int i = 0; i < npasses; i++) {
    const grind_id_pass* p = &passes[i];
    const struct { const char* name; double v; } f[] = {
        {"fn_N", p->fn_N}, {"ft_N", p->ft_N}, {"table_speed_m_per_s", p->table_speed_m_per_s},
        {"wheel_speed_m_per_s", p->wheel_speed_m_per_s}, {"infeed_m", p->infeed_m},
        {"width_m", p->width_m}};
    for (size_t k = 0; k < sizeof f / sizeof f[0]; k++)
      if (!positive(f[k].v))
        return grind_fail(err, errsz, GRIND_EINVAL,
                    "pass %d: %s = %g: must be a positive finite number (eq. 16 takes logarithms)",
                    i, f[k].name, f[k].v);
  }

  const int m = 2 * npasses;
  /* One block: M (m x 3), Mw (m x 3), y, yw, r, w, scratch (m each), x (npasses). */
  double* mem = malloc(sizeof(double) * ((size_t)m * (2 * NPAR + 5) + (size_t)npasses));
  if (!mem) return grind_fail(err, errsz, GRIND_ENOMEM, "grind_identify: out of memory (%d passes)", npasses);
  double *M = mem, *Mw = M + m * NPAR, *y = Mw + m * NPAR, *yw = y + m, *r = yw + m,
         *w = r + m, *scratch = w + m, *x = scratch + m;
  int rc = GRIND_OK;

  /* Eqs. 14-15 with b on the left: lengths in mm (K in N/mm^2, see identify.h). */
  double xmin = INFINITY, xmax = -INFINITY;
  for (int i = 0; i < npasses; i++) {
    const grind_id_pass* p = &passes[i];
    const double b_mm = p->width_m * 1e3;
    const double h_mm = p->table_speed_m_per_s / p->wheel_speed_m_per_s * p->infeed_m * 1e3;
    x[i] = log(h_mm);
    xmin = fmin(xmin, x[i]);
    xmax = fmax(xmax, x[i]);
    const double rn[NPAR] = {1.0, x[i], 0.0}, rt[NPAR] = {1.0, x[i], -1.0};
    memcpy(&M[NPAR * (2 * i)], rn, sizeof rn);
    memcpy(&M[NPAR * (2 * i + 1)], rt, sizeof rt);
    y[2 * i] = log(p->fn_N / b_mm);
    y[2 * i + 1] = log(p->ft_N / b_mm);
  }
  if (xmax - xmin <= 1e-9 * fmax(1.0, fabs(xmax))) {
    rc = grind_fail(err, errsz, GRIND_EINVAL,
              "all %d passes have the same chip thickness h = Vw a / Vs = %.6g mm: eps cannot "
              "be told from K; vary the infeed, the table speed or the wheel speed",
              npasses, exp(xmax));
    goto done;
  }

  double theta[NPAR], C[NPAR * NPAR];
  for (int i = 0; i < m; i++) w[i] = 1.0;
  int la = wls(m, M, y, w, Mw, yw, theta, C);
  if (la != GRIND_LA_OK) {
    rc = grind_fail(err, errsz, GRIND_EINVAL, "eq. 16 least squares failed (linalg code %d)", la);
    goto done;
  }
  residuals(m, M, y, theta, r);

  int iterations = 0, converged = 1;
  double scale = 0.0;
  if (o.method != GRIND_ID_OLS) {
    /* Huber first; Tukey continues from the Huber solution (its objective is not convex,
     * so it needs a start near the bulk of the data). */
    const int stages[2] = {GRIND_ID_HUBER, GRIND_ID_TUKEY};
    const int nstages = o.method == GRIND_ID_TUKEY ? 2 : 1;
    for (int st = 0; st < nstages; st++) {
      const int meth = stages[st];
      const double c = (o.tuning > 0.0 && meth == o.method) ? o.tuning
                       : meth == GRIND_ID_HUBER            ? 1.345
                                                            : 4.685;
      converged = 0;
      for (int it = 0; it < o.max_iter; it++) {
        iterations++;
        scale = fmax(mad_scale(r, m, scratch), SCALE_FLOOR);
        for (int i = 0; i < m; i++) w[i] = robust_weight(meth, r[i], c * scale);
        double next[NPAR];
        la = wls(m, M, y, w, Mw, yw, next, C);
        if (la != GRIND_LA_OK) {
          rc = grind_fail(err, errsz, GRIND_EINVAL,
                    "robust fit: the weights leave too few informative rows to solve eq. 16 "
                    "(linalg code %d); try --robust huber or the plain fit",
                    la);
          goto done;
        }
        double move = 0.0;
        for (int j = 0; j < NPAR; j++) move = fmax(move, fabs(next[j] - theta[j]));
        memcpy(theta, next, sizeof theta);
        residuals(m, M, y, theta, r);
        if (move <= o.tol) {
          converged = 1;
          break;
        }
      }
    }
    scale = fmax(mad_scale(r, m, scratch), SCALE_FLOOR);
  }

  /* Covariance at the final weights. */
  int rows_used = 0;
  double wrss = 0.0;
  for (int i = 0; i < m; i++) {
    if (w[i] > 0.0) rows_used++;
    wrss += w[i] * r[i] * r[i];
  }
  const int dof = rows_used - NPAR;
  if (dof < 1) {
    rc = grind_fail(err, errsz, GRIND_EINVAL,
              "robust fit kept %d rows of %d: no degrees of freedom left for the standard errors",
              rows_used, m);
    goto done;
  }
  const double sigma = sqrt(wrss / dof);
  const double tq = grind_id_student_t_quantile(0.5 * (1.0 + o.confidence), dof);

  grind_id_result out;
  memset(&out, 0, sizeof out);
  memcpy(out.theta, theta, sizeof theta);
  for (int k = 0; k < NPAR * NPAR; k++) out.cov[k] = sigma * sigma * C[k];
  const double se[NPAR] = {sqrt(out.cov[0]), sqrt(out.cov[4]), sqrt(out.cov[8])};
  out.eps = theta[1];
  out.n = 1.0 - theta[1];
  out.K_J_per_mm3 = exp(theta[0]) / 1000.0;
  out.mu = exp(theta[2]);
  out.se_K_J_per_mm3 = out.K_J_per_mm3 * se[0];
  out.se_eps = se[1];
  out.se_n = se[1];
  out.se_mu = out.mu * se[2];
  out.ci_K_J_per_mm3[0] = exp(theta[0] - tq * se[0]) / 1000.0;
  out.ci_K_J_per_mm3[1] = exp(theta[0] + tq * se[0]) / 1000.0;
  out.ci_eps[0] = theta[1] - tq * se[1];
  out.ci_eps[1] = theta[1] + tq * se[1];
  out.ci_n[0] = 1.0 - out.ci_eps[1];
  out.ci_n[1] = 1.0 - out.ci_eps[0];
  out.ci_mu[0] = exp(theta[2] - tq * se[2]);
  out.ci_mu[1] = exp(theta[2] + tq * se[2]);
  out.sigma = sigma;
  out.scale = o.method == GRIND_ID_OLS ? 0.0 : scale;
  out.t_quantile = tq;
  out.dof = dof;
  out.npasses = npasses;
  out.iterations = iterations;
  out.converged = converged;

  /* Standardised residuals and outlier flags. */
  const double s_eff = fmax(o.method == GRIND_ID_OLS ? sigma : scale, SCALE_FLOOR);
  for (int i = 0; i < npasses; i++) {
    double z[2];
    for (int k = 0; k < 2; k++) {
      const int row = 2 * i + k;
      const double* mi = &M[NPAR * row];
      double z_i = r[row] / s_eff;
      if (o.method == GRIND_ID_OLS) {
        double h = 0.0; /* leverage m_i^T (M^T M)^-1 m_i */
        for (int a = 0; a < NPAR; a++)
          for (int b = 0; b < NPAR; b++) h += mi[a] * C[NPAR * a + b] * mi[b];
        z_i = h < 1.0 ? r[row] / (s_eff * sqrt(1.0 - h)) : 0.0;
      }
      z[k] = z_i;
    }
    const int flag = fabs(z[0]) > o.outlier_z || fabs(z[1]) > o.outlier_z;
    out.noutliers += flag;
    if (resid) {
      grind_id_residual* q = &resid[i];
      const double b_mm = passes[i].width_m * 1e3;
      q->ln_fn = r[2 * i];
      q->ln_ft = r[2 * i + 1];
      q->fn_model_N = exp(theta[0] + theta[1] * x[i]) * b_mm;
      q->ft_model_N = q->fn_model_N / out.mu;
      q->z_fn = z[0];
      q->z_ft = z[1];
      q->w_fn = w[2 * i];
      q->w_ft = w[2 * i + 1];
      q->outlier = flag;
    }
  }
  *res = out;

done:
  free(mem);
  return rc;
}

size_t grind_id_sizeof_pass(void) { return sizeof(grind_id_pass); }
size_t grind_id_sizeof_options(void) { return sizeof(grind_id_options); }
size_t grind_id_sizeof_residual(void) { return sizeof(grind_id_residual); }
size_t grind_id_sizeof_result(void) { return sizeof(grind_id_result); }
