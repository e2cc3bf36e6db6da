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
 * exactly by safeguarded Newton iterations on measured engagements (each measurement a
 * cut that the next one replaces; see contact_solve below).  In the
 * static case it gives eq. 10's result, Fn = Fn*(a - Fn/Kc), independently of the mesh.
 * The solve is implicit because an explicit (previous-step) deflection diverges: the
 * z-buffer's stiffness dFn/d(delta) is l_c/(a dy) times Fn, some thousands of N/um,
 * far above any contact or machine stiffness.
 *
 * An energy scale (grind_step_scaled: the grit noise) multiplies the specific energy of
 * eqs. 1, 3, 5 for the step, in the contact solve and in the final forces alike, so the
 * deflection is that of the scaled force.
 */
#include "internal.h"

#include <math.h>
#include <string.h>

static int pose_ok(const grind_pose* p) {
  return isfinite(p->x_m) && isfinite(p->y_m) && isfinite(p->z_m) &&
         isfinite(p->omega_rad_per_s) && p->omega_rad_per_s > 0;
}

/* The contact solve's measurements are cuts.  The first cuts the footprint and keeps the
 * heights it overwrote (s->cut_undo); each further one, at another lift, cuts again from
 * those kept heights; the step's final cut is the last measurement when the solve ends at
 * its lift, and one more cut from the kept heights otherwise.  The cut sees the lift only
 * as a float (the wheel heights are floats relative to the datum), so a measurement at a
 * lift with the same float value as the one in the z-buffer is that one, not swept again.
 * In a steady cut the solve ends at the warm start's float lift (the Newton corrections
 * are far below the float spacing of the heights), so the step sweeps its footprint once,
 * as the rigid step does. */
typedef struct contact_solve {
  int cut;              /* the z-buffer holds a cut at cut_lift; s->cut_undo what it was */
  float cut_lift;
  double cut_fn, cut_dfn;
  grind_output cut_out; /* that cut's forces (eqs. 1-5, 7) */
} contact_solve;

/* Measures the footprint with the wheel lifted by x: g(x) = x - c Fn(x) and g'(x). */
static double measure(const grind_model* m, grind_state* s, const grind_footprint* fp,
                      double omega, double ec, double c, double x, double* gp,
                      contact_solve* cs) {
  const float xf = (float)x;
  if (!cs->cut || xf != cs->cut_lift) {
    grind_engage_cut(m, s, fp, xf, cs->cut ? GRIND_CUT_AGAIN : GRIND_CUT_SAVE);
    cs->cut = 1;
    cs->cut_lift = xf;
    cs->cut_fn = grind_force_eval(m, s, fp, omega, ec, &cs->cut_out, &cs->cut_dfn);
  }
  *gp = 1 - c * cs->cut_dfn;
  return x - c * cs->cut_fn;
}

/* Solves delta = c * Fn(delta) on the footprint and returns delta; the z-buffer then
 * holds the cut of the last measurement (cs).
 * g(x) = x - c Fn(x) rises (Fn falls as the wheel lifts), g(0) <= 0, and from any x0 with
 * g(x0) < 0 the point x0 + c Fn(x0) has g >= 0: one measurement at the warm start x0 (the
 * previous step's lift, moved on by its trend) brackets the root, and Newton with
 * bisection as a safeguard finishes it: in a steady cut the first measurement is usually
 * converged already, in a moving one (entry, exit, waviness) one more. */
static double solve_contact(const grind_model* m, grind_state* s, const grind_footprint* fp,
                            double omega, double ec, double c, double x0,
                            contact_solve* cs) {
  double gp, x = x0 > 0 ? x0 : 0;
  double g = measure(m, s, fp, omega, ec, c, x, &gp, cs);
  double lo, hi;
  if (g < 0) {
    lo = x;
    hi = x - g; /* x + c Fn(x) */
  } else {
    if (x == 0) return 0; /* nothing to cut: Fn(0) = 0 */
    lo = 0;
    hi = x;
  }
  /* Converged when the Newton correction is below 1e-6 of the lift: the cut resolves the
   * lift no finer than the float spacing of the heights (about 1e-12 m at 10 um from the
   * datum, 1e-6 of the 0.7 um lift of the reference cut), and below that g is the noise
   * of which segments round which way. */
  const double tol = fmax(1e-13, 1e-6 * (x - g > 0 ? x - g : x));
  for (int it = 0; it < 40; it++) {
    if (fabs(g) <= tol * gp || hi - lo <= 1e-13) return x;
    double next = x - g / gp;                 /* Newton on g, g' >= 1 */
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi); /* keep inside the bracket */
    double step = fabs(next - x);
    x = next;
    g = measure(m, s, fp, omega, ec, c, x, &gp, cs);
    if (g < 0) lo = x; else hi = x;
    if (step <= 1e-13) return x;
  }
  s->warnings[GRIND_WARN_CONTACT_NOCONV]++;
  return x;
}

