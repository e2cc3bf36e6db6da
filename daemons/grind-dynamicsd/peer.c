/*
 * peer.c -- grind-dynamicsd and the process daemon (dynd.h): the forces, status and
 * RESUME that arrive, checked before use, and the safe stop sent to it.
 */
#include <math.h>
#include <string.h>

#include "dynd.h"

static void on_force(void* user, const grindmsg_process_force_t* f) {
  dynd* d = user;
  if (gd_force_check(f) < 0) {
    d->k.rx_bad_value++;
    return;
  }
  if (d->rt) { /* copy and count only; the periodic loop uses the latest */
    if (d->have_rx && f->step == d->last_rx_seq) {
      d->k.rx_duplicate++;
      return;
    }
    if ((d->have_rx && f->step < d->last_rx_seq) || /* out of order */
        f->step > d->rt_periods + 100) {            /* more than the peer can have sent */
      d->k.rx_bad_step++;
      return;
    }
    if (d->have_rx) d->k.lost += f->step - d->last_rx_seq - 1;
    d->k.rx_ok++;
    d->have_rx = 1;
    d->last_rx_seq = f->step;
    d->slot = *f;
    d->slot_new = 1;
    return;
  }
  if (f->step != d->step || d->have_force) {
    if (f->step < d->step || (f->step == d->step && d->have_force)) d->k.rx_duplicate++;
    else d->k.rx_bad_step++;
    return;
  }
  d->k.rx_ok++;
  d->force = *f;
  d->have_force = 1;
}

static void on_status(void* user, const grindmsg_daemon_status_t* m) {
  dynd* d = user;
  grindmsg_daemon_status_t s = *m;
  s.name[sizeof s.name - 1] = 0;
  if (!strcmp((const char*)s.name, "grind-processd") &&
      s.state >= GRINDMSG_DAEMON_STATUS_T_STATE_READY)
    d->peer_seen = 1;
}

/* Our own STOP comes back through the loopback; of the others only a restarted process
 * daemon's RESUME is acted on: this run's hash, a new session, a step not ahead of us of
 * which a snapshot is kept (the loop rolls back to it). */
static void on_control(void* user, const grindmsg_run_control_t* c) {
  dynd* d = user;
  if (c->command != GRINDMSG_RUN_CONTROL_T_CMD_RESUME) return;
  if ((uint64_t)c->config_hash != d->config_hash || c->step < 0 || c->step > d->step ||
      !snaps_find(&d->snaps, c->step)) {
    d->k.rx_bad_value++;
    return;
  }
  if (c->session == d->last_resume_session) return; /* a repeat of one already honoured */
  d->k.rx_ok++;
  d->resume_req = c->step;
  d->resume_session = c->session;
}

const gd_handlers dyn_handlers = {NULL, NULL, on_force, on_status, on_control};

void dyn_status_if_due(dynd* d) {
  double now = gd_mono_s();
  if (now < d->next_status) return;
  gd_send_status(&d->t, NAME, d->state_code, d->step - 1, d->message);
  gd_watchdog_tick();
  d->next_status = now + d->status_period;
}

/* Feed hold and wheel retract: the last commanded X, the Y the process last saw, the
 * wheel raised 5 mm above the original top face, flagged so that the process does not
 * cut.  Counted once per entry into the safe state. */
void dyn_safe_stop(dynd* d) {
  grindmsg_axis_state_t a;
  grind_seen seen = {d->ld.out.pose, 0, 1};
  seen.pose.x_m = d->sp.cmd.x_m;
  seen.pose.z_m = 0.005;
  seen.pose.omega_rad_per_s = d->sp.cmd.omega_rad_per_s;
  if (!isfinite(seen.pose.y_m)) seen.pose.y_m = 0;
  gd_axis_pack(&a, d->step, &d->sp, &seen, d->ld.wheel_angle_rad);
  a.seq = d->seq;
  a.segment_end = -1; /* the hold may come after the segment's last step */
  a.flags = GRINDMSG_AXIS_STATE_T_FLAG_HOLD | GRINDMSG_AXIS_STATE_T_FLAG_RETRACT;
  gd_send_axis(&d->t, &a);
  if (d->state_code != GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP) d->safe_stops++;
  d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP;
}
