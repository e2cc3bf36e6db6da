/*
 * identify.h -- offline identification of the force model from stable passes (paper §3).
 *
 * The paper calibrates K, n and mu on "static" single passes: the steady-state mean
 * forces of each pass, its table and wheel speed, and its ACTUAL infeed (the nominal
 * infeed less the machine and wheel deflection, measured with a dial gauge).  With the
 * nominal removal rate MRR = Vw a b (eq. 12), eq. 13 reads
 *
 *     Fn = K b h^eps,   Ft = Fn / mu,   h = Vw a / Vs,   eps = 1 - n,
 *
 * and its logarithm (eqs. 14-15) is linear in (ln K, eps, ln mu).  grind_identify stacks
 * one Fn row and one Ft row per pass (eq. 16) and solves it by least squares through the
 * Eigen shim (an SVD), optionally robustly (Huber or Tukey IRLS), with standard errors,
 * Student-t confidence intervals and per-pass residuals.
 *
 * Units.  Inputs are SI like the rest of libgrind.  The paper's K is "J/mm^3" with every
 * length in mm: Fn[N] = K_N_per_mm2 b[mm] h[mm]^eps, and K_N_per_mm2 = 1000 K_J_per_mm3
 * (1 J/mm^3 = 1000 N mm/mm^3).  The result gives K in J/mm^3, the paper's Table 2 unit
 * (25.99 J/mm^3) and the unit of the config key force.K_J_per_mm3; grind_config takes
 * K_J_per_m3 = 1e9 K_J_per_mm3 with chip_thickness_ref_m = 1e-3 (docs/model.md).  With
 * Table 2, a = 0.01 mm, Vw = 5 m/min, 1322 rpm on a 400 mm wheel and b = 57 mm this is
 * Fn = 148.7 N, Ft = 80.1 N.
 *
 * Eq. 16 is written with ln(K b) as its first unknown, for one wheel width.  Here each
 * row's b moves to the left side (ln(F/b)), so passes ground with different widths can
 * be mixed; for a common b the two forms give the same K, eps and mu.
 *
 * grind_identify allocates (it is an offline tool); nothing here runs in a step.
 */
#ifndef GRIND_IDENTIFY_H
#define GRIND_IDENTIFY_H

#include <stddef.h>

#include "grind/grind.h"

