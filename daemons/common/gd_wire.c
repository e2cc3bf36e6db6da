/*
 * gd_wire.c -- packing and checking the co-simulation's messages (see gd_wire.h).
 */
#include "gd_wire.h"

#include <math.h>
#include <string.h>

#include "gd_common.h"

void gd_axis_pack(grindmsg_axis_state_t* a, int64_t step, const grind_setpoint* sp,
                  const grind_seen* seen, double angle) {
  memset(a, 0, sizeof *a);
  a->step = step;
  a->segment_start = sp->segment_start;
  a->segment_end = sp->segment_end;
  a->datum_z_m = sp->datum_z_m;
  a->x_m = seen->pose.x_m;
  a->y_m = seen->pose.y_m;
  a->z_m = seen->pose.z_m;
  a->omega_rad_per_s = seen->pose.omega_rad_per_s;
  a->extra_compliance_m_per_N = seen->compliance_m_per_N;
  a->energy_scale = seen->energy_scale;
  a->wheel_angle_rad = angle;
  a->cmd_y_m = sp->cmd.y_m;
  a->cmd_z_m = sp->cmd.z_m;
  a->ref_step = sp->ref_step;
  a->ref_y_m = sp->ref_y_m;
  a->ref_z_m = sp->ref_z_m;
  a->dref_y_m = sp->dref_y_m;
  a->dref_z_m = sp->dref_z_m;
}

int gd_axis_check(const grindmsg_axis_state_t* a) {
  double v[] = {a->datum_z_m, a->x_m, a->y_m, a->z_m, a->omega_rad_per_s,
                a->extra_compliance_m_per_N, a->energy_scale, a->wheel_angle_rad,
                a->cmd_y_m, a->cmd_z_m, a->ref_y_m, a->ref_z_m, a->dref_y_m, a->dref_z_m};
  if (!gd_all_finite(v, (int)(sizeof v / sizeof v[0]))) return -1;
  if (a->step < 0 || a->seq < 0 || a->segment_start < 0 || a->segment_start > a->step ||
      (a->segment_end >= 0 && a->step >= a->segment_end) || a->segment_end < -1 ||
      a->ref_step < 0)
    return -1;
  for (int i = 1; i < 4; i++)
    if (fabs(v[i]) > GD_MAX_ABS_POS_M) return -1;
  if (fabs(a->datum_z_m) > GD_MAX_ABS_POS_M || fabs(a->ref_y_m) > GD_MAX_ABS_POS_M ||
      fabs(a->ref_z_m) > GD_MAX_ABS_POS_M || fabs(a->dref_y_m) > 1e-2 ||
      fabs(a->dref_z_m) > 1e-2) /* the path moves by at most 10 mm a step */
    return -1;
  if (!(a->omega_rad_per_s > 0 && a->omega_rad_per_s < GD_MAX_OMEGA)) return -1;
  if (!(a->extra_compliance_m_per_N >= 0 && a->extra_compliance_m_per_N < GD_MAX_COMPLIANCE))
    return -1;
  if (!(a->energy_scale >= 0 && a->energy_scale <= GD_MAX_ENERGY_SCALE)) return -1;
  return 0;
}

void gd_axis_pose_at(const grindmsg_axis_state_t* a, int64_t j, grind_pose* p) {
  grind_setpoint sp;
  memset(&sp, 0, sizeof sp);
  sp.cmd.x_m = a->x_m;
  sp.cmd.omega_rad_per_s = a->omega_rad_per_s;
  sp.ref_step = a->ref_step;
  sp.ref_y_m = a->ref_y_m;
  sp.ref_z_m = a->ref_z_m;
  sp.dref_y_m = a->dref_y_m;
  sp.dref_z_m = a->dref_z_m;
  grind_pose cmd;
  grind_setpoint_path(&sp, j, &cmd);
  p->x_m = a->x_m;
  p->y_m = cmd.y_m + (a->y_m - a->cmd_y_m);
  p->z_m = cmd.z_m + (a->z_m - a->cmd_z_m);
  p->omega_rad_per_s = a->omega_rad_per_s;
}

void gd_force_pack(grindmsg_process_force_t* f, int64_t step, int64_t segment_start,
                   int status, const grind_state* s) {
  memset(f, 0, sizeof *f);
  f->step = step;
  f->segment_start = segment_start;
  f->status = status;
  grind_output_to_array(&s->out, f->out);
  grind_output_to_array(&s->raw, f->raw);
  f->removed_m3 = s->removed_m3;
}

int gd_force_check(const grindmsg_process_force_t* f) {
  if (!gd_all_finite(f->out, GRIND_OUT_N) || !gd_all_finite(f->raw, GRIND_OUT_N) ||
      !isfinite(f->removed_m3))
    return -1;
  for (int i = 0; i < GRIND_OUT_N; i++)
    if (fabs(f->out[i]) > GD_MAX_ABS_FORCE_N || fabs(f->raw[i]) > GD_MAX_ABS_FORCE_N) return -1;
  if (f->out[GRIND_OUT_CELLS] < 0 || f->raw[GRIND_OUT_CELLS] < 0 || f->raw[GRIND_OUT_FN] < 0 ||
      f->segment_start < 0 || f->step < 0)
    return -1;
  return 0;
}
