/*
 * source.c -- setpoint sources (see grind/source.h): the pass programme (its strokes and
 * the returns between them) and a table.
 */
#include "grind/source.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

void grind_setpoint_path(const grind_setpoint* sp, int64_t j, grind_pose* cmd) {
  const double k = (double)(j - sp->ref_step);
  cmd->x_m = sp->cmd.x_m;
  cmd->y_m = sp->ref_y_m + sp->dref_y_m * k;
  cmd->z_m = sp->ref_z_m + sp->dref_z_m * k;
  cmd->omega_rad_per_s = sp->cmd.omega_rad_per_s;
}

/* ---- the return between strokes ----------------------------------------------------- */

/* Above this a return is refused (grind_return_check); grind_return_steps clamps to it. */
#define RETURN_MAX_STEPS 1e12

int64_t grind_return_steps(const grind_model* m, const grind_return* r) {
  if (!r || !(r->time_s > 0) || !(m->cfg.dt_s > 0)) return 0;
  double q = r->time_s / m->cfg.dt_s;
  if (!(q <= RETURN_MAX_STEPS)) return (int64_t)RETURN_MAX_STEPS;   /* NaN and inf too */
  double w = nearbyint(q);
  if (w >= 1 && fabs(q - w) <= 1e-9 * w) return (int64_t)w;
  return (int64_t)ceil(q);
}

void grind_return_pose(const grind_model* m, const grind_return* r, const grind_pass* from,
                       const grind_pass* to, int64_t j, grind_pose* p, grind_setpoint* line) {
  const int64_t n = grind_return_steps(m, r), a = n / 10, b = n - 2 * a;
  grind_pose end;   /* the stroke's last pose */
  grind_pass_pose(m, from, grind_pass_steps(m, from) - 1, &end);
  const double zc = r->clear_z_m;
  grind_setpoint sp;
  memset(&sp, 0, sizeof sp);
  if (j < a) {              /* lift: Z up at the stroke's end */
    sp.cmd.x_m = from->x_m;
    sp.cmd.omega_rad_per_s = from->omega_rad_per_s;
    sp.ref_step = -1;
    sp.ref_y_m = end.y_m;
    sp.ref_z_m = from->z_m;
    sp.dref_z_m = (zc - from->z_m) / (double)a;
  } else if (j < a + b) {   /* traverse: Y back at the clearance */
    sp.cmd.x_m = to->x_m;
    sp.cmd.omega_rad_per_s = to->omega_rad_per_s;
    sp.ref_step = a - 1;
    sp.ref_y_m = end.y_m;
    sp.dref_y_m = (grind_pass_y_start(m, to) - end.y_m) / (double)b;
    sp.ref_z_m = zc;
  } else {                  /* lower: Z down to the next stroke's depth at its first step */
    sp.cmd.x_m = to->x_m;
    sp.cmd.omega_rad_per_s = to->omega_rad_per_s;
    sp.ref_step = a + b - 1;
    sp.ref_y_m = grind_pass_y_start(m, to);
    sp.ref_z_m = zc;
    sp.dref_z_m = (to->z_m - zc) / (double)(a + 1);
  }
  grind_setpoint_path(&sp, j, p);
  if (line) {
    sp.cmd = *p;
    *line = sp;
  }
}

int grind_return_check(const grind_model* m, const grind_return* r, const grind_pass* passes,
                       int n, char* err, size_t errsz) {
  if (!r) return GRIND_OK;
  const double T = r->time_s, dt = m->cfg.dt_s;
  if (!(isfinite(T) && T >= 0))
    return grind_fail(err, errsz, GRIND_EINVAL, "return.time_s = %g: allowed: a finite number "
                      ">= 0 (s; 0: no return between strokes)", T);
  if (T == 0) return GRIND_OK;
  if (!(T / dt <= RETURN_MAX_STEPS))
    return grind_fail(err, errsz, GRIND_EINVAL, "return.time_s = %g: %.3g steps of dt = %g s; "
                      "allowed: at most %.0e steps", T, T / dt, dt, RETURN_MAX_STEPS);
  const double zc = r->clear_z_m;
  if (!(isfinite(zc) && zc > 0))
    return grind_fail(err, errsz, GRIND_EINVAL, "return.clear_z_m = %g: allowed: a finite "
                      "number > 0 (m: the wheel's lowest point above the top face while the "
                      "table returns)", zc);
  for (int i = 0; i < n; i++)
    if (!(zc > passes[i].z_m))
      return grind_fail(err, errsz, GRIND_EINVAL, "return.clear_z_m = %g: allowed: above every "
                        "stroke's depth (stroke %d: z = %g m)", zc, i, passes[i].z_m);
  /* The fastest line of any return (its lift, traverse and descent: the phases' first
   * steps) against the limit. */
  const int64_t steps = grind_return_steps(m, r), a = steps / 10;
  const int64_t js[3] = {0, a, steps - 1};
  const char* names[3] = {"lifting the wheel", "moving the table back", "lowering the wheel"};
  double worst = 0;
  int at = 0;
  const char* what = "";
  for (int i = 0; i + 1 < n; i++) {
    for (int q = 0; q < 3; q++) {
      if (a == 0 && q != 1) continue;   /* under 10 steps: the traverse only */
      grind_pose p;
      grind_setpoint line;
      grind_return_pose(m, r, &passes[i], &passes[i + 1], js[q], &p, &line);
      double v = fmax(fabs(line.dref_y_m), fabs(line.dref_z_m));
      if (v > worst) {
        worst = v;
        at = i;
        what = names[q];
      }
    }
  }
  if (worst > GRIND_RETURN_MAX_STEP_M)
    return grind_fail(err, errsz, GRIND_EINVAL, "return.time_s = %g: the return after stroke "
                      "%d would move %.3g mm a step (%s); allowed: at most %g mm a step, a "
                      "return of about %.3g s or more at dt = %g s (or 0: none)", T, at,
                      worst * 1e3, what, GRIND_RETURN_MAX_STEP_M * 1e3,
                      T * worst / GRIND_RETURN_MAX_STEP_M, dt);
  return GRIND_OK;
}

