/*
 * realtime.c -- grind-processd in soft real time (procd.h; the policy: docs/cosim.md).
 *
 * A fixed period on absolute CLOCK_MONOTONIC deadlines, half a period after the dynamics
 * daemon's: drain the transport (the handler only validates, counts and copies the latest
 * axis state), cut the z-buffer over the period's steps along the latest axis state's
 * path, publish the force.  Without a fresh axis state the last one is held (its path goes
 * on) for at most the hold limit (--hold-ms, or --hold-periods; gd_hold in gd_common.h),
 * then the daemon stops cutting (safe stop, exit 3).  After a stall the steps of periods whose axis states were superseded are cut
 * with the newest; when the next segment's first state supersedes the last ones of a
 * segment, that segment is finished first with the state in use, so that none of its
 * steps is left uncut.
 */
#include "procd.h"

#define SURFACE_TILES_PER_PERIOD 4

static int holds(const grindmsg_axis_state_t* a) {
  return (a->flags & (GRINDMSG_AXIS_STATE_T_FLAG_HOLD | GRINDMSG_AXIS_STATE_T_FLAG_RETRACT)) != 0;
}

static void safe_stop(procd* d, const char* why) {
  d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP;
  snprintf(d->r.stop_reason, sizeof d->r.stop_reason, "%s", why);
  snprintf(d->message, sizeof d->message, "safe stop: %s", why);
}

/* The end of the segment of axis state a: the step after its last, or none known. */
static int64_t end_of(const grindmsg_axis_state_t* a) {
  return a->segment_end >= 0 ? a->segment_end : INT64_MAX;
}

/* A fresh axis state in the slot: [*from, *to) to cut; 0, 1 for a safe stop, or the
 * catching-up cut's error. */
static int take_fresh(procd* d, int64_t* from, int64_t* to) {
  rt_state* r = &d->r;
  int rc = 0;
  r->slot_new = 0;
  r->held = 0;
  if (r->have_cur && d->seg_start >= 0 && r->slot.segment_start != d->seg_start && !holds(&r->slot)) {
    int64_t end = end_of(&r->cur); /* finish the segment in use first (a stall) */
    if (end != INT64_MAX && r->next_cut < end) {
      rc = proc_cut_path(d, &r->cur, r->next_cut, end);
      r->steps_cut += end - r->next_cut;
      r->steps_caught_up += end - r->next_cut;
      r->next_cut = end;
    }
  }
  r->cur = r->slot;
  r->have_cur = 1;
  if (holds(&r->cur)) {
    r->detect_periods = 0;
    safe_stop(d, "the dynamics daemon announced feed hold / wheel retract");
    return 1;
  }
  if (r->cur.segment_start != d->seg_start) { /* a new segment: profile, checkpoint, rebase */
    proc_segment(d, &r->cur, r->next_cut - 1);
    r->next_cut = r->cur.segment_start; /* from its first step: none left out */
  }
  if (d->state_code == GRINDMSG_DAEMON_STATUS_T_STATE_READY)
    d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_RUNNING;
  /* from where the z-buffer was cut to: steps of periods whose axis state was superseded
   * in the slot (after a stall) are cut now, with the latest deviation */
  *from = r->next_cut;
  *to = r->cur.step + r->nsub;
  return rc;
}

int proc_realtime(procd* d, gd_rt* rt) {
  rt_state* r = &d->r;
  double status_period = 1.0 / d->opt.status_hz, next_status = 0, next_resume = 0;
  int64_t since_rx = 0;
  while (!d->stop && d->state_code != GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP &&
         d->state_code != GRINDMSG_DAEMON_STATUS_T_STATE_ERROR) {
    gd_rt_wait(rt);
    r->periods = rt->periods + rt->skipped; /* deadlines passed since the start */
    if (gd_transport_drain(&d->t) < 0) return 1;
    int64_t from = 0, to = 0;
    int prc = 0;
    double now = gd_mono_s();
    if (r->slot_new) {
      since_rx = 0;
      gd_hold_fresh(&r->hold, now);
      prc = take_fresh(d, &from, &to);
      if (prc > 0) break;
    } else if (r->have_rx) { /* nothing fresh: hold the last axis state */
      d->k.late++;
      r->held++;
      since_rx++;
      if (gd_hold_expired(&r->hold, now, r->held)) {
        r->detect_periods = since_rx;
        char why[160], lim[64];
        gd_hold_describe(&r->hold, lim, sizeof lim);
        snprintf(why, sizeof why, "no axis state for %.1f ms, %d periods (hold limit %s): "
                 "peer lost", 1e3 * r->hold.silence_s, r->held, lim);
        safe_stop(d, why);
        break;
      }
      from = r->next_cut;
      to = r->next_cut + r->nsub;
    }
    if (r->have_rx) {
      if (to > end_of(&r->cur)) to = end_of(&r->cur);
      int rc = prc < 0 ? prc : from < to ? proc_cut_path(d, &r->cur, from, to) : 0;
      if (from < to) r->steps_cut += to - from;
      if (to > r->next_cut) r->next_cut = to;
      gd_force_pack(&d->last, r->forces_sent++, r->cur.segment_start, rc < 0 ? rc : 0, d->state);
      d->next_step = r->next_cut;
      proc_publish_last(d);
      if (rc < 0) {
        snprintf(d->message, sizeof d->message, "step %lld: %s", (long long)(to - 1),
                 grind_strerror(rc));
        d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_ERROR;
      }
    }
    if (d->ck.child > 0) ckpt_reap(d, 0);
    if (d->sp.offset >= 0) surf_pump(d, SURFACE_TILES_PER_PERIOD);
    now = gd_mono_s();
    if (d->resuming && now >= next_resume) {
      proc_announce_resume(d);
      next_resume = now + 0.02;
    }
    if (now >= next_status) {
      d->k.deadline_misses = rt->misses;
      d->k.process_warnings = d->state->warnings[0] + d->state->warnings[1];
      gd_send_status(&d->t, NAME, d->state_code, d->next_step - 1, d->message);
      gd_watchdog_tick();
      next_status = now + status_period;
    }
  }
  return 0;
}
