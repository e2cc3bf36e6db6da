/*
 * peer.c -- grind-processd and the dynamics daemon (procd.h): the axis states and run
 * controls that arrive, checked before use (a bad one is dropped and counted, never
 * used), and the RESUME announced after a restart.
 */
#include "procd.h"

/* Real time: copy and count only; the periodic loop acts on the latest. */
static void axis_rt(procd* d, const grindmsg_axis_state_t* a) {
  rt_state* r = &d->r;
  if (a->step > d->resume_step + (r->periods + 100) * r->nsub) { /* ahead of any peer */
    d->k.rx_bad_step++;
    return;
  }
  if (r->have_rx && a->step == r->last_rx_step) {
    d->k.rx_duplicate++;
    return;
  }
  if (r->have_rx && (a->step < r->last_rx_step || a->seq <= r->last_rx_seq)) {
    d->k.rx_bad_step++; /* out of order */
    return;
  }
  if (r->have_rx) d->k.lost += a->seq - r->last_rx_seq - 1; /* periods that never arrived */
  d->k.rx_ok++;
  d->resuming = 0;
  r->have_rx = 1;
  r->last_rx_step = a->step;
  r->last_rx_seq = a->seq;
  r->slot = *a;
  r->slot_new = 1;
}

static void on_axis(void* user, const grindmsg_axis_state_t* a) {
  procd* d = user;
  if (gd_axis_check(a) < 0) {
    d->k.rx_bad_value++;
    return;
  }
  if (d->rt) {
    axis_rt(d, a);
    return;
  }
  if (a->step == d->next_step - 1 && d->have_last) { /* the peer missed our answer */
    d->k.rx_duplicate++;
    proc_publish_last(d);
    return;
  }
  if (a->step != d->next_step || (d->seg_start >= 0 && a->segment_start < d->seg_start)) {
    d->k.rx_bad_step++;
    return;
  }
  d->k.rx_ok++;
  d->resuming = 0; /* the dynamics daemon is where the checkpoint is */
  if (a->segment_start != d->seg_start) {
    proc_segment(d, a, a->step - 1);
    surf_pump(d, 0);
  }
  proc_answer_exact(d, a);
}

static void on_control(void* user, const grindmsg_run_control_t* c) {
  procd* d = user;
  if (c->command == GRINDMSG_RUN_CONTROL_T_CMD_RESUME && c->session == d->session)
    return; /* our own announcement, back through the loopback */
  if ((uint64_t)c->config_hash != d->config_hash ||
      (c->command != GRINDMSG_RUN_CONTROL_T_CMD_STOP && c->command != GRINDMSG_RUN_CONTROL_T_CMD_START &&
       c->command != GRINDMSG_RUN_CONTROL_T_CMD_RESET)) {
    d->k.rx_bad_value++;
    return;
  }
  d->k.rx_ok++;
  if (c->command == GRINDMSG_RUN_CONTROL_T_CMD_STOP) d->stop = 1;
  /* START needs nothing in lockstep (the first axis state starts the run); RESET is
   * refused while the programme has state: not implemented, counted as accepted. */
}

/* Status messages from any daemon are decoded (and a bad one counted) like everything
 * else; a peer's death is the dynamics daemon's business: it waits on us, not we on it. */
static void on_status(void* user, const grindmsg_daemon_status_t* s) {}

const gd_handlers proc_handlers = {NULL, on_axis, NULL, on_status, on_control};

void proc_announce_resume(procd* d) {
  grindmsg_run_control_t c = {0, d->resume_step, GRINDMSG_RUN_CONTROL_T_CMD_RESUME,
                              (int64_t)d->config_hash, d->session};
  gd_send_control(&d->t, &c);
}

void proc_publish_last(procd* d) { gd_send_force(&d->t, &d->last); }
