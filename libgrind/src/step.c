/*
 * step.c -- one time step of the process: engage, force, contact compliance, filter.
 *
 * Contact stiffness (paper §2.4, eqs. 8-10).  The paper lets every segment yield by
 * f_n^i/Kc within the step (eq. 9) and solves that in closed form (eq. 10).  Applied per
 * element and per step, that closed form depends on dx, dy and dt (the element's removal
 * per step shrinks with dt while its deflection does not).  We keep its physics, a spring
 * in series between the wheel and the cut, but apply it to the wheel as a whole: within
 * the step the wheel's cutting surface yields by delta = c * Fn(delta), with c = 1/Kc (plus
 * any direct machine compliance given by the caller), and we solve that fixed point
 * exactly by safeguarded Newton iterations on measured (not yet cut) engagements.  In the
 * static case it gives eq. 10's result, Fn = Fn*(a - Fn/Kc), independently of the mesh.
 * The solve is implicit because an explicit (previous-step) deflection diverges: the
 * z-buffer's stiffness dFn/d(delta) is l_c/(a dy) times Fn, some thousands of N/um,
 * far above any contact or machine stiffness.
 */
#include "internal.h"

#include <math.h>
#include <string.h>

static int pose_ok(const grind_pose* p) {
  return isfinite(p->x_m) && isfinite(p->y_m) && isfinite(p->z_m) &&
         isfinite(p->omega_rad_per_s) && p->omega_rad_per_s > 0;
}

/* Solves delta = c * Fn(delta) on the footprint (nothing is cut) and returns delta. */
static double solve_contact(const grind_model* m, grind_state* s, const grind_footprint* fp,
                            double omega, double c) {
  grind_output tmp;
  double dfn;
  grind_engage_cut(m, s, fp, 0.0f, 0);
  double f0 = grind_force_eval(m, s, fp, omega, &tmp, &dfn);
  if (!(f0 > 0)) return 0.0;
  double lo = 0, hi = c * f0, x = 0, g = -c * f0, gp = 1 - c * dfn;
  const double tol = fmax(1e-13, 1e-7 * hi);
  for (int it = 0; it < 40; it++) {
    double next = x - g / gp;                 /* Newton on g(x) = x - c Fn(x), g' >= 1 */
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi); /* keep inside the bracket */
    double step = fabs(next - x);
    x = next;
    grind_engage_cut(m, s, fp, (float)x, 0);
    double f = grind_force_eval(m, s, fp, omega, &tmp, &dfn);
    g = x - c * f;
    gp = 1 - c * dfn;
    if (g < 0) lo = x; else hi = x;
    if (fabs(g) <= tol || step <= 1e-13 || hi - lo <= 1e-13) return x;
  }
  s->warnings[GRIND_WARN_CONTACT_NOCONV]++;
  return x;
}

int grind_step_compliant(const grind_model* m, grind_state* s, const grind_pose* p,
                         double extra_compliance) {
  if (!pose_ok(p) || !(isfinite(extra_compliance) && extra_compliance >= 0)) {
    s->warnings[GRIND_WARN_NONFINITE]++;
    return GRIND_ENUMERIC;
  }
  grind_footprint fp;
  memset(&s->raw, 0, sizeof s->raw);
  if (grind_engage_prepare(m, s, p, &fp)) {
    const double c = m->contact_compliance_m_per_N + extra_compliance;
    double lift = c > 0 ? solve_contact(m, s, &fp, p->omega_rad_per_s, c) : 0.0;
    grind_engage_cut(m, s, &fp, (float)lift, 1);
    grind_force_eval(m, s, &fp, p->omega_rad_per_s, &s->raw, NULL);
    s->raw.contact_deflection_m = lift;
    s->removed_m3 += s->raw.mrr_m3_per_s * m->cfg.dt_s;
  }
  grind_filter_apply(m, s);
  s->step++;
  return GRIND_OK;
}

int grind_step(const grind_model* m, grind_state* s, const grind_pose* p) {
  return grind_step_compliant(m, s, p, 0.0);
}
