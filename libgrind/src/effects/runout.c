/*
 * runout.c -- geometric run-out of the wheel.
 *
 * The wheel's surface is a circle whose centre is offset by the amplitude from the
 * spindle axis, turning with the wheel: the lowest point moves by amplitude
 * sin(theta + phase) in Z and amplitude cos(theta + phase) in Y.
 */
#include <math.h>

#include "grind/effect.h"

enum { AMP, PHASE };

static const grind_effect_param params[] = {
    [AMP] = {"amplitude_um", "um", 1e-6, 0, 1e4, 0, 0, 0, "offset of the wheel's surface from its axis"},
    [PHASE] = {"phase_deg", "deg", M_PI / 180.0, -360, 360, 0, 0, 0, "angle of the offset at wheel angle 0"},
};

static void sees(const double* p, void* st, const grind_effect_ctx* c, grind_seen* s) {
  double a = c->wheel_angle_rad + p[PHASE];
  s->pose.y_m += p[AMP] * cos(a);
  s->pose.z_m += p[AMP] * sin(a);
}

const grind_effect_desc grind_effect_desc_runout = {
    .name = "runout",
    .summary = "geometric run-out: the wheel's surface turns off its axis",
    .order = 20,
    .nparams = 2,
    .params = params,
    .sees = sees,
};
