/*
 * cut.c -- grind-processd's process step, the same in lockstep and real time (procd.h).
 *
 * The daemon cuts whatever pose it is sent: it knows nothing of where the setpoints come
 * from.  A new segment (axis_state_t.segment_start) first rebases the z-buffer to the
 * segment's datum, exactly where the offline simulator does (sim.py: proc.rebase before
 * each pass), so the arithmetic is the offline run's and lockstep equals offline bit for
 * bit; before that, the finished segment's profile goes out and the state the new one
 * starts from is checkpointed.
 */
#include <string.h>

#include "procd.h"

static int holds(const grindmsg_axis_state_t* a) {
  return (a->flags & (GRINDMSG_AXIS_STATE_T_FLAG_HOLD | GRINDMSG_AXIS_STATE_T_FLAG_RETRACT)) != 0;
}

/* Axis state a is of a segment this daemon has not cut yet; last_step is the last step of
 * the one before.  After a --resume from a checkpoint inside a segment (every N steps),
 * the checkpoint's state is already that segment's: nothing to rebase or write. */
void proc_segment(procd* d, const grindmsg_axis_state_t* a, int64_t last_step) {
  int inside = d->resumed_from[0] && d->seg_start < 0 && a->segment_start < d->resume_step;
  d->seg_start = a->segment_start;
  d->seg_x_m = a->x_m;
  if (inside) {
    d->seg_index = d->resume_index;
    return;
  }
  surf_take(d, last_step);
  d->seg_index++;
  ckpt_take(d, a->segment_start, d->seg_index);
  grind_zbuffer_rebase(&d->model, d->state, a->datum_z_m);
}

/* The checkpoint every N steps, before step j is cut (segment starts have theirs). */
static void periodic_checkpoint(procd* d, int64_t j) {
  if (d->checkpoint_every > 0 && j % d->checkpoint_every == 0 && j != d->seg_start)
    ckpt_take(d, j, d->seg_index);
}

/* Real time: cuts steps [from, to) along a's path (gd_axis_pose_at: the commanded path
 * with a's deviation held over the period); 0 or the first step's error. */
int proc_cut_path(procd* d, const grindmsg_axis_state_t* a, int64_t from, int64_t to) {
  int rc = 0;
  for (int64_t j = from; j < to && rc >= 0; j++) {
    periodic_checkpoint(d, j);
    grind_pose p;
    gd_axis_pose_at(a, j, &p);
    rc = grind_step_scaled(&d->model, d->state, &p, a->extra_compliance_m_per_N,
                           a->energy_scale);
  }
  return rc;
}

/* Lockstep: the step of axis state a at exactly its pose, and the answer sent.  A feed
 * hold / retract is answered with zero force and not cut. */
void proc_answer_exact(procd* d, const grindmsg_axis_state_t* a) {
  int rc = 0;
  if (!holds(a)) {
    periodic_checkpoint(d, a->step);
    grind_pose p = {a->x_m, a->y_m, a->z_m, a->omega_rad_per_s};
    rc = grind_step_scaled(&d->model, d->state, &p, a->extra_compliance_m_per_N,
                           a->energy_scale);
    if (rc < 0) {
      snprintf(d->message, sizeof d->message, "step %lld: %s", (long long)a->step,
               grind_strerror(rc));
      d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_ERROR;
    }
  }
  gd_force_pack(&d->last, a->step, a->segment_start, rc, d->state);
  if (holds(a)) { /* safe state: no cut, zero force */
    memset(d->last.out, 0, sizeof d->last.out);
    memset(d->last.raw, 0, sizeof d->last.raw);
  }
  d->have_last = 1;
  d->next_step = a->step + 1;
  if (d->state_code == GRINDMSG_DAEMON_STATUS_T_STATE_READY)
    d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_RUNNING;
  proc_publish_last(d);
}
