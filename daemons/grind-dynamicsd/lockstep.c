/*
 * lockstep.c -- grind-dynamicsd in lockstep (dynd.h): one step per answer.
 *
 * LCM is UDP: if the answer does not come within --retransmit-ms the same axis state is
 * sent again (the process daemon answers a repeat from its stored output without
 * stepping twice).  No answer within --peer-timeout-s: the peer is taken as dead, the run
 * ends in the safe state (exit 3).  A RESUME from a restarted process daemon rolls the
 * loop back to that step and the run goes on from there.
 */
#include "dynd.h"

/* Sends the axis state and waits for its answer: 1 answered, 0 a RESUME came, 3 the peer
 * is lost, -1 a signal. */
static int exchange(dynd* d, grindmsg_axis_state_t* a) {
  const double retransmit_s = 1e-3 * d->opt.retransmit_ms;
  d->have_force = 0;
  double sent = gd_mono_s(), first = sent;
  gd_send_axis(&d->t, a);
  while (!d->have_force && d->resume_req < 0) {
    dyn_status_if_due(d);
    double now = gd_mono_s();
    if (now - first > d->opt.peer_timeout_s) {
      snprintf(d->message, sizeof d->message,
               "no process force for step %lld within %g s: peer lost, safe stop",
               (long long)d->step, d->opt.peer_timeout_s);
      return 3;
    }
    if (now - sent > retransmit_s) {
      gd_send_axis(&d->t, a);
      d->k.tx_retransmit++;
      sent = now;
    }
    if (gd_transport_wait(&d->t, retransmit_s) < 0) return -1;
  }
  return d->have_force ? 1 : 0;
}

int dyn_lockstep(dynd* d) {
  for (;;) {
    grindmsg_axis_state_t a;
    int rc = dyn_begin(d, &a);
    if (rc == 0) return d->source_exit; /* the source has ended: done (or its safe stop) */
    if (rc < 0) return 4;
    a.seq = d->seq++;
    int rolled = 0;
    while (!rolled && (rc = exchange(d, &a)) == 0) {
      /* a restarted process daemon: back to its checkpoint's step (-1: none kept of it,
       * counted; this step's answer is still awaited) */
      int r = dyn_rollback(d);
      if (r == -2) return 4;
      rolled = r == 0;
    }
    if (rolled) continue;
    if (rc < 0) return 1;
    if (rc == 3) return 3;
    if (d->force.status < 0) {
      snprintf(d->message, sizeof d->message, "the process refused step %lld: %s",
               (long long)d->step, grind_strerror(d->force.status));
      return 4;
    }
    if (dyn_end(d, &d->force) < 0) return 4;
  }
}
