/*
 * programme.c -- the kinematics of table strokes on a rigid machine.
 *
 * A pass moves the wheel along Y at the table speed from clear of one end of the
 * workpiece to clear of the other.  Poses are computed from the step index, never
 * accumulated, so the offline simulator, the lockstep daemons and any replay produce the
 * same poses bit for bit.
 */
#include "internal.h"

#include <math.h>

/* Half-chord of the wheel at the pass depth below the highest segment, plus two rows. */
static double overrun(const grind_model* m, double z_m) {
  const double R = m->radius_m;
  double depth = 0.0 - z_m; /* the workpiece starts flat at z = 0 and only loses height */
  double half = depth <= 0 ? 0 : (depth >= R ? R : sqrt(depth * (2 * R - depth)));
  return half + 2 * m->cfg.dy_m;
}

double grind_pass_y_start(const grind_model* m, const grind_pass* pass) {
  double o = overrun(m, pass->z_m);
  return pass->direction >= 0 ? -o : m->cfg.workpiece_length_m + o;
}

int64_t grind_pass_steps(const grind_model* m, const grind_pass* pass) {
  if (!(pass->table_speed_m_per_s > 0)) return 0;
  double travel = m->cfg.workpiece_length_m + 2 * overrun(m, pass->z_m);
  return (int64_t)ceil(travel / (pass->table_speed_m_per_s * m->cfg.dt_s)) + 1;
}

void grind_pass_pose(const grind_model* m, const grind_pass* pass, int64_t k, grind_pose* p) {
  double dir = pass->direction >= 0 ? 1.0 : -1.0;
  p->x_m = pass->x_m;
  p->y_m = grind_pass_y_start(m, pass) + dir * pass->table_speed_m_per_s * m->cfg.dt_s * (double)k;
  p->z_m = pass->z_m;
  p->omega_rad_per_s = pass->omega_rad_per_s;
}

int64_t grind_pass_run(const grind_model* m, grind_state* s, const grind_pass* pass,
                       int64_t k0, int64_t k1, double t0_s, double* rec) {
  if (k1 < k0) return GRIND_ERANGE;
  for (int64_t k = k0; k < k1; k++) {
    grind_pose p;
    grind_pass_pose(m, pass, k, &p);
    int rc = grind_step(m, s, &p);
    if (rc < 0) return rc;
    if (rec) {
      double* r = rec + (size_t)(k - k0) * GRIND_REC_NCOLS;
      const grind_output* o = &s->out;
      r[GRIND_REC_T] = t0_s + (double)k * m->cfg.dt_s;
      r[GRIND_REC_Y] = p.y_m;
      r[GRIND_REC_Z] = p.z_m;
      r[GRIND_REC_FN] = o->fn_N;
      r[GRIND_REC_FT] = o->ft_N;
      r[GRIND_REC_FX] = o->fx_N;
      r[GRIND_REC_FY] = o->fy_N;
      r[GRIND_REC_FZ] = o->fz_N;
      r[GRIND_REC_TORQUE] = o->torque_Nm;
      r[GRIND_REC_MRR] = o->mrr_m3_per_s;
      r[GRIND_REC_CELLS] = o->engaged_cells;
      r[GRIND_REC_DEFLECTION] = o->contact_deflection_m;
      r[GRIND_REC_FN_RAW] = s->raw.fn_N;
      r[GRIND_REC_FT_RAW] = s->raw.ft_N;
    }
  }
  return k1 - k0;
}
