/*
 * compliance.c -- a workpiece / fixture compliance that varies along the table.
 *
 * The paper's §4.1 finds the mean force curved along the workpiece: the workpiece and its
 * fixture are not rigid.  A compliance c(y) in series with the contact (solved implicitly
 * in the step, like the contact stiffness of eqs. 8-10) gives the actual depth of cut
 *     a_act = a - Fn (1/k_m + 1/k_c + c(y)),   c(y) = shape(s) / k,
 *     s = (y - L/2) / (L/2)  (clamped to [-1, 1]),
 * shape = 1 - s^2 for a plate between supports (middle: softest in the middle) or s^2 for
 * overhangs (ends: softest at the ends); y is the wheel's lowest point, L the workpiece's
 * length.
 */
#include "grind/effect.h"

enum { K, PROFILE };
enum { MIDDLE, ENDS };

static const grind_effect_param params[] = {
    [K] = {"k_N_per_um", "N/um", 1e6, 0, 1e6, 1, 0, 30.0,
           "k: the stiffness where the compliance is largest"},
    [PROFILE] = {"profile", "", 1, 0, 1, 0, 0, MIDDLE,
                 "middle: a plate between supports (1 - s^2); ends: overhangs (s^2)",
                 "middle|ends"},
};

static void sees(const double* p, void* state, const grind_effect_ctx* c, grind_seen* s) {
  const double half = 0.5 * c->model->cfg.workpiece_length_m;
  double u = (s->pose.y_m - half) / half;
  if (u > 1) u = 1;
  if (u < -1) u = -1;
  const double shape = p[PROFILE] == ENDS ? u * u : 1 - u * u;
  s->compliance_m_per_N += shape / p[K];
}

const grind_effect_desc grind_effect_desc_compliance = {
    .name = "compliance",
    .summary = "workpiece/fixture compliance along the table, c(y) = shape(y) / k, in series "
               "with the contact (paper §4.1)",
    .order = 40,
    .nparams = 2,
    .params = params,
    .sees = sees,
};
