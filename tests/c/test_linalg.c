/*
 * test_linalg.c -- the Eigen shim (libgrind/src/linalg.h) against closed forms.
 *
 * The shim is private, so this test links the static library and includes src/.  It
 * checks the zero-order hold of a damped oscillator (Phi = e^{A dt} and Gamma in closed
 * form, with the units of a real machine so that the balancing matters), the largest
 * real part of known eigenvalues, and least squares with its unscaled covariance on a
 * problem whose answer is exact, plus the refusal codes.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "linalg.h"

#include "checkf.h"

static double rel(double got, double want, double scale) { return fabs(got - want) / scale; }

/* x'' + 2 zeta w x' + w^2 x = u / m, x = [q, q']: Phi and Gamma in closed form. */
static void zoh_oscillator(void) {
  const double m = 10, w = sqrt(3e7 / m), zeta = 0.03, dt = 1.2e-4;
  const double A[4] = {0, 1, -w * w, -2 * zeta * w};
  const double B[2] = {0, 1 / m};
  double Phi[4], Gam[2];
  CHECK(grind_la_expm_zoh(2, 1, A, B, dt, Phi, Gam) == GRIND_LA_OK, "expm_zoh");
  const double s = zeta * w, wd = w * sqrt(1 - zeta * zeta), e = exp(-s * dt);
  const double c = cos(wd * dt), sn = sin(wd * dt);
  const double P[4] = {e * (c + s / wd * sn), e * sn / wd, -w * w * e * sn / wd,
                       e * (c - s / wd * sn)};
  /* Gamma = A^{-1} (Phi - I) B: the step response over dt */
  const double G0 = (1 - P[0]) / (m * w * w), G1 = P[1] / m;
  double worst = 0;
  worst = fmax(worst, rel(Phi[0], P[0], 1));
  worst = fmax(worst, rel(Phi[1], P[1], fabs(P[1])));
  worst = fmax(worst, rel(Phi[2], P[2], fabs(P[2])));
  worst = fmax(worst, rel(Phi[3], P[3], 1));
  worst = fmax(worst, rel(Gam[0], G0, fabs(G0)));
  worst = fmax(worst, rel(Gam[1], G1, fabs(G1)));
  printf("expm_zoh oscillator (w dt = %.2f): worst relative error %.3g\n", w * dt, worst);
  CHECK(worst < 1e-11, "ZOH of the oscillator: relative error %.3g", worst);
  CHECK(grind_la_expm_zoh(2, 1, A, B, 0, Phi, Gam) == GRIND_LA_EINVAL, "dt = 0");
  const double Abad[4] = {0, NAN, 0, 0};
  CHECK(grind_la_expm_zoh(2, 1, Abad, B, dt, Phi, Gam) == GRIND_LA_ENONFINITE, "NaN");
  CHECK(grind_la_expm_zoh(0, 2, NULL, NULL, dt, NULL, NULL) == GRIND_LA_OK, "n = 0");
}

static void eigenvalues(void) {
  /* block diagonal: eigenvalues -1 +- 2j, and -0.5 */
  const double A[9] = {-1, 2, 0, -2, -1, 0, 0, 0, -0.5};
  double re = 0;
  CHECK(grind_la_max_real_eig(3, A, &re) == GRIND_LA_OK && fabs(re + 0.5) < 1e-12,
        "max re %g", re);
  const double U[4] = {0.1, 1, 0, -3};   /* upper triangular: 0.1 and -3 */
  CHECK(grind_la_max_real_eig(2, U, &re) == GRIND_LA_OK && fabs(re - 0.1) < 1e-12,
        "max re %g", re);
  CHECK(grind_la_max_real_eig(0, U, &re) == GRIND_LA_EINVAL, "n = 0");
}

static void least_squares(void) {
  /* y = 2 + 3 t exactly, t = 0..4, plus a third column with units 1e6 apart */
  double M[5 * 3], b[5], x[3], cov[9];
  for (int i = 0; i < 5; i++) {
    M[3 * i + 0] = 1;
    M[3 * i + 1] = i;
    M[3 * i + 2] = 1e6 * i * i;
    b[i] = 2 + 3 * i - 4e-6 * 1e6 * i * i;
  }
  CHECK(grind_la_lstsq(5, 3, M, b, x, cov) == GRIND_LA_OK, "lstsq");
  CHECK(fabs(x[0] - 2) < 1e-10 && fabs(x[1] - 3) < 1e-10 && fabs(x[2] + 4e-6) < 1e-16,
        "x = %.15g %.15g %.15g", x[0], x[1], x[2]);
  /* (M^T M)^{-1} for the two-column case in closed form: [[sum t^2, -sum t], [-sum t, n]] / det */
  double M2[10], b2[5], x2[2], c2[4];
  for (int i = 0; i < 5; i++) {
    M2[2 * i] = 1;
    M2[2 * i + 1] = i;
    b2[i] = 2 + 3 * i + (i % 2 ? 0.1 : -0.1);
  }
  CHECK(grind_la_lstsq(5, 2, M2, b2, x2, c2) == GRIND_LA_OK, "lstsq 2");
  const double st = 10, st2 = 30, n = 5, det = n * st2 - st * st;
  const double want[4] = {st2 / det, -st / det, -st / det, n / det};
  for (int e = 0; e < 4; e++)
    CHECK(fabs(c2[e] - want[e]) < 1e-12, "cov[%d] = %.15g, want %.15g", e, c2[e], want[e]);
  /* rank deficient: two equal columns */
  for (int i = 0; i < 5; i++) M2[2 * i + 1] = 1;
  CHECK(grind_la_lstsq(5, 2, M2, b2, x2, NULL) == GRIND_LA_ESINGULAR, "rank deficient");
  CHECK(grind_la_lstsq(1, 2, M2, b2, x2, NULL) == GRIND_LA_EINVAL, "rows < cols");
  b2[2] = NAN;
  CHECK(grind_la_lstsq(5, 2, M2, b2, x2, NULL) == GRIND_LA_ENONFINITE, "NaN");
}

int main(void) {
  zoh_oscillator();
  eigenvalues();
  least_squares();
  if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
  return failures ? 1 : 0;
}
