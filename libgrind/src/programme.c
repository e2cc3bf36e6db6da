/*
 * programme.c -- the kinematics of table strokes on a rigid machine.
 *
 * A pass moves the wheel along Y at the table speed from clear of one end of the
 * workpiece to clear of the other.  Poses are computed from the step index, never
 * accumulated, so the offline simulator, the lockstep daemons and any replay produce the
 * same poses bit for bit.
 */
#include "internal.h"
#include "grind/loop.h"

#include <math.h>

/* Half-chord of the wheel at the pass depth below the original top face, with 5 um to
 * spare for a surface set above it (waviness of an earlier operation) or a structure that
 * pushes the wheel down, plus two rows. */
static double overrun(const grind_model* m, double z_m) {
  const double R = m->radius_m;
  double depth = 5e-6 - z_m;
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
  double q = ceil(travel / (pass->table_speed_m_per_s * m->cfg.dt_s));
  /* a count no int64 holds (a speed of 1e-300 m/s) is clamped, not converted: that is
   * undefined behaviour (found by tests/fuzz/fuzz_runconf.c); a programme refuses such a
   * stroke (grind_programme_source_make) */
  if (!(q < GRIND_PASS_MAX_STEPS)) return (int64_t)GRIND_PASS_MAX_STEPS;
  return (int64_t)q + 1;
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
  /* A rigid machine is the closed loop without a structure or effects: one code path. */
  grind_loop_model lm;
  int rc = grind_loop_model_init(&lm, m, NULL, NULL, 0);
  if (rc < 0) return rc;
  grind_loop_data ld;
  grind_loop_reset(&lm, &ld);
  return grind_loop_run_pass(&lm, &ld, s, pass, k0, k1, t0_s, rec);
}
