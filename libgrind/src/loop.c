/*
 * loop.c -- the closed loop of process, structure and effects (see grind/loop.h).
 *
 * The order of operations here is the contract the co-simulation daemons reproduce: a
 * split run calls grind_loop_begin, the process step and grind_loop_end with the same
 * numbers, so lockstep equals offline bit for bit.
 */
#include "grind/loop.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"


int grind_loop_model_init(grind_loop_model* lm, const grind_model* m, grind_dyn* dyn,
                          char* err, size_t errsz) {
  if (!lm || !m) {
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_loop_model_init: NULL loop or model");
  }
  memset(lm, 0, sizeof *lm);
  lm->model = m;
  lm->dyn = dyn;
  if (dyn) grind_dyn_feedthrough(dyn, lm->D);
  lm->diverge_limit_m = 1e-3;
  return GRIND_OK;
}

int grind_loop_make_structure(grind_loop_model* lm, const grind_dyn_spec* spec, int method,
                              grind_dyn** out, char* err, size_t errsz) {
  if (!lm || !out)
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_loop_make_structure: NULL argument");
  *out = NULL;
  int hooks = 0;
  for (int i = 0; i < lm->neffects; i++) hooks += lm->effects[i].desc->structure != NULL;
  grind_dyn_spec s;
  grind_dyn_spec_init(&s);
  grind_dyn_mode* room = NULL;
  int room_n = 0, rc = GRIND_OK;
  if (spec) {
    s = *spec;
    if (hooks && s.kind == GRIND_DYN_MODAL) {
      if (s.nmodes < 0 || (s.nmodes > 0 && !s.modes))
        return grind_fail(err, errsz, GRIND_EINVAL, "spec: nmodes = %d with modes %s: "
                          "must be >= 0, with modes", s.nmodes, s.modes ? "given" : "NULL");
      room_n = s.nmodes + hooks * GRIND_EFFECT_STRUCTURE_MODES;
      room = calloc((size_t)room_n, sizeof *room);
      if (!room)
        return grind_fail(err, errsz, GRIND_ENOMEM, "the loop's structure: out of memory "
                          "(%d modes)", room_n);
      if (s.nmodes) memcpy(room, s.modes, (size_t)s.nmodes * sizeof *room);
      s.modes = room;
    }
  }
  for (int i = 0; i < lm->neffects && rc == GRIND_OK; i++) {
    const grind_effect_slot* e = &lm->effects[i];
    if (!e->desc->structure) continue;
    /* each hook has its own GRIND_EFFECT_STRUCTURE_MODES more than the modes before it */
    int cap = spec && s.kind == GRIND_DYN_MODAL ? s.nmodes + GRIND_EFFECT_STRUCTURE_MODES : 0;
    if (cap > room_n) cap = room_n;
    rc = e->desc->structure(e->p, spec ? &s : NULL, room, cap, err, errsz);
    if (rc == GRIND_OK && spec && s.kind == GRIND_DYN_MODAL &&
        (s.modes != room || s.nmodes < 0 || s.nmodes > cap))
      rc = grind_fail(err, errsz, GRIND_EINVAL, "effect %s: its structure hook left %d modes "
                      "(room for %d) or moved them", e->desc->name, s.nmodes, cap);
  }
  if (rc == GRIND_OK && spec) {
    rc = grind_dyn_make(&s, lm->model->cfg.dt_s, method, out, err, errsz);
    if (rc < 0) *out = NULL;
  }
  free(room);
  if (rc != GRIND_OK) return rc < 0 ? rc : GRIND_EINVAL;
  lm->dyn = *out;
  if (*out) grind_dyn_feedthrough(*out, lm->D);
  else memset(lm->D, 0, sizeof lm->D);
  return GRIND_OK;
}

int grind_loop_add_effect(grind_loop_model* lm, const grind_effect_desc* d, const double* si,
                          char* err, size_t errsz) {
  if (!d || (d->nparams > 0 && !si) || d->nparams < 0 || d->nparams > GRIND_EFFECT_MAX_PARAMS) {
    return grind_fail(err, errsz, GRIND_EINVAL,
                      "effect %s: no descriptor, or more than %d parameters",
                      d && d->name ? d->name : "?", GRIND_EFFECT_MAX_PARAMS);
  }
  if (lm->neffects >= GRIND_LOOP_MAX_EFFECTS) {
    return grind_fail(err, errsz, GRIND_ERANGE,
                      "effect %s: the loop has room for %d effects, all taken", d->name,
                      GRIND_LOOP_MAX_EFFECTS);
  }
  int nd = (int)((d->state_bytes + sizeof(double) - 1) / sizeof(double));
  if (lm->state_doubles + nd > GRIND_LOOP_STATE_DOUBLES) {
    return grind_fail(err, errsz, GRIND_ERANGE,
                      "effect %s: its state (%zu bytes) does not fit the loop's room for effect "
                      "states (%d of %d doubles taken)", d->name, d->state_bytes,
                      lm->state_doubles, GRIND_LOOP_STATE_DOUBLES);
  }
  for (int i = 0; i < d->nparams; i++)
    if (!isfinite(si[i])) {
      return grind_fail(err, errsz, GRIND_EINVAL, "effects.%s.%s: not finite", d->name,
                        d->params[i].key);
    }
  if (d->check) {
    int rc = d->check(si, err, errsz);
    if (rc < 0) return rc;
  }
  grind_effect_slot* e = &lm->effects[lm->neffects++];
  memset(e, 0, sizeof *e);
  e->desc = d;
  for (int i = 0; i < d->nparams; i++) e->p[i] = si[i];
  e->state_offset = lm->state_doubles;
  lm->state_doubles += nd;
  return GRIND_OK;
}

