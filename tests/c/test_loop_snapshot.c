/*
 * test_loop_snapshot.c -- grind_loop_save / grind_loop_restore with a stateful effect.
 *
 * A closed loop (one 120 Hz wheel mode, 30 N/um in Z, ZOH) with the registry's unbalance
 * and thermal growth (a stateful, load-dependent effect: it follows the step's power and
 * moves the wheel down) grinds a pass; at half-way the loop is saved (and the process state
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

typedef struct row { double fn, ft, fz, dy, dz; } row;

static void run(const grind_loop_model* lm, grind_loop_data* ld, grind_state* s,
                const grind_pass* p, int64_t k0, int64_t k1, row* out) {
  for (int64_t k = k0; k < k1; k++) {
    grind_pose cmd;
    grind_pass_pose(lm->model, p, k, &cmd);
    grind_loop_step(lm, ld, s, &cmd);
    row r = {s->out.fn_N, s->out.ft_N, s->out.fz_N, ld->out.disp_y_m, ld->out.disp_z_m};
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
  grind_loop_model lm;
  grind_loop_data ld;
  CHECK_EQ_INT(grind_loop_model_init(&lm, &m, dyn, err, sizeof err), GRIND_OK);
  const grind_effect_desc* ub = grind_effect_find("unbalance");
  const grind_effect_desc* th = grind_effect_find("thermal");
  CHECK(ub != NULL && th != NULL);
  double ub_si[3], th_si[2];
  double ub_keys[3] = {80, 14.0, 17.0}, th_keys[2] = {1.0, 0.05}; /* about 2 um at 2.2 kW */
  CHECK_EQ_INT(grind_effect_params_si(ub, ub_keys, ub_si, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_effect_params_si(th, th_keys, th_si, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_loop_add_effect(&lm, ub, ub_si, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_loop_add_effect(&lm, th, th_si, err, sizeof err), GRIND_OK);
  grind_loop_reset(&lm, &ld);
  const int th_state = lm.effects[1].state_offset;
  size_t nb = grind_loop_save_bytes(&lm);
  CHECK(nb == sizeof ld + 2 * 8);   /* the data and the mode's 2 states */

  grind_pass p = fixture_pass(&kc);
  int64_t n = grind_pass_steps(&m, &p), half = n / 2;
  row* ref = calloc((size_t)n, sizeof *ref);
  row* again = calloc((size_t)n, sizeof *again);
  unsigned char* snap = malloc(nb);
  run(&lm, &ld, s, &p, 0, half, ref);
  grind_loop_save(&lm, &ld, snap);
  grind_state_copy(&m, s_half, s);
  double g_half = ld.effect_state[th_state];
  CHECK(g_half > 1e-7);              /* the growth is under way (tenths of um) */
  run(&lm, &ld, s, &p, half, n, ref + half);

  /* 1. restored: the second half again, bit for bit */
  CHECK_EQ_INT(grind_loop_restore(&lm, &ld, snap), GRIND_OK);
  grind_state_copy(&m, s, s_half);
  CHECK(ld.effect_state[th_state] == g_half);
  run(&lm, &ld, s, &p, half, n, again + half);
  CHECK(memcmp(again + half, ref + half, sizeof(row) * (size_t)(n - half)) == 0);
  CHECK(ref[n - 1].dz != 0 && ref[half].fn > 0);   /* the structure and the cut were live */

  /* 2. the effect's state is part of it: perturb it after the restore, and it differs */
  CHECK_EQ_INT(grind_loop_restore(&lm, &ld, snap), GRIND_OK);
  grind_state_copy(&m, s, s_half);
  ld.effect_state[th_state] = 0;
  run(&lm, &ld, s, &p, half, n, again + half);
  CHECK(memcmp(again + half, ref + half, sizeof(row) * (size_t)(n - half)) != 0);

  /* 3. a non-finite structure state is refused (layout: data, structure states) */
  double nan = NAN;
  memcpy(snap + nb - 2 * 8, &nan, sizeof nan);
  CHECK_EQ_INT(grind_loop_restore(&lm, &ld, snap), GRIND_EINVAL);

  free(ref);
  free(again);
  free(snap);
  grind_dyn_free(dyn);
  grind_state_free(s);
  grind_state_free(s_half);
  return check_status();
}
