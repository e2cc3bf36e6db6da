/*
 * wear.c -- wheel wear: the radius the wheel loses to the volume it removes.
 *
 * With the grinding ratio G (workpiece volume removed per wheel volume worn), removing V
 * wears a layer of V / G off the wheel's periphery, 2 pi R b around and b wide, so its
 * radius falls by
 *     dR = V / (G 2 pi R b),
 * and the lowest point rises by dR: the process sees the wheel dR higher.  V is the
 * volume removed since the start (the steps' MRR dt, from the after hook); the wear
 * carries over from pass to pass.
 */
#include <math.h>

#include "grind/effect.h"

enum { G };

static const grind_effect_param params[] = {
    [G] = {"G_ratio", "1", 1, 0, 1e7, 1, 0, 50.0,
           "grinding ratio: workpiece volume removed per wheel volume worn"},
};

typedef struct wear_state {
  double removed_m3;            /* V since the start */
} wear_state;

static void sees(const double* p, void* state, const grind_effect_ctx* c, grind_seen* s) {
  const wear_state* st = state;
  const grind_model* m = c->model;
  s->pose.z_m += st->removed_m3 / (p[G] * 2.0 * M_PI * m->radius_m * m->cfg.wheel_width_m);
}

static void after(const double* p, void* state, const grind_effect_ctx* c, const grind_load* l) {
  ((wear_state*)state)->removed_m3 += l->removed_m3;
}

const grind_effect_desc grind_effect_desc_wear = {
    .name = "wear",
    .summary = "wheel wear: the radius falls by V / (G 2 pi R b) with the volume V removed",
    .order = 20,
    .nparams = 1,
    .params = params,
    .state_bytes = sizeof(wear_state),
    .sees = sees,
    .after = after,
};