/* ---- the programme ------------------------------------------------------------------ */

int grind_programme_source_make(grind_programme_source* ps, const grind_model* m,
                                const grind_pass* passes, int n, char* err, size_t errsz) {
  return grind_programme_source_make_returns(ps, m, passes, n, NULL, err, errsz);
}

int grind_programme_source_make_returns(grind_programme_source* ps, const grind_model* m,
                                        const grind_pass* passes, int n,
                                        const grind_return* ret, char* err, size_t errsz) {
  memset(ps, 0, sizeof *ps);
  if (n < 1) {
    if (err && errsz) snprintf(err, errsz, "programme: no stroke");
    return GRIND_EINVAL;
  }
  int rc = grind_return_check(m, ret, passes, n, err, errsz);
  if (rc < 0) return rc;
  /* every stroke's steps, and the programme's, must be counted in an int64 with room */
  double total = 0;
  for (int i = 0; i < n; i++) {
    int64_t k = grind_pass_steps(m, &passes[i]);
    if (k >= (int64_t)GRIND_PASS_MAX_STEPS) {
      if (err && errsz)
        snprintf(err, errsz, "programme: stroke %d: more than %.0e steps (table speed %g m/s, "
                 "dt %g s)", i, GRIND_PASS_MAX_STEPS, passes[i].table_speed_m_per_s,
                 m->cfg.dt_s);
      return GRIND_EINVAL;
    }
    total += (double)k + (double)grind_return_steps(m, ret);
  }
  if (!(total < 1e15)) {
    if (err && errsz)
      snprintf(err, errsz, "programme: %.3g steps in all; allowed: at most 1e15", total);
    return GRIND_EINVAL;
  }
  ps->model = m;
  ps->npasses = n;
  if (ret && ret->time_s > 0) {
    ps->ret = *ret;
    ps->return_steps = grind_return_steps(m, ret);
  }
  ps->passes = malloc((size_t)n * sizeof *ps->passes);
  ps->first = malloc((size_t)(n + 1) * sizeof *ps->first);
  ps->t0 = malloc((size_t)(n + 1) * sizeof *ps->t0);
  ps->return_first = malloc((size_t)n * sizeof *ps->return_first);
  ps->return_t0 = malloc((size_t)n * sizeof *ps->return_t0);
  if (!ps->passes || !ps->first || !ps->t0 || !ps->return_first || !ps->return_t0) {
    grind_programme_source_free(ps);
    if (err && errsz) snprintf(err, errsz, "programme: out of memory for %d strokes", n);
    return GRIND_ENOMEM;
  }
  memcpy(ps->passes, passes, (size_t)n * sizeof *passes);
  ps->first[0] = 0;
  ps->t0[0] = 0;
  for (int i = 0; i < n; i++) {
    int64_t steps = grind_pass_steps(m, &passes[i]);
    ps->return_first[i] = ps->first[i] + steps;
    ps->return_t0[i] = ps->t0[i] + (double)steps * m->cfg.dt_s; /* as sim.py: t += n dt */
    int64_t back = i + 1 < n ? ps->return_steps : 0;   /* none after the last stroke */
    ps->first[i + 1] = ps->return_first[i] + back;
    ps->t0[i + 1] = back ? ps->return_t0[i] + (double)back * m->cfg.dt_s : ps->return_t0[i];
  }
  return GRIND_OK;
}

void grind_programme_source_free(grind_programme_source* ps) {
  free(ps->passes);
  free(ps->first);
  free(ps->t0);
  free(ps->return_first);
  free(ps->return_t0);
  ps->passes = NULL;
  ps->first = NULL;
  ps->t0 = NULL;
  ps->return_first = NULL;
  ps->return_t0 = NULL;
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
  sp->segment_start = ps->first[i];
  sp->segment_end = ps->first[i + 1];
  sp->datum_z_m = p->z_m;
  if (step >= ps->return_first[i]) {   /* the return after the stroke, in its segment */
    const int64_t j = step - ps->return_first[i];
    grind_setpoint line;
    grind_return_pose(m, &ps->ret, p, &ps->passes[i + 1], j, &sp->cmd, &line);
    sp->t_s = ps->return_t0[i] + (double)j * m->cfg.dt_s;
    sp->ref_step = ps->return_first[i] + line.ref_step;
    sp->ref_y_m = line.ref_y_m;
    sp->ref_z_m = line.ref_z_m;
    sp->dref_y_m = line.dref_y_m;
    sp->dref_z_m = line.dref_z_m;
    return 1;
  }
  const int64_t k = step - ps->first[i];
  grind_pass_pose(m, p, k, &sp->cmd);
  sp->t_s = ps->t0[i] + (double)k * m->cfg.dt_s;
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
