/*
 * servo.c -- the feed drives (docs/machine.md, "Feed drives").
 *
 * The table (Y) and infeed (Z) axes follow the setpoints through a CNC cascade instead of
 * exactly: a proportional position loop of gain kv (the Kv factor; 1 m/min per mm =
 * 16.67 1/s) with velocity feed-forward ff, the velocity command limited to v_max, and a
 * velocity loop of first-order bandwidth f_v:
 *     v_cmd = clamp(kv (x_set - x) + ff v_set, +-v_max),  dv/dt = 2 pi f_v (v_cmd - v),
 *     dx/dt = v,
 * stepped once a loop step (v exactly for v_cmd held over the step, then x += dt v).  At
 * constant setpoint speed the following error settles to v_set (1 - ff) / kv.  The
 * process sees the axis positions: the pose moves by x - x_set.  A setpoint step larger
 * than v_max dt (a stroke that starts elsewhere) is a repositioning the CNC did between
 * strokes: the axis starts there, at rest.  X (cross-feed, held during a stroke) is not
 * modelled.
 */
#include <math.h>

#include "grind/effect.h"

enum { KV, FV, FF, VMAX };

static const grind_effect_param params[] = {
    [KV] = {"kv_per_s", "1/s", 1, 0, 1e4, 1, 0, 30.0, "position-loop gain Kv (30 1/s = 1.8 m/min per mm)"},
    [FV] = {"velocity_bandwidth_hz", "Hz", 1, 0, 1e5, 1, 0, 60.0, "velocity loop, first order"},
    [FF] = {"feedforward", "1", 1, 0, 1, 0, 0, 1.0, "velocity feed-forward (1: no steady following error)"},
    [VMAX] = {"max_velocity_m_per_min", "m/min", 1.0 / 60.0, 0, 1e4, 1, 0, 20.0,
              "the velocity command's limit (rapid traverse)"},
};

typedef struct servo_state {
  double started;               /* 0 before the first step */
  double x_m[2], v_m_per_s[2], set_prev_m[2];   /* Y, Z */
} servo_state;

static void sees(const double* p, void* state, const grind_effect_ctx* c, grind_seen* s) {
  servo_state* st = state;
  const double set[2] = {c->cmd->y_m, c->cmd->z_m};
  const double dt = c->model->cfg.dt_s, vmax = p[VMAX];
  const double a = -expm1(-2.0 * M_PI * p[FV] * dt);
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
    double vcmd = p[KV] * (set[i] - st->x_m[i]) + p[FF] * ds / dt;
    if (vcmd > vmax) vcmd = vmax;
    if (vcmd < -vmax) vcmd = -vmax;
    st->v_m_per_s[i] += a * (vcmd - st->v_m_per_s[i]);
    st->x_m[i] += dt * st->v_m_per_s[i];
    st->set_prev_m[i] = set[i];
  }
  st->started = 1;
  s->pose.y_m += seen[0] - set[0];
  s->pose.z_m += seen[1] - set[1];
}

const grind_effect_desc grind_effect_desc_servo = {
    .name = "servo",
    .summary = "feed drives: Y and Z follow the setpoints through a Kv position loop with "
               "feed-forward, a velocity limit and a first-order velocity loop",
    .order = 10,
    .nparams = 4,
    .params = params,
    .state_bytes = sizeof(servo_state),
    .sees = sees,
};
