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
#include <string.h>

int grind_loop_init(grind_loop* L, const grind_model* m, grind_state* s, grind_dyn* dyn,
                    char* err, size_t errsz) {
  if (!L || !m || !s) {
    if (err && errsz) snprintf(err, errsz, "grind_loop_init: NULL model or state");
    return GRIND_EINVAL;
  }
  memset(L, 0, sizeof *L);
  L->model = m;
  L->state = s;
  L->dyn = dyn;
  if (dyn) grind_dyn_feedthrough(dyn, L->D);
  L->diverge_limit_m = 1e-3;
  return GRIND_OK;
}

int grind_loop_add_effect(grind_loop* L, const grind_effect* e) {
  if (L->neffects >= GRIND_LOOP_MAX_EFFECTS) return GRIND_ERANGE;
  if (e->state_bytes > 0 && (!e->save || !e->restore)) return GRIND_EINVAL;
  L->effects[L->neffects++] = *e;
  return GRIND_OK;
}

void grind_loop_reset(grind_loop* L) {
  L->step = 0;
  L->t_s = 0;
  L->wheel_angle_rad = 0;
  L->u_prev[0] = L->u_prev[1] = 0;
  L->u_effects[0] = L->u_effects[1] = 0;
  memset(&L->out, 0, sizeof L->out);
  for (int i = 0; i < L->neffects; i++)
    if (L->effects[i].reset) L->effects[i].reset(L->effects[i].self);
  if (L->dyn) grind_dyn_reset(L->dyn);
}

/* The loop's own changing part, as it goes into a snapshot. */
typedef struct loop_part {
  int64_t step;
  double t_s, wheel_angle_rad, u_prev[2], u_effects[2];
  grind_loop_out out;
} loop_part;

size_t grind_loop_save_bytes(const grind_loop* L) {
  size_t n = sizeof(loop_part);
  if (L->dyn) n += (size_t)grind_dyn_nstates(L->dyn) * sizeof(double);
  for (int i = 0; i < L->neffects; i++) n += L->effects[i].state_bytes;
  return n;
}

/* Layout: loop_part, the structure's states (doubles: loop_part's size is a multiple of
 * 8, so they are aligned when buf is), then each stateful effect's bytes (any alignment:
 * effects copy with memcpy). */
void grind_loop_save(const grind_loop* L, void* buf) {
  unsigned char* b = buf;
  loop_part p = {L->step, L->t_s, L->wheel_angle_rad, {L->u_prev[0], L->u_prev[1]},
                 {L->u_effects[0], L->u_effects[1]}, L->out};
  memcpy(b, &p, sizeof p);
  b += sizeof p;
  if (L->dyn) {
    grind_dyn_get_state(L->dyn, (double*)(void*)b);
    b += (size_t)grind_dyn_nstates(L->dyn) * sizeof(double);
  }
  for (int i = 0; i < L->neffects; i++)
    if (L->effects[i].state_bytes) {
      L->effects[i].save(L->effects[i].self, b);
      b += L->effects[i].state_bytes;
    }
}

int grind_loop_restore(grind_loop* L, const void* buf) {
  const unsigned char* b = buf;
  loop_part p;
  memcpy(&p, b, sizeof p);
  b += sizeof p;
  if (L->dyn) {
    int rc = grind_dyn_set_state(L->dyn, (const double*)(const void*)b);
    if (rc < 0) return rc;
    b += (size_t)grind_dyn_nstates(L->dyn) * sizeof(double);
  }
  L->step = p.step;
  L->t_s = p.t_s;
  L->wheel_angle_rad = p.wheel_angle_rad;
  L->u_prev[0] = p.u_prev[0];
  L->u_prev[1] = p.u_prev[1];
  L->u_effects[0] = p.u_effects[0];
  L->u_effects[1] = p.u_effects[1];
  L->out = p.out;
  for (int i = 0; i < L->neffects; i++)
    if (L->effects[i].state_bytes) {
      L->effects[i].restore(L->effects[i].self, b);
      b += L->effects[i].state_bytes;
    }
  return GRIND_OK;
}

static grind_loop_ctx context(const grind_loop* L, const grind_pose* cmd) {
  grind_loop_ctx c = {L->model, L->step, L->t_s, L->wheel_angle_rad, cmd};
  return c;
}

