/*
 * internal.h -- declarations shared by libgrind's source files, not part of the API.
 *
 * The step is split by concern: engage.c cuts the z-buffer to the wheel and returns what
 * each column lost; force.c turns those volumes into forces (eqs. 1-5, 7) and solves the
 * contact compliance (eqs. 8-10); filter.c smooths the outputs (eq. 11); step.c runs them
 * in order.  Each piece works on the model and state passed to it and allocates nothing.
 */
#ifndef GRIND_INTERNAL_H
#define GRIND_INTERNAL_H

#include "grind/grind.h"

/* The rows and columns the wheel can touch in one step, and its height per row. */
typedef struct grind_footprint {
  int ix0, ix1;        /* columns [ix0, ix1) under the wheel */
  int iy0, iy1;        /* rows [iy0, iy1) whose wheel height is below z_top */
  int trimmed;         /* rows behind the lowest point were left out (see engage.c) */
} grind_footprint;

/* model.c: writes a message into err (when given) and returns code.  Every maker's error
 * path goes through it, so messages are formatted one way. */
int grind_fail(char* err, size_t errsz, int code, const char* fmt, ...)
    __attribute__((format(printf, 4, 5)));

/* engage.c */
/* Finds the rows and columns under the wheel at pose p and fills s->wheel_z, s->w_sin and
 * s->w_cos for rows [iy0, iy1).  Leaves out the trailing rows that the wheel cannot cut
 * if it is lifted by at least lift_m (lift_m < 0: keep every row).  Returns 0 when
 * nothing can be touched (empty footprint). */
int grind_engage_prepare(const grind_model* m, grind_state* s, const grind_pose* p,
                         double lift_m, grind_footprint* fp);
/* Cuts the footprint to the wheel raised by lift_m, filling s->strip_* for columns
 * [ix0, ix1) with what each column lost.  GRIND_CUT_SAVE keeps the heights it overwrites
 * in s->cut_undo (a speculative cut); GRIND_CUT_AGAIN then replaces that cut by one at
 * another lift, cutting from the kept heights; grind_engage_undo puts them back. */
enum { GRIND_CUT = 0, GRIND_CUT_SAVE = 1, GRIND_CUT_AGAIN = 2 };
void grind_engage_cut(const grind_model* m, grind_state* s, const grind_footprint* fp,
                      float lift_m, int mode);
void grind_engage_undo(const grind_model* m, grind_state* s, const grind_footprint* fp);

/* force.c */
/* Forces of the step from s->strip_* (eqs. 1-5 per strip, eq. 7 projection) with the
 * specific energy Ec multiplied by ec_factor (1: the model's own); returns Fn and, if
 * dfn_dlift is not NULL, the derivative of Fn with respect to a wheel lift. */
double grind_force_eval(const grind_model* m, const grind_state* s, const grind_footprint* fp,
                        double omega, double ec_factor, grind_output* out, double* dfn_dlift);

/* filter.c */
void grind_filter_apply(const grind_model* m, grind_state* s);

#endif
