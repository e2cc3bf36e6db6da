/*
 * droop.c -- spindle droop: the wheel slows under the grinding torque.
 *
 * A spindle drive of speed droop d (the steady speed lost per N m of load torque) and
 * inertia J settles under a torque T to Omega0 - d T, first order with time constant
 * tau = J d (J dOmega/dt = -T - (Omega - Omega0) / d):
 *     tau dDelta/dt = d T - Delta,   Omega = Omega0 - Delta,
 * stepped exactly for T held over the step (the after hook, with the step's torque).  The
 * process sees Omega: the actual wheel speed enters eqs. 1-5 (the chip thickness and the
 * force), and the wheel turns by it.  Without load it recovers towards Omega0.
 */
#include <math.h>

#include "grind/effect.h"

enum { D, J };

static const grind_effect_param params[] = {
    [D] = {"rpm_per_Nm", "rpm/(N m)", 2.0 * M_PI / 60.0, 0, 1e4, 0, 0, 2.0,
           "d: the steady speed lost per N m of grinding torque"},
    [J] = {"inertia_kg_m2", "kg m^2", 1, 0, 1e4, 1, 0, 0.5,
           "J: the spindle's and the wheel's inertia"},
};

typedef struct droop_state {
  double delta_rad_per_s;       /* Omega0 - Omega */
} droop_state;

static void sees(const double* p, void* state, const grind_effect_ctx* c, grind_seen* s) {
  s->pose.omega_rad_per_s -= ((const droop_state*)state)->delta_rad_per_s;
}

static void after(const double* p, void* state, const grind_effect_ctx* c, const grind_load* l) {
  droop_state* st = state;
  double tau = p[J] * p[D];
  double target = p[D] * l->raw->torque_Nm;
  st->delta_rad_per_s += tau > 0 ? (target - st->delta_rad_per_s) * -expm1(-l->dt_s / tau)
                                 : target - st->delta_rad_per_s; /* d = 0: no droop */
}

/* The wheel must keep turning forwards under any torque the step can see: d T < Omega0
 * is the caller's business (the process refuses omega <= 0 with a counted warning). */
const grind_effect_desc grind_effect_desc_droop = {
    .name = "droop",
    .summary = "spindle droop: the wheel speed falls to Omega0 - d T under the torque T, "
               "first order with tau = J d",
    .order = 20,
    .nparams = 2,
    .params = params,
    .state_bytes = sizeof(droop_state),
    .sees = sees,
    .after = after,
};
