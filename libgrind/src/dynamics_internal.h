/*
 * dynamics_internal.h -- what dynamics.c and dynamics_sundials.c share, not part of the API.
 *
 * Every way of specifying the machine (modes, dense matrices, sparse A) is first turned
 * into one canonical realisation, grind_dyn_ss: A in CSR with every diagonal entry
 * present (explicit zeros if need be, so that CVODE can form I - gamma A in place without
 * growing the matrix), B and C dense, D.  Everything downstream (static compliance,
 * frequency response, ZOH, CVODE, ARKODE) works on that one form.  dynamics_sundials.c
 * holds the two SUNDIALS integrators (CVODE and fixed-step ARKODE, both with KLU) so that
 * SUNDIALS's headers stay out of the rest of the library.
 */
#ifndef GRIND_DYNAMICS_INTERNAL_H
#define GRIND_DYNAMICS_INTERNAL_H

#include "grind/dynamics.h"

#include <stdint.h>

#define GRIND_DYN_ZOH_MAX 4096        /* dense Phi above this is unreasonable */
#define GRIND_DYN_EIG_CHECK_MAX 500   /* sparse A: dense eigenvalue check up to this n */

/* The canonical realisation (owned arrays). */
typedef struct grind_dyn_ss {
  int n;
  int64_t nnz;
  int64_t* rowptr;   /* [n + 1] */
  int64_t* colind;   /* [nnz], sorted within each row, the diagonal always present */
  double* a;         /* [nnz] */
  double* B;         /* [n * 2] row-major */
  double* C;         /* [2 * n] row-major */
  double D[4];
} grind_dyn_ss;

struct grind_dyn_cvode;   /* dynamics_sundials.c: CVODE's or ARKStep's memory */

struct grind_dyn {
  /* Model: fixed after make. */
  grind_dyn_ss ss;
  int method;
  double dt;
  double G[4];             /* static compliance */
  double max_re;           /* NAN if not computed */
  double rtol, atol;
  double* Phi;             /* ZOH: [n * n] row-major */
  double* Gamma;           /* ZOH: [n * 2] row-major */

  /* State. */
  double* x;               /* [n]: the state (the SUNDIALS N_Vector wraps this array) */
  double* xnew;            /* [n]: ZOH scratch / SUNDIALS checkpoint of x_k */
  double u[2];             /* the force held over the current step */
  grind_dyn_stats stats;
  char last_error[192];
  struct grind_dyn_cvode* cv;
  int resync;              /* x changed outside the integrator (reset, set_state, copy,
                            * a refused step): ARKStep, which keeps its own copy of the
                            * state, must restart from x before its next step */
};

/* dynamics_sundials.c.  make: sets up CVODE for d (d->ss, d->dt, d->rtol, d->atol and
 * the state array d->x already made; the integrator's vector wraps d->x).  advance:
 * integrates x' = A x + B d->u over dt in place; returns 0, or GRIND_ENUMERIC with
 * d->last_error filled (the caller restores x and counts).  free: NULL-safe, idempotent. */
int grind_dyn_cvode_make(struct grind_dyn* d, char* err, size_t errsz);
int grind_dyn_cvode_advance(struct grind_dyn* d);
void grind_dyn_cvode_free(struct grind_dyn* d);

/* The same for ARKODE's ARKStep with the fixed step d->dt (GRIND_DYN_SUNDIALS_FIXED):
 * make sets it up (atol only weights ARKODE's norms; there is no error control), advance
 * takes exactly one step of dt in place, restarting ARKStep first if d->resync is set;
 * grind_dyn_cvode_free frees either integrator. */
int grind_dyn_arkode_make(struct grind_dyn* d, double atol, char* err, size_t errsz);
int grind_dyn_arkode_advance(struct grind_dyn* d);

#endif