#ifdef __cplusplus
extern "C" {
#endif

/* One stable pass: its steady-state means and conditions, SI. */
typedef struct grind_id_pass {
  double fn_N;                /* mean normal force over the steady-state window, > 0 */
  double ft_N;                /* mean tangential force over the same window, > 0 */
  double table_speed_m_per_s; /* Vw, > 0 */
  double wheel_speed_m_per_s; /* Vs, the wheel's peripheral speed pi D rpm / 60, > 0 */
  double infeed_m;            /* a, the ACTUAL infeed (gauge, or nominal less deflection), > 0 */
  double width_m;             /* b, the ground width (the wheel's when it is all on the work), > 0 */
} grind_id_pass;

enum grind_id_method {
  GRIND_ID_OLS = 0,   /* ordinary least squares, as the paper */
  GRIND_ID_HUBER = 1, /* IRLS with Huber weights: w = min(1, c s / |r|) */
  GRIND_ID_TUKEY = 2, /* IRLS with Tukey's biweight: w = (1 - (r / c s)^2)^2 inside c s, else 0 */
};

typedef struct grind_id_options {
  int method;         /* enum grind_id_method */
  double confidence;  /* two-sided level of the confidence intervals, in (0, 1) */
  double tuning;      /* robust constant c in units of the robust scale s; 0: 1.345 (Huber),
                         4.685 (Tukey), the usual 95 %-efficiency values */
  double outlier_z;   /* a pass is flagged when the standardised residual of its Fn or Ft
                         row exceeds this in magnitude, > 0 */
  int max_iter;       /* IRLS iterations at most, >= 1 */
  double tol;         /* IRLS stops when no unknown moves by more than this, > 0 */
} grind_id_options;

/* The defaults: OLS, 95 %, outliers beyond 3 standardised residuals, 100 IRLS iterations
 * to 1e-12. */
GRIND_API void grind_id_options_default(grind_id_options* opt);

/* Per pass: how the fitted model explains it. */
typedef struct grind_id_residual {
  double ln_fn, ln_ft;           /* ln(measured) - ln(modelled); ~ relative residuals */
  double fn_model_N, ft_model_N; /* eq. 13 with the fitted parameters at the pass's a */
  double z_fn, z_ft;             /* standardised residuals (see grind_identify) */
  double w_fn, w_ft;             /* final IRLS weights (1 for OLS) */
  int outlier;                   /* |z_fn| or |z_ft| > outlier_z */
} grind_id_residual;

typedef struct grind_id_result {
  double K_J_per_mm3; /* the paper's K (Table 2: 25.99) */
  double eps;         /* eq. 13's exponent */
  double n;           /* 1 - eps (Table 2: 0.11569) */
  double mu;          /* Fn / Ft (Table 2: 1.8572) */
  /* The unknowns of eq. 16 as solved: theta = [ln(K_N_per_mm2), eps, ln mu], with
   * K_N_per_mm2 = 1000 K_J_per_mm3, and their covariance sigma^2 (M^T W M)^-1 (row-major). */
  double theta[3];
  double cov[9];
  /* Standard errors: eps and n directly; K and mu by the delta method (se = value x the
   * standard error of its logarithm). */
  double se_K_J_per_mm3, se_eps, se_n, se_mu;
  /* Confidence intervals at opt->confidence, t_quantile x standard error on the linear
   * unknowns; K's and mu's are the exponentials of their logarithms' intervals (so they
   * are not symmetric and never negative); n's is 1 - eps's. */
  double ci_K_J_per_mm3[2], ci_eps[2], ci_n[2], ci_mu[2];
  double sigma;       /* residual standard deviation of ln F: sqrt(sum w r^2 / dof) */
  double scale;       /* robust scale of the residuals, 1.4826 median|r| (0 for OLS) */
  double t_quantile;  /* Student t quantile (1 + confidence) / 2 at dof */
  int dof;            /* rows with a non-zero weight, less 3 */
  int npasses;
  int iterations;     /* IRLS iterations done (0 for OLS) */
  int converged;      /* 1 when the IRLS met tol (always 1 for OLS) */
  int noutliers;      /* passes flagged */
} grind_id_result;

/* Solves eq. 16 for the npasses passes.
 *
 * Rows: ln(Fn_i / b_i) = ln K + eps x_i and ln(Ft_i / b_i) = ln K + eps x_i - ln mu, with
 * x_i = ln(Vw_i a_i / Vs_i) and lengths in mm (see the file comment).  OLS: one SVD
 * least-squares solve; sigma^2 = RSS / (2 npasses - 3).  Huber / Tukey: IRLS from the OLS
 * solution (Tukey from the Huber one: its objective is not convex), the scale re-estimated
 * at each iteration as 1.4826 median|r|; the covariance is the weighted least squares one
 * at the final weights, sigma^2 (M^T W M)^-1 with sigma^2 = sum w r^2 / dof.
 * Standardised residuals: OLS r / (sigma sqrt(1 - h_ii)) (h_ii the leverage); robust
 * r / scale, the scale floored at 1e-6 (log units: a relative force error of 1 ppm), so a
 * fit exact to rounding flags nothing in any build.
 *
 * resid (npasses entries) may be NULL.  Returns GRIND_OK, or GRIND_EINVAL with a message
 * in err naming the pass (0-based index) and the value: fewer than 3 passes, a force,
 * speed, infeed or width that is not a positive finite number, bad options, or passes
 * whose chip thicknesses h are all the same (eps cannot be told from K); GRIND_ENOMEM.
 * res is written only on success. */
GRIND_API int grind_identify(const grind_id_pass* passes, int npasses,
                             const grind_id_options* opt, grind_id_result* res,
                             grind_id_residual* resid, char* err, size_t errsz);

/* The p quantile (0 < p < 1) of Student's t distribution with dof > 0 degrees of freedom
 * (NaN outside), from the regularised incomplete beta function; |error| < 1e-10. */
GRIND_API double grind_id_student_t_quantile(double p, double dof);

/* sizeof of the structs above, for bindings that mirror them. */
GRIND_API size_t grind_id_sizeof_pass(void);
GRIND_API size_t grind_id_sizeof_options(void);
GRIND_API size_t grind_id_sizeof_residual(void);
GRIND_API size_t grind_id_sizeof_result(void);

#ifdef __cplusplus
}
#endif
#endif /* GRIND_IDENTIFY_H */
