/*
 * snapshots.c -- grind-dynamicsd's snapshots and the rollback on RESUME (dynd.h).
 *
 * A restarted process daemon (grind-processd --resume) announces a run_control_t RESUME
 * with the step of its newest surface checkpoint, which it writes where this daemon keeps
 * a snapshot: at every segment start and every checkpoint_every steps (the same rule on
 * both sides, from the run configuration).  The snapshot holds the loop's data, the
 * structure, the setpoint source's state and the segment count; rolling back restores
 * them, cuts the record back to the step, and the run goes on from there: in lockstep it
 * then ends bit for bit as if nothing had happened.  A ring of the newest few is kept
 * (the process daemon resumes from its newest checkpoint); all memory is taken at set-up,
 * so taking one in real time allocates nothing.
 */
#include <stdlib.h>
#include <string.h>

#include "dynd.h"

int snaps_make(snapshots* S, const dynd* d, int n) {
  memset(S, 0, sizeof *S);
  S->s = calloc((size_t)n, sizeof *S->s);
  if (!S->s) return GRIND_ENOMEM;
  S->n = n;
  size_t nl = grind_loop_save_bytes(&d->lm), ns = d->source.src.state_bytes;
  for (int i = 0; i < n; i++) {
    S->s[i].step = -1;
    if (!(S->s[i].loop = malloc(nl)) || !(S->s[i].source = malloc(ns ? ns : 1))) return GRIND_ENOMEM;
  }
  return 0;
}

void snaps_free(snapshots* S) {
  for (int i = 0; S->s && i < S->n; i++) {
    free(S->s[i].loop);
    free(S->s[i].source);
  }
  free(S->s);
  S->s = NULL;
}

/* Before d->step runs (allocates nothing: real-time safe). */
void snaps_take(dynd* d) {
  snapshots* S = &d->snaps;
  snapshot* sn = &S->s[S->next];
  S->next = (S->next + 1) % S->n;
  sn->step = d->step;
  sn->segments = d->segments;
  grind_loop_save(&d->lm, &d->ld, sn->loop);
  const grind_source* src = &d->source.src;
  if (src->state_bytes) src->save(src->self, sn->source);
}

const snapshot* snaps_find(const snapshots* S, int64_t step) {
  for (int i = 0; i < S->n; i++)
    if (S->s[i].step == step && step >= 0) return &S->s[i];
  return NULL;
}

/* Rolls the loop, source, structure and record back to the step d->resume_req asked for;
 * 0, -1 when no snapshot of it is kept (counted, nothing changed), -2 on a failure
 * (message set). */
int dyn_rollback(dynd* d) {
  const snapshot* sn = snaps_find(&d->snaps, d->resume_req);
  d->last_resume_session = d->resume_session;
  d->resume_req = -1;
  if (!sn || sn->step > d->step) {
    d->k.rx_bad_value++;
    return -1;
  }
  if (grind_loop_restore(&d->lm, &d->ld, sn->loop) < 0) {
    snprintf(d->message, sizeof d->message, "rollback to step %lld failed", (long long)sn->step);
    return -2;
  }
  const grind_source* src = &d->source.src;
  if (src->state_bytes) src->restore(src->self, sn->source);
  if (rec_truncate(&d->rec, sn->step, d->message, sizeof d->message) < 0) return -2;
  d->rollbacks++;
  d->steps_redone += d->step - sn->step;
  fprintf(stderr, NAME ": the process daemon resumed from its checkpoint of step %lld: "
          "rolled back from step %lld\n", (long long)sn->step, (long long)d->step);
  d->step = sn->step;
  d->segments = sn->segments;
  d->done = 0;
  return 0;
}