void grind_loop_reset(const grind_loop_model* lm, grind_loop_data* ld) {
  memset(ld, 0, sizeof *ld);
  for (int i = 0; i < lm->neffects; i++) {
    const grind_effect_slot* e = &lm->effects[i];
    if (e->desc->reset) e->desc->reset(e->p, ld->effect_state + e->state_offset);
  }
  if (lm->dyn) grind_dyn_reset(lm->dyn);
}

size_t grind_loop_save_bytes(const grind_loop_model* lm) {
  size_t n = sizeof(grind_loop_data);
  if (lm->dyn) n += (size_t)grind_dyn_nstates(lm->dyn) * sizeof(double);
  return n;
}

/* Layout: grind_loop_data, then the structure's states (doubles: grind_loop_data's size
 * is a multiple of 8, so they are aligned when buf is). */
void grind_loop_save(const grind_loop_model* lm, const grind_loop_data* ld, void* buf) {
  unsigned char* b = buf;
  memcpy(b, ld, sizeof *ld);
  if (lm->dyn) {
    double* x = (double*)(void*)(b + sizeof *ld);
    grind_dyn_get_state(lm->dyn, x);
  }
}

int grind_loop_restore(const grind_loop_model* lm, grind_loop_data* ld, const void* buf) {
  const unsigned char* b = buf;
  if (lm->dyn) {
    int rc = grind_dyn_set_state(lm->dyn, (const double*)(const void*)(b + sizeof *ld));
    if (rc < 0) return rc;
  }
  memcpy(ld, b, sizeof *ld);
  return GRIND_OK;
}

static grind_effect_ctx context(const grind_loop_model* lm, const grind_loop_data* ld,
                                const grind_pose* seen) {
  grind_effect_ctx c = {lm->model, ld->step, ld->t_s, ld->wheel_angle_rad, &ld->cmd, seen};
  return c;
}

void grind_loop_begin(const grind_loop_model* lm, grind_loop_data* ld, const grind_pose* cmd,
                      grind_seen* seen) {
  ld->cmd = *cmd;
  grind_effect_ctx ctx = context(lm, ld, &seen->pose);
  seen->pose = *cmd;
  seen->compliance_m_per_N = 0;
  seen->energy_scale = 1;
  ld->u_effects[0] = ld->u_effects[1] = 0;
  for (int i = 0; i < lm->neffects; i++) {
    const grind_effect_slot* e = &lm->effects[i];
    double* st = ld->effect_state + e->state_offset;
    if (e->desc->sees) e->desc->sees(e->p, st, &ctx, seen);
    if (e->desc->force) e->desc->force(e->p, st, &ctx, ld->u_effects);
  }
  grind_pose* p = &seen->pose;
  double c = seen->compliance_m_per_N;
  if (lm->dyn) {
    const double* D = lm->D;
    double y[2];
    grind_dyn_output_free(lm->dyn, y);
    /* Known parts of y_k = C x_k + D u_k: the free response, the effects' force of this
     * step, and in Y the process force of the previous step (the tangential feedthrough
     * is weak and stays explicit).  The normal response to this step's process force is
     * D_zz Fz + D_zy Fy with Fy = rho Fz, rho the previous step's ratio: implicit. */
    double uy = ld->u_prev[0], uz = ld->u_prev[1];
    double rho = uz > 0 ? uy / uz : -(double)lm->model->cfg.wheel_spin / lm->model->cfg.mu;
    p->y_m += y[0] + D[0] * (uy + ld->u_effects[0]) + D[1] * (uz + ld->u_effects[1]);
    p->z_m += y[1] + D[2] * ld->u_effects[0] + D[3] * ld->u_effects[1];
    double czz = D[3] + D[2] * rho;
    c += czz > 0 ? czz : 0;
  }
  seen->compliance_m_per_N = c;
  ld->out.pose = *p;
  ld->out.extra_compliance_m_per_N = c;
  ld->out.energy_scale = seen->energy_scale;
}

