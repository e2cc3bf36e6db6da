/*
 * step.c -- one step of grind-dynamicsd, the same in lockstep and real time (dynd.h).
 *
 * These are the calls grind_loop_run_pass makes in one process, with the same numbers in
 * the same order (doubles travel bit-exact), so a lockstep run reproduces the offline
 * simulator bit for bit: the source's setpoint, grind_loop_begin, [the process step, in
 * grind-processd], grind_loop_end with the raw force, the record row.
 */
#include "dynd.h"

/* The setpoint of d->step and the loop's first half: fills the axis state to send.  At a
 * segment start (or every checkpoint_every steps) the loop's state is kept first, so that
 * a RESUME can roll back to it.  1, 0 when the source has ended, or a negative code. */
int dyn_begin(dynd* d, grindmsg_axis_state_t* a) {
  grind_setpoint sp;
  const grind_source* src = &d->source.src;
  int rc = src->next(src->self, d->step, &sp);
  if (rc <= 0) {
    if (rc == 0) d->done = 1;
    else snprintf(d->message, sizeof d->message, "the setpoint source (%s) failed at step "
                  "%lld: %s", src->name, (long long)d->step, grind_strerror(rc));
    return rc;
  }
  d->sp = sp;
  int starts = sp.segment_start == d->step;
  if (starts || (d->checkpoint_every > 0 && d->step % d->checkpoint_every == 0)) snaps_take(d);
  if (starts) d->segments++;
  double angle = d->ld.wheel_angle_rad;
  grind_seen seen;
  grind_loop_begin(&d->lm, &d->ld, &sp.cmd, &seen);
  gd_axis_pack(a, d->step, &sp, &seen, angle);
  return 1;
}

/* The loop's second half with the process's answer to d->step, and its record row;
 * 0, or GRIND_ENUMERIC when the structure diverged (the message says so). */
int dyn_end(dynd* d, const grindmsg_process_force_t* f) {
  grind_output out, raw;
  grind_output_from_array(f->out, &out);
  grind_output_from_array(f->raw, &raw);
  int rc = grind_loop_end(&d->lm, &d->ld, &raw);
  double row[GRIND_REC_NCOLS];
  grind_loop_record_row(&d->ld, d->sp.t_s, &out, &raw, row);
  rec_row(&d->rec, row);
  d->step++;
  if (rc < 0)
    snprintf(d->message, sizeof d->message, "the structure diverged at step %lld "
             "(machine.diverge_limit_mm): the coupling went unstable", (long long)d->step - 1);
  return rc;
}
