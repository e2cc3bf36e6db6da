/*
 * thermal.c -- thermal growth of the workpiece surface towards the wheel.
 *
 * The grinding power P = T omega (the spindle torque times the wheel speed the process
 * saw) heats the workpiece near the contact; its surface grows towards the wheel by
 * delta, first order in P:
 *     tau d(delta)/dt = g P - delta,
 * so that under a constant power delta -> g P with time constant tau.  The process sees
 * the wheel delta deeper (the pose's Z falls by delta).  delta is stepped exactly for P
 * held over the step (the after hook, with the step's power):
 *     delta_{k+1} = delta_k + (g P_k - delta_k) (1 - exp(-dt / tau)).
 * It carries over from stroke to stroke, decaying with tau over a return between strokes
 * (no power: grind_return, grind/source.h).
 */
#include <math.h>

#include "grind/effect.h"

enum { GAIN, TAU };

static const grind_effect_param params[] = {
    [GAIN] = {"gain_um_per_kW", "um/kW", 1e-6 / 1e3, 0, 1e4, 0, 0, 2.0,
              "g: steady growth per kW of grinding power"},
    [TAU] = {"tau_s", "s", 1, 0, 1e5, 1, 0, 2.0, "time constant of the growth"},
};

typedef struct thermal_state {
  double delta_m;
} thermal_state;

static void sees(const double* p, void* state, const grind_effect_ctx* c, grind_seen* s) {
  const thermal_state* st = state;
  s->pose.z_m -= st->delta_m;
}

static void after(const double* p, void* state, const grind_effect_ctx* c, const grind_load* l) {
  thermal_state* st = state;
  st->delta_m += (p[GAIN] * l->power_W - st->delta_m) * -expm1(-l->dt_s / p[TAU]);
}

const grind_effect_desc grind_effect_desc_thermal = {
    .name = "thermal",
    .summary = "thermal growth of the workpiece towards the wheel, first order in the "
               "grinding power: tau d(delta)/dt = g P - delta",
    .order = 30,
    .nparams = 2,
    .params = params,
    .state_bytes = sizeof(thermal_state),
    .sees = sees,
    .after = after,
};
