/*
 * realtime.c -- grind-dynamicsd in soft real time (dynd.h; the policy: docs/cosim.md).
 *
 * A fixed period: each drains the transport (the handler only copies the latest force),
 * applies the hold policy, advances the source and the structure nsub loop steps with
 * the latest force (a period does not cross a segment's end) and sends the axis state of
 * the period's first step.  Without a fresh force for longer than the hold limit
 * (--hold-ms, or --hold-periods; gd_hold in gd_common.h): safe stop (feed hold, wheel
 * retract), exit 3 -- or, with --await-resume-s, the wheel stays retracted until a
 * restarted process daemon's RESUME rolls the loop back.
 */
#include <string.h>

#include "dynd.h"

/* After a safe stop for a lost peer: waits up to await_s for a restarted process daemon's
 * RESUME (the wheel stays retracted).  1 when one came, 0 on timeout, -1 on a signal. */
static int await_resume(dynd* d, double await_s) {
  double t_end = gd_mono_s() + await_s;
  while (gd_mono_s() < t_end) {
    dyn_status_if_due(d);
    if (gd_transport_wait(&d->t, 0.01) < 0) return -1;
    if (d->resume_req >= 0) return 1;
  }
  snprintf(d->message, sizeof d->message,
           "peer lost, safe stop (feed hold, wheel retract); no process daemon resumed "
           "within %g s", await_s);
  return 0;
}

/* One period's steps with the latest force; 1 go on, 0 the source has ended, <0 error. */
static int period(dynd* d, const grindmsg_process_force_t* latest) {
  for (int64_t j = 0; j < d->nsub; j++) {
    grindmsg_axis_state_t a;
    int rc = dyn_begin(d, &a);
    if (rc <= 0) return rc;
    if (j == 0) {
      a.seq = d->seq++;
      gd_send_axis(&d->t, &a);
    }
    if (dyn_end(d, latest) < 0) return GRIND_ENUMERIC;
    if (d->sp.segment_end >= 0 && d->step >= d->sp.segment_end) break;
  }
  return 1;
}

int dyn_realtime(dynd* d, gd_rt* rt) {
  grindmsg_process_force_t latest;
  memset(&latest, 0, sizeof latest);     /* zero force until the first answer */
  int held = 0;
  int64_t since_rx = 0;
  double start = gd_mono_s();
  for (;;) {
    gd_rt_wait(rt);
    d->rt_periods = rt->periods + rt->skipped; /* deadlines passed since the start */
    if (gd_transport_drain(&d->t) < 0) return 1;
    int lost_peer = 0;
    double now = gd_mono_s();
    if (d->slot_new) {
      d->slot_new = 0;
      latest = d->slot;
      held = 0;
      since_rx = 0;
      gd_hold_fresh(&d->hold, now);
    } else if (d->have_rx) {
      d->k.late++;
      held++;
      since_rx++;
      if (gd_hold_expired(&d->hold, now, held)) {
        char lim[64];
        gd_hold_describe(&d->hold, lim, sizeof lim);
        d->detect_periods = since_rx;
        snprintf(d->message, sizeof d->message,
                 "no process force for %.1f ms, %d periods (hold limit %s): peer lost, safe "
                 "stop (feed hold, wheel retract)", 1e3 * d->hold.silence_s, held, lim);
        lost_peer = 1;
      }
    } else if (now - start > d->opt.peer_timeout_s) {
      snprintf(d->message, sizeof d->message,
               "no process force within %g s of the start: safe stop", d->opt.peer_timeout_s);
      lost_peer = 1;
    }
    if (lost_peer) {
      if (d->opt.await_s <= 0) return 3;
      /* Feed hold and retract now; then wait for a restarted process daemon. */
      dyn_safe_stop(d);
      gd_send_status(&d->t, NAME, d->state_code, d->step - 1, d->message);
      int got = await_resume(d, d->opt.await_s);
      if (got < 0) return 1;
      if (got == 0) return 3;
      int r = dyn_rollback(d);
      if (r == -2) return 4;
      if (r == -1) return 3;
      d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_RUNNING;
      snprintf(d->message, sizeof d->message, "resumed at step %lld after a safe stop (the "
               "process daemon was restarted from its checkpoint)", (long long)d->step);
      d->have_rx = 0; /* a new process daemon: its force count starts again at 0 */
      d->slot_new = 0;
      memset(&latest, 0, sizeof latest);
      held = 0;
      since_rx = 0;
      start = gd_mono_s();
      d->hold.last_rx_s = -1; /* the new peer's silence counts from its first force */
      gd_rt_start(rt, 0); /* the wait is not a string of deadline misses */
      continue;
    }
    if (latest.status < 0) {
      snprintf(d->message, sizeof d->message, "the process refused a step: %s",
               grind_strerror(latest.status));
      return 4;
    }
    int rc = period(d, &latest);
    if (rc == 0) return 0;
    if (rc < 0) return 4;
    d->k.deadline_misses = rt->misses;
    dyn_status_if_due(d);
  }
}
