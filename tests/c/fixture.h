/*
 * fixture.h -- the small cut that the process tests grind, and a pass that averages it.
 *
 * A 30 mm long workpiece as wide as the 57 mm wheel keeps a pass to a few thousand steps
 * (tens of milliseconds) while the cut is still long enough for a steady state: the wheel
 * is fully engaged from about one contact length (<= 3 mm here) after entry until it
 * leaves, so the middle half of the pass steps is steady.
 */
#ifndef GRIND_TEST_FIXTURE_H
#define GRIND_TEST_FIXTURE_H

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "grind/grind.h"

/* One of the paper's Table 1 cutting conditions, in its shop units. */
typedef struct cut_case {
  double infeed_mm;
  double table_m_per_min;
  double rpm;
} cut_case;

static inline double fixture_vw(const cut_case* k) { return k->table_m_per_min / 60.0; }
static inline double fixture_omega(const cut_case* k) { return 2.0 * M_PI * k->rpm / 60.0; }

/* The paper's defaults on the small workpiece, with dt = dy / Vw (one row per step). */
static inline void fixture_config(grind_config* c, const cut_case* k) {
  grind_config_default(c);
  c->workpiece_length_m = 0.030;
  c->workpiece_width_m = 0.057;
  c->dt_s = c->dy_m / fixture_vw(k);
}

/* A +Y pass of the case with the wheel's left face at x = 0. */
static inline grind_pass fixture_pass(const cut_case* k) {
  grind_pass p;
  memset(&p, 0, sizeof p);
  p.x_m = 0;
  p.z_m = -k->infeed_mm * 1e-3;
  p.table_speed_m_per_s = fixture_vw(k);
  p.omega_rad_per_s = fixture_omega(k);
  p.direction = 1;
  return p;
}

/* Makes the model and a state; prints the library's message and returns non-zero on error. */
static inline int fixture_make(const grind_config* c, grind_model* m, grind_state** s) {
  char err[256] = "";
  int rc = grind_model_make(c, m, err, sizeof err);
  if (rc != GRIND_OK) {
    fprintf(stderr, "grind_model_make: %s (%s)\n", err, grind_strerror(rc));
    return 1;
  }
  *s = grind_state_make(m, err, sizeof err);
  if (!*s) {
    fprintf(stderr, "grind_state_make: %s\n", err);
    return 1;
  }
  return 0;
}

/* Means over the middle half of a pass's steps. */
typedef struct pass_mean {
  double fn, ft, fy, fz;  /* filtered (s->out) */
  double fn_raw, ft_raw;  /* unfiltered (s->raw) */
  double mrr, cells, deflection;
  int64_t steps;          /* steps of the whole pass */
  int64_t samples;        /* steps averaged */
  int failed_steps;       /* grind_step calls that did not return GRIND_OK */
} pass_mean;

/* Runs the whole pass step by step (grind_step_compliant with the extra compliance c,
 * 0 for grind_step's behaviour) and averages the middle half of its steps into *pm. */
static inline void fixture_run_pass(const grind_model* m, grind_state* s, const grind_pass* pass,
                                    double c, pass_mean* pm) {
  memset(pm, 0, sizeof *pm);
  pm->steps = grind_pass_steps(m, pass);
  const int64_t k0 = pm->steps / 4, k1 = 3 * pm->steps / 4;
  for (int64_t k = 0; k < pm->steps; k++) {
    grind_pose p;
    grind_pass_pose(m, pass, k, &p);
    int rc = c > 0 ? grind_step_compliant(m, s, &p, c) : grind_step(m, s, &p);
    if (rc != GRIND_OK) pm->failed_steps++;
    if (k < k0 || k >= k1) continue;
    pm->fn += s->out.fn_N;
    pm->ft += s->out.ft_N;
    pm->fy += s->out.fy_N;
    pm->fz += s->out.fz_N;
    pm->fn_raw += s->raw.fn_N;
    pm->ft_raw += s->raw.ft_N;
    pm->mrr += s->out.mrr_m3_per_s;
    pm->cells += s->out.engaged_cells;
    pm->deflection += s->out.contact_deflection_m;
    pm->samples++;
  }
  const double inv = pm->samples > 0 ? 1.0 / (double)pm->samples : 0.0;
  pm->fn *= inv;
  pm->ft *= inv;
  pm->fy *= inv;
  pm->fz *= inv;
  pm->fn_raw *= inv;
  pm->ft_raw *= inv;
  pm->mrr *= inv;
  pm->cells *= inv;
  pm->deflection *= inv;
}

#endif