int grind_step_scaled(const grind_model* m, grind_state* s, const grind_pose* p,
                      double extra_compliance, double ec) {
  if (!pose_ok(p) || !(isfinite(extra_compliance) && extra_compliance >= 0) ||
      !(isfinite(ec) && ec >= 0)) {
    s->warnings[GRIND_WARN_NONFINITE]++;
    s->trail_valid = 0;
    return GRIND_ENUMERIC;
  }
  grind_footprint fp;
  memset(&s->raw, 0, sizeof s->raw);
  const double c = m->contact_compliance_m_per_N + extra_compliance;
  double lift = 0;
  /* The warm start: the previous lift, moved on by its last change when the lift is
   * moving (entering or leaving the workpiece, waviness), so that the solve starts about
   * a second difference away from the root.  In a steady cut the change is a few float
   * spacings of noise and the previous lift itself is the better guess (the step's cut is
   * then usually the first measurement). */
  double x0 = s->prev_lift_m;
  const double trend = s->prev_lift_m - s->prev2_lift_m;
  if (fabs(trend) > 1e-5 * s->prev_lift_m) x0 = fmax(0.0, x0 + trend);
  /* Trim the trailing rows assuming the lift will not fall far below the previous one or
   * the warm start (see the retry below when it does). */
  double assumed = c > 0 ? fmax(0.0, fmin(x0, s->prev_lift_m) * (1 - 1e-4) - 1e-12) : 0.0;
  int engaged = grind_engage_prepare(m, s, p, assumed, &fp);
  /* An empty trimmed footprint says only that nothing is cut at the assumed lift: as the
   * wheel leaves the workpiece its lift relaxes and it cuts the rows behind deeper, so
   * look again with the lowest lift there is (0, the trim then holds for any lift). */
  if (!engaged && assumed > 0) {
    assumed = 0;
    engaged = grind_engage_prepare(m, s, p, assumed, &fp);
  }
  contact_solve cs;
  cs.cut = 0;
  if (engaged && c > 0) {
    lift = solve_contact(m, s, &fp, p->omega_rad_per_s, ec, c, x0, &cs);
    /* The trim holds only for a lift of at least the assumed one: if the lift fell
     * below it (the wheel leaving the workpiece, a falling force), take the cut back
     * and solve again on the rows that the lift found may still cut, and on every row
     * if it falls again. */
    for (int retry = 0; fp.trimmed && lift < assumed; retry++) {
      grind_engage_undo(m, s, &fp);
      cs.cut = 0;
      assumed = retry < 2 ? fmax(0.0, lift * (1 - 1e-3) - 1e-10) : -1;
      grind_engage_prepare(m, s, p, assumed, &fp);
      lift = solve_contact(m, s, &fp, p->omega_rad_per_s, ec, c, lift, &cs);
    }
  }
  if (engaged) {
    if (!cs.cut) {
      grind_engage_cut(m, s, &fp, (float)lift, GRIND_CUT); /* rigid */
      grind_force_eval(m, s, &fp, p->omega_rad_per_s, ec, &s->raw, NULL);
    } else if ((float)lift != cs.cut_lift) {
      grind_engage_cut(m, s, &fp, (float)lift, GRIND_CUT_AGAIN);
      grind_force_eval(m, s, &fp, p->omega_rad_per_s, ec, &s->raw, NULL);
    } else {
      s->raw = cs.cut_out; /* the last measurement was the step's cut */
    }
    s->raw.contact_deflection_m = lift;
    s->removed_m3 += s->raw.mrr_m3_per_s * m->cfg.dt_s;
  }
  /* What the next step may rely on (engage.c, trailing_reach). */
  double step_y = p->y_m - s->prev_y_m;
  s->trail_valid = s->step > 0 && p->x_m == s->prev_x_m && step_y != 0 &&
                   (step_y > 0) == (s->prev_dir > 0);
  if (step_y != 0) s->prev_dir = step_y > 0 ? 1 : -1;
  s->prev_x_m = p->x_m;
  s->prev_y_m = p->y_m;
  s->prev_zeff_m = p->z_m + lift;
  s->prev2_lift_m = s->prev_lift_m;
  s->prev_lift_m = lift;
  grind_filter_apply(m, s);
  s->step++;
  return GRIND_OK;
}

int grind_step_compliant(const grind_model* m, grind_state* s, const grind_pose* p,
                         double extra_compliance) {
  return grind_step_scaled(m, s, p, extra_compliance, 1.0);
}

int grind_step(const grind_model* m, grind_state* s, const grind_pose* p) {
  return grind_step_scaled(m, s, p, 0.0, 1.0);
}
