/*
 * test_loop_snapshot.c -- grind_loop_save / grind_loop_restore with a stateful effect.
 *
 * A closed loop (one 120 Hz wheel mode, 30 N/um in Z, ZOH) with the built-in unbalance and
 * a toy stateful effect -- a thermal growth that follows a first-order lag and moves the
 * wheel down -- grinds a pass; at half-way the loop is saved (and the process state
 * copied).  Restored and stepped on, every output and every structural displacement must
 * equal the uninterrupted run's, bit for bit (the reference is that run itself).  The
 * effect's state matters: restoring the loop but not the effect's state differs, so the
 * test would catch a snapshot that forgot it.
 */
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "grind/dynamics.h"
#include "grind/loop.h"

typedef struct growth {
  double tau_s, dt_s, target_m;  /* parameters */
  double x_m;                    /* state: the growth so far */
} growth;

static void growth_pose(void* self, const grind_loop_ctx* c, grind_pose* p) {
  growth* g = self;
  g->x_m += (g->target_m - g->x_m) * g->dt_s / g->tau_s;
  p->z_m -= g->x_m;
}
static void growth_save(const void* self, void* buf) { memcpy(buf, &((const growth*)self)->x_m, sizeof(double)); }
static void growth_restore(void* self, const void* buf) { memcpy(&((growth*)self)->x_m, buf, sizeof(double)); }

typedef struct row { double fn, ft, fz, dy, dz; } row;

static void run(grind_loop* L, const grind_model* m, const grind_pass* p, int64_t k0, int64_t k1,
                row* out) {
  for (int64_t k = k0; k < k1; k++) {
    grind_pose cmd;
    grind_pass_pose(m, p, k, &cmd);
    grind_loop_step(L, &cmd);
    row r = {L->state->out.fn_N, L->state->out.ft_N, L->state->out.fz_N, L->out.disp_y_m,
             L->out.disp_z_m};
    out[k - k0] = r;
  }
}

int main(void) {
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  grind_model m;
  grind_state *s, *s_half;
  if (fixture_make(&c, &m, &s) || fixture_make(&c, &m, &s_half)) return 1;
  grind_dyn_mode mode = {GRIND_DYN_WHEEL, GRIND_DYN_MODE_MASS, 120.0, 0.03, 0, {0.6, 0.8}, {0}};
  double w = 2 * M_PI * mode.f_hz;
  mode.mass_kg = 30e6 / (w * w);
  grind_dyn_spec spec;
  grind_dyn_spec_init(&spec);
  spec.kind = GRIND_DYN_MODAL;
  spec.nmodes = 1;
  spec.modes = &mode;
  grind_dyn* dyn;
  char err[256];
  if (grind_dyn_make(&spec, c.dt_s, GRIND_DYN_ZOH, &dyn, err, sizeof err) < 0) {
    fprintf(stderr, "%s\n", err);
    return 1;
  }
  grind_loop L;
  CHECK_EQ_INT(grind_loop_init(&L, &m, s, dyn, err, sizeof err), GRIND_OK);
  grind_unbalance ub = {80e-6, 14.0, 0.3};
  grind_effect e1 = grind_effect_unbalance(&ub);
  growth g = {0.05, c.dt_s, 2e-6, 0};
  grind_effect e2 = {.name = "growth", .self = &g, .pose = growth_pose,
                     .state_bytes = sizeof(double), .save = growth_save,
                     .restore = growth_restore};
  grind_effect bad = e2;
  bad.restore = NULL;
  CHECK_EQ_INT(grind_loop_add_effect(&L, &bad), GRIND_EINVAL);  /* state without a hook */
  CHECK_EQ_INT(grind_loop_add_effect(&L, &e1), GRIND_OK);
  CHECK_EQ_INT(grind_loop_add_effect(&L, &e2), GRIND_OK);
  size_t nb = grind_loop_save_bytes(&L);
  CHECK(nb > 2 * 8 + 8);   /* at least the mode's 2 states and the effect's 8 bytes */

  grind_pass p = fixture_pass(&kc);
  int64_t n = grind_pass_steps(&m, &p), half = n / 2;
  row* ref = calloc((size_t)n, sizeof *ref);
  row* again = calloc((size_t)n, sizeof *again);
  unsigned char* snap = malloc(grind_loop_save_bytes(&L));
  run(&L, &m, &p, 0, half, ref);
  grind_loop_save(&L, snap);
  grind_state_copy(&m, s_half, s);
  double g_half = g.x_m;
  run(&L, &m, &p, half, n, ref + half);

  /* 1. restored: the second half again, bit for bit */
  CHECK_EQ_INT(grind_loop_restore(&L, snap), GRIND_OK);
  grind_state_copy(&m, s, s_half);
  CHECK(g.x_m == g_half);
  run(&L, &m, &p, half, n, again + half);
  CHECK(memcmp(again + half, ref + half, sizeof(row) * (size_t)(n - half)) == 0);
  CHECK(ref[n - 1].dz != 0 && ref[half].fn > 0);   /* the structure and the cut were live */

  /* 2. the effect's state is part of it: perturb it after the restore, and it differs */
  CHECK_EQ_INT(grind_loop_restore(&L, snap), GRIND_OK);
  grind_state_copy(&m, s, s_half);
  g.x_m = 0;
  run(&L, &m, &p, half, n, again + half);
  CHECK(memcmp(again + half, ref + half, sizeof(row) * (size_t)(n - half)) != 0);

  /* 3. a non-finite structure state is refused (layout: loop, structure states, effects) */
  double nan = NAN;
  memcpy(snap + nb - 8 - 2 * 8, &nan, sizeof nan);
  CHECK_EQ_INT(grind_loop_restore(&L, snap), GRIND_EINVAL);

  free(ref);
  free(again);
  free(snap);
  grind_dyn_free(dyn);
  grind_state_free(s);
  grind_state_free(s_half);
  return check_status();
}