void grind_loop_begin(grind_loop* L, const grind_pose* cmd, grind_pose* p, double* c_extra) {
  grind_loop_ctx ctx = context(L, cmd);
  *p = *cmd;
  double c = 0;
  L->u_effects[0] = L->u_effects[1] = 0;
  for (int i = 0; i < L->neffects; i++) {
    const grind_effect* e = &L->effects[i];
    if (e->pose) e->pose(e->self, &ctx, p);
    if (e->force) e->force(e->self, &ctx, L->u_effects);
  }
  for (int i = 0; i < L->neffects; i++) {
    const grind_effect* e = &L->effects[i];
    if (e->compliance) e->compliance(e->self, &ctx, p, &c);
  }
  if (L->dyn) {
    const double* D = L->D;
    double y[2];
    grind_dyn_output_free(L->dyn, y);
    /* Known parts of y_k = C x_k + D u_k: the free response, the effects' force of this
     * step, and in Y the process force of the previous step (the tangential feedthrough
     * is weak and stays explicit).  The normal response to this step's process force is
     * D_zz Fz + D_zy Fy with Fy = rho Fz, rho the previous step's ratio: implicit. */
    double uy = L->u_prev[0], uz = L->u_prev[1];
    double rho = uz > 0 ? uy / uz : -(double)L->model->cfg.wheel_spin / L->model->cfg.mu;
    p->y_m += y[0] + D[0] * (uy + L->u_effects[0]) + D[1] * (uz + L->u_effects[1]);
    p->z_m += y[1] + D[2] * L->u_effects[0] + D[3] * L->u_effects[1];
    double czz = D[3] + D[2] * rho;
    c += czz > 0 ? czz : 0;
  }
  L->out.pose = *p;
  L->out.extra_compliance_m_per_N = c;
  *c_extra = c;
}

int grind_loop_end(grind_loop* L, const grind_output* raw) {
  double u[2] = {raw->fy_N + L->u_effects[0], raw->fz_N + L->u_effects[1]};
  L->u_prev[0] = raw->fy_N;
  L->u_prev[1] = raw->fz_N;
  L->out.force_y_N = u[0];
  L->out.force_z_N = u[1];
  int rc = GRIND_OK;
  if (L->dyn) {
    double y[2];
    grind_dyn_output(L->dyn, u, y);
    L->out.disp_y_m = y[0];
    L->out.disp_z_m = y[1];
    rc = grind_dyn_advance(L->dyn, u);
    if (rc == GRIND_OK) {
      grind_dyn_output_free(L->dyn, y);
      if (!(fabs(y[0]) <= L->diverge_limit_m && fabs(y[1]) <= L->diverge_limit_m))
        rc = GRIND_ENUMERIC; /* the coupling went unstable (or produced NaN) */
    }
  }
  L->wheel_angle_rad += (double)L->model->cfg.wheel_spin * L->out.pose.omega_rad_per_s *
                        L->model->cfg.dt_s;
  if (L->wheel_angle_rad > 2 * M_PI) L->wheel_angle_rad -= 2 * M_PI;
  if (L->wheel_angle_rad < -2 * M_PI) L->wheel_angle_rad += 2 * M_PI;
  L->t_s += L->model->cfg.dt_s;
  L->step++;
  return rc;
}

int grind_loop_step(grind_loop* L, const grind_pose* cmd) {
  grind_pose p;
  double c;
  grind_loop_begin(L, cmd, &p, &c);
  int rc = grind_step_compliant(L->model, L->state, &p, c);
  if (rc < 0) return rc;
  return grind_loop_end(L, &L->state->raw);
}