int grind_loop_end(const grind_loop_model* lm, grind_loop_data* ld, const grind_output* raw) {
  const double dt = lm->model->cfg.dt_s;
  if (lm->neffects) {
    grind_effect_ctx ctx = context(lm, ld, &ld->out.pose);
    grind_load load = {raw, &ld->out.pose, raw->torque_Nm * ld->out.pose.omega_rad_per_s,
                       raw->mrr_m3_per_s * dt, dt};
    for (int i = 0; i < lm->neffects; i++) {
      const grind_effect_slot* e = &lm->effects[i];
      if (e->desc->after) e->desc->after(e->p, ld->effect_state + e->state_offset, &ctx, &load);
    }
  }
  double u[2] = {raw->fy_N + ld->u_effects[0], raw->fz_N + ld->u_effects[1]};
  ld->u_prev[0] = raw->fy_N;
  ld->u_prev[1] = raw->fz_N;
  ld->out.force_y_N = u[0];
  ld->out.force_z_N = u[1];
  int rc = GRIND_OK;
  if (lm->dyn) {
    double y[2];
    grind_dyn_output(lm->dyn, u, y);
    ld->out.disp_y_m = y[0];
    ld->out.disp_z_m = y[1];
    rc = grind_dyn_advance(lm->dyn, u);
    if (rc == GRIND_OK) {
      grind_dyn_output_free(lm->dyn, y);
      if (!(fabs(y[0]) <= lm->diverge_limit_m && fabs(y[1]) <= lm->diverge_limit_m))
        rc = GRIND_ENUMERIC; /* the coupling went unstable (or produced NaN) */
    }
  }
  ld->wheel_angle_rad += (double)lm->model->cfg.wheel_spin * ld->out.pose.omega_rad_per_s * dt;
  if (ld->wheel_angle_rad > 2 * M_PI) ld->wheel_angle_rad -= 2 * M_PI;
  if (ld->wheel_angle_rad < -2 * M_PI) ld->wheel_angle_rad += 2 * M_PI;
  ld->t_s += dt;
  ld->step++;
  return rc;
}

int grind_loop_step(const grind_loop_model* lm, grind_loop_data* ld, grind_state* s,
                    const grind_pose* cmd) {
  grind_seen seen;
  grind_loop_begin(lm, ld, cmd, &seen);
  int rc = grind_step_scaled(lm->model, s, &seen.pose, seen.compliance_m_per_N,
                             seen.energy_scale);
  if (rc < 0) return rc;
  return grind_loop_end(lm, ld, &s->raw);
}

void grind_loop_record_row(const grind_loop_data* ld, double t_s, const grind_output* o,
                           const grind_output* raw, double* r) {
  r[GRIND_REC_T] = t_s;
  r[GRIND_REC_Y] = ld->cmd.y_m;
  r[GRIND_REC_Z] = ld->cmd.z_m;
  r[GRIND_REC_FN] = o->fn_N;
  r[GRIND_REC_FT] = o->ft_N;
  r[GRIND_REC_FX] = o->fx_N;
  r[GRIND_REC_FY] = o->fy_N;
  r[GRIND_REC_FZ] = o->fz_N;
  r[GRIND_REC_TORQUE] = o->torque_Nm;
  r[GRIND_REC_MRR] = o->mrr_m3_per_s;
  r[GRIND_REC_CELLS] = o->engaged_cells;
  r[GRIND_REC_DEFLECTION] = o->contact_deflection_m;
  r[GRIND_REC_FN_RAW] = raw->fn_N;
  r[GRIND_REC_FT_RAW] = raw->ft_N;
  r[GRIND_REC_DISP_Y] = ld->out.disp_y_m;
  r[GRIND_REC_DISP_Z] = ld->out.disp_z_m;
}

int64_t grind_loop_run_pass(const grind_loop_model* lm, grind_loop_data* ld, grind_state* s,
                            const grind_pass* pass, int64_t k0, int64_t k1, double t0_s,
                            double* rec) {
  const grind_model* m = lm->model;
  if (k1 < k0) return GRIND_ERANGE;
  for (int64_t k = k0; k < k1; k++) {
    grind_pose cmd;
    grind_pass_pose(m, pass, k, &cmd);
    int rc = grind_loop_step(lm, ld, s, &cmd);
    if (rc < 0) return rc;
    if (rec)
      grind_loop_record_row(ld, t0_s + (double)k * m->cfg.dt_s, &s->out, &s->raw,
                            rec + (size_t)(k - k0) * GRIND_REC_NCOLS);
  }
  return k1 - k0;
}

size_t grind_sizeof_loop_model(void) { return sizeof(grind_loop_model); }
size_t grind_sizeof_loop_data(void) { return sizeof(grind_loop_data); }
