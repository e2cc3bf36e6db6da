/*
 * unbalance.c -- wheel unbalance (paper §4.2).
 *
 * A mass eccentricity e of a wheel of mass M spinning at omega is a rotating force
 * M e omega^2 on the spindle, at angle theta + phase in the Y-Z plane (theta the wheel
 * angle; Y component cos, Z component sin).  The paper grinds with 80, 160 and 240 um.
 * omega is the wheel's actual speed (the one the process sees: lower under spindle droop).
 */
#include <math.h>

#include "grind/effect.h"

enum { E, MASS, PHASE };

static const grind_effect_param params[] = {
    [E] = {"eccentricity_um", "um", 1e-6, 0, 1e4, 0, 0, 0,
           "mass eccentricity e (the paper tests 80, 160, 240 um)"},
    [MASS] = {"wheel_mass_kg", "kg", 1, 0, 1e4, 1, 0, 14.0,
              "M: 400 x 57 x 127 mm resin-bonded alumina at about 2.2 g/cm^3"},
    [PHASE] = {"phase_deg", "deg", M_PI / 180.0, -360, 360, 0, 0, 0,
               "angle of the heavy spot at wheel angle 0"},
};

static void force(const double* p, void* st, const grind_effect_ctx* c, double u[2]) {
  double w = c->seen->omega_rad_per_s;
  double f = p[MASS] * p[E] * w * w;
  double a = c->wheel_angle_rad + p[PHASE];
  u[0] += f * cos(a);
  u[1] += f * sin(a);
}

const grind_effect_desc grind_effect_desc_unbalance = {
    .name = "unbalance",
    .summary = "wheel unbalance: a rotating force M e omega^2 on the spindle (paper §4.2)",
    .order = 20,
    .nparams = 3,
    .params = params,
    .force = force,
};
