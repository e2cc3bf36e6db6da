/*
 * paper.h -- the tests' oracle: the paper's static results, written out independently.
 *
 * Nothing here includes libgrind.  The expected values of the tests come from these
 * formulas in the paper's own shop units (Table 2: K in J/mm^3 = 1000 N/mm^2 per
 * 1 J/mm^3, widths and depths in mm), never from running the code under test, so that a
 * unit slip inside the library shows up as a failure instead of being copied into the
 * expectation.
 */
#ifndef GRIND_TEST_PAPER_H
#define GRIND_TEST_PAPER_H

#include <math.h>

#define PAPER_K_N_PER_MM2 25990.0 /* Table 2: 25.99 J/mm^3 */
#define PAPER_N 0.11569           /* Table 2 */
#define PAPER_MU 1.8572           /* Table 2: Fn / Ft (eqs. 15-16) */
#define PAPER_WHEEL_D_MM 400.0    /* 400x57x127 wheel */
#define PAPER_WHEEL_B_MM 57.0

/* Wheel peripheral speed Vs = pi D rpm / 60, in m/s for D in m. */
static inline double paper_vs(double diameter_m, double rpm) {
  return M_PI * diameter_m * rpm / 60.0;
}

/* Eq. 13: Fn = K b (Vw a / Vs)^(1 - n), K in N/mm^2, b and a in mm, Vw and Vs in the
 * same unit; the result in N. */
static inline double paper_fn13(double b_mm, double a_mm, double vw, double vs) {
  return PAPER_K_N_PER_MM2 * b_mm * pow(vw * a_mm / vs, 1.0 - PAPER_N);
}

/* Eqs. 8-10 in the static case: the contact yields by Fn/kc, so the actual depth is
 * a - Fn/kc and Fn = Fn13(a - Fn/kc).  Solved by bisection on [0, Fn13(a)], where
 * g(F) = F - Fn13(a - F/kc) goes from negative to positive.  kc in N/mm here. */
static inline double paper_fn_contact(double b_mm, double a_mm, double vw, double vs,
                                      double kc_N_per_mm) {
  double lo = 0, hi = paper_fn13(b_mm, a_mm, vw, vs);
  for (int it = 0; it < 200; it++) {
    double f = 0.5 * (lo + hi), depth = a_mm - f / kc_N_per_mm;
    double g = f - (depth > 0 ? paper_fn13(b_mm, depth, vw, vs) : 0.0);
    if (g < 0) lo = f; else hi = f;
  }
  return 0.5 * (lo + hi);
}

/* Contact length of a cut of depth a with a wheel of radius R: l_c = sqrt(2 R a). */
static inline double paper_contact_length(double radius, double depth) {
  return sqrt(2.0 * radius * depth);
}

#endif
