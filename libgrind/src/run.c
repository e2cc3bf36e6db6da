/*
 * run.c -- a setpoint source run offline through the closed loop (grind/source.h).
 *
 * The co-simulation splits each step between two daemons: grind-dynamicsd asks its source
 * for the setpoint and runs grind_loop_begin and grind_loop_end, grind-processd rebases
 * its z-buffer at a segment's first step and cuts.  Here the same calls run in one
 * process in the same order, so ./grind sim, which runs its programme this way, and a
 * lockstep co-simulation give the same numbers bit for bit.
 */
#include <string.h>

#include "grind/source.h"

int64_t grind_source_run(const grind_loop_model* lm, grind_loop_data* ld, grind_state* s,
                         const grind_source* src, int64_t k0, int64_t k1, double* rec) {
  if (!lm || !ld || !s || !src || k0 < 0 || k1 < k0) return GRIND_ERANGE;
  const grind_model* m = lm->model;
  for (int64_t k = k0; k < k1; k++) {
    grind_setpoint sp;
    int rc = src->next(src->self, k, &sp);
    if (rc < 0) return rc;
    if (rc == 0) return k - k0;   /* the source has ended */
    if (sp.segment_start == k) grind_zbuffer_rebase(m, s, sp.datum_z_m);
    rc = grind_loop_step(lm, ld, s, &sp.cmd);
    if (rc < 0) return rc;
    if (rec)
      grind_loop_record_row(ld, sp.t_s, &s->out, &s->raw, rec + (size_t)(k - k0) * GRIND_REC_NCOLS);
  }
  return k1 - k0;
}

const double* grind_loop_effect_state(const grind_loop_model* lm, const grind_loop_data* ld,
                                      const char* name) {
  if (!lm || !ld || !name) return NULL;
  for (int i = 0; i < lm->neffects; i++)
    if (!strcmp(lm->effects[i].desc->name, name))
      return ld->effect_state + lm->effects[i].state_offset;
  return NULL;
}
