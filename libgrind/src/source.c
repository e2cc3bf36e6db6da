/*
 * source.c -- setpoint sources (see grind/source.h): the pass programme and a table.
 */
#include "grind/source.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void grind_setpoint_path(const grind_setpoint* sp, int64_t j, grind_pose* cmd) {
  const double k = (double)(j - sp->ref_step);
  cmd->x_m = sp->cmd.x_m;
  cmd->y_m = sp->ref_y_m + sp->dref_y_m * k;
  cmd->z_m = sp->ref_z_m + sp->dref_z_m * k;
  cmd->omega_rad_per_s = sp->cmd.omega_rad_per_s;
}

/* ---- the programme ------------------------------------------------------------------ */

int grind_programme_source_make(grind_programme_source* ps, const grind_model* m,
                                const grind_pass* passes, int n, char* err, size_t errsz) {
  memset(ps, 0, sizeof *ps);
  if (n < 1) {
    if (err && errsz) snprintf(err, errsz, "programme: no stroke");
    return GRIND_EINVAL;
  }
  ps->model = m;
  ps->npasses = n;
  ps->passes = malloc((size_t)n * sizeof *ps->passes);
  ps->first = malloc((size_t)(n + 1) * sizeof *ps->first);
  ps->t0 = malloc((size_t)(n + 1) * sizeof *ps->t0);
  if (!ps->passes || !ps->first || !ps->t0) {
    grind_programme_source_free(ps);
    if (err && errsz) snprintf(err, errsz, "programme: out of memory for %d strokes", n);
    return GRIND_ENOMEM;
  }
  memcpy(ps->passes, passes, (size_t)n * sizeof *passes);
  ps->first[0] = 0;
  ps->t0[0] = 0;
  for (int i = 0; i < n; i++) {
    int64_t steps = grind_pass_steps(m, &passes[i]);
    ps->first[i + 1] = ps->first[i] + steps;
    ps->t0[i + 1] = ps->t0[i] + (double)steps * m->cfg.dt_s; /* as sim.py: t += n dt */
  }
  return GRIND_OK;
}

void grind_programme_source_free(grind_programme_source* ps) {
  free(ps->passes);
  free(ps->first);
  free(ps->t0);
  ps->passes = NULL;
  ps->first = NULL;
  ps->t0 = NULL;
}

static int programme_next(void* self, int64_t step, grind_setpoint* sp) {
  grind_programme_source* ps = self;
  if (step < 0) return GRIND_ERANGE;
  if (step >= ps->first[ps->npasses]) return 0;
  int i = ps->cursor;   /* steps come in order: the stroke is this one or a later one */
  if (i < 0 || i >= ps->npasses || step < ps->first[i]) i = 0;
  while (step >= ps->first[i + 1]) i++;
  ps->cursor = i;
  const grind_model* m = ps->model;
  const grind_pass* p = &ps->passes[i];
  const int64_t k = step - ps->first[i];
  grind_pass_pose(m, p, k, &sp->cmd);
  sp->t_s = ps->t0[i] + (double)k * m->cfg.dt_s;
  sp->segment_start = ps->first[i];
  sp->segment_end = ps->first[i + 1];
  sp->datum_z_m = p->z_m;
  /* grind_pass_pose's own line: y = y_start + (dir v dt) k, z held */
  sp->ref_step = ps->first[i];
  sp->ref_y_m = grind_pass_y_start(m, p);
  sp->dref_y_m = (p->direction >= 0 ? 1.0 : -1.0) * p->table_speed_m_per_s * m->cfg.dt_s;
  sp->ref_z_m = p->z_m;
  sp->dref_z_m = 0;
  return 1;
}

static void programme_save(const void* self, void* buf) {
  memcpy(buf, &((const grind_programme_source*)self)->cursor, sizeof(int));
}
static void programme_restore(void* self, const void* buf) {
  memcpy(&((grind_programme_source*)self)->cursor, buf, sizeof(int));
}

grind_source grind_programme_source_as_source(grind_programme_source* ps) {
  grind_source s = {"programme", ps, programme_next, sizeof(int), programme_save,
                    programme_restore};
  return s;
}

/* ---- a table of poses ---------------------------------------------------------------- */

static int table_next(void* self, int64_t step, grind_setpoint* sp) {
  const grind_table_source* ts = self;
  if (step < 0) return GRIND_ERANGE;
  if (step >= ts->n) return 0;
  const grind_pose* p = &ts->poses[step];
  const grind_pose* q = step + 1 < ts->n ? &ts->poses[step + 1] : p;
  sp->cmd = *p;
  sp->t_s = (double)step * ts->model->cfg.dt_s;
  sp->segment_start = 0;
  sp->segment_end = ts->n;
  sp->datum_z_m = ts->datum_z_m;
  sp->ref_step = step;
  sp->ref_y_m = p->y_m;
  sp->ref_z_m = p->z_m;
  sp->dref_y_m = q->y_m - p->y_m;
  sp->dref_z_m = q->z_m - p->z_m;
  return 1;
}

grind_source grind_table_source_as_source(grind_table_source* ts) {
  grind_source s = {"table", ts, table_next, 0, NULL, NULL};
  return s;
}