int64_t grind_loop_run_pass(grind_loop* L, const grind_pass* pass, int64_t k0, int64_t k1,
                            double t0_s, double* rec) {
  const grind_model* m = L->model;
  if (k1 < k0) return GRIND_ERANGE;
  for (int64_t k = k0; k < k1; k++) {
    grind_pose cmd;
    grind_pass_pose(m, pass, k, &cmd);
    int rc = grind_loop_step(L, &cmd);
    if (rc < 0) return rc;
    if (rec) {
      double* r = rec + (size_t)(k - k0) * GRIND_REC_NCOLS;
      const grind_output* o = &L->state->out;
      r[GRIND_REC_T] = t0_s + (double)k * m->cfg.dt_s;
      r[GRIND_REC_Y] = cmd.y_m;
      r[GRIND_REC_Z] = cmd.z_m;
      r[GRIND_REC_FN] = o->fn_N;
      r[GRIND_REC_FT] = o->ft_N;
      r[GRIND_REC_FX] = o->fx_N;
      r[GRIND_REC_FY] = o->fy_N;
      r[GRIND_REC_FZ] = o->fz_N;
      r[GRIND_REC_TORQUE] = o->torque_Nm;
      r[GRIND_REC_MRR] = o->mrr_m3_per_s;
      r[GRIND_REC_CELLS] = o->engaged_cells;
      r[GRIND_REC_DEFLECTION] = o->contact_deflection_m;
      r[GRIND_REC_FN_RAW] = L->state->raw.fn_N;
      r[GRIND_REC_FT_RAW] = L->state->raw.ft_N;
      r[GRIND_REC_DISP_Y] = L->out.disp_y_m;
      r[GRIND_REC_DISP_Z] = L->out.disp_z_m;
    }
  }
  return k1 - k0;
}

/* Built-in effects. */

static void unbalance_force(void* self, const grind_loop_ctx* c, double u[2]) {
  const grind_unbalance* ub = self;
  double w = c->cmd->omega_rad_per_s;
  double f = ub->wheel_mass_kg * ub->eccentricity_m * w * w;
  double a = c->wheel_angle_rad + ub->phase_rad;
  u[0] += f * cos(a);
  u[1] += f * sin(a);
}

grind_effect grind_effect_unbalance(grind_unbalance* u) {
  grind_effect e = {.name = "unbalance", .self = u, .force = unbalance_force};
  return e;
}

static void runout_pose(void* self, const grind_loop_ctx* c, grind_pose* p) {
  const grind_runout* r = self;
  double a = c->wheel_angle_rad + r->phase_rad;
  p->y_m += r->amplitude_m * cos(a);
  p->z_m += r->amplitude_m * sin(a);
}

grind_effect grind_effect_runout(grind_runout* r) {
  grind_effect e = {.name = "runout", .self = r, .pose = runout_pose};
  return e;
}

static void servo_pose(void* self, const grind_loop_ctx* c, grind_pose* p) {
  grind_servo* s = self;
  grind_servo_state* st = &s->st;
  const double set[2] = {c->cmd->y_m, c->cmd->z_m};
  const double dt = c->model->cfg.dt_s, vmax = s->max_velocity_m_per_s;
  const double a = -expm1(-2.0 * M_PI * s->velocity_bandwidth_hz * dt);
  double seen[2];
  for (int i = 0; i < 2; i++) {
    double ds = set[i] - st->set_prev_m[i];
    if (st->started == 0 || fabs(ds) > vmax * dt) { /* the first step, or a repositioning */
      st->x_m[i] = set[i];
      st->v_m_per_s[i] = 0;
      ds = 0;
    }
    /* the process sees where the axis is at the step's start; the drive then moves it
     * over the step with the command sampled now */
    seen[i] = st->x_m[i];
    double vcmd = s->kv_per_s * (set[i] - st->x_m[i]) + s->feedforward * ds / dt;
    if (vcmd > vmax) vcmd = vmax;
    if (vcmd < -vmax) vcmd = -vmax;
    st->v_m_per_s[i] += a * (vcmd - st->v_m_per_s[i]);
    st->x_m[i] += dt * st->v_m_per_s[i];
    st->set_prev_m[i] = set[i];
  }
  st->started = 1;
  p->y_m += seen[0] - set[0];
  p->z_m += seen[1] - set[1];
}

static void servo_reset(void* self) { memset(&((grind_servo*)self)->st, 0, sizeof(grind_servo_state)); }
static void servo_save(const void* self, void* buf) {
  memcpy(buf, &((const grind_servo*)self)->st, sizeof(grind_servo_state));
}
static void servo_restore(void* self, const void* buf) {
  memcpy(&((grind_servo*)self)->st, buf, sizeof(grind_servo_state));
}

grind_effect grind_effect_servo(grind_servo* s) {
  servo_reset(s);
  grind_effect e = {.name = "servo", .self = s, .pose = servo_pose, .reset = servo_reset,
                    .state_bytes = sizeof(grind_servo_state), .save = servo_save,
                    .restore = servo_restore};
  return e;
}

size_t grind_sizeof_loop(void) { return sizeof(grind_loop); }
