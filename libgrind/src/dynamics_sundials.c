/*
 * dynamics_sundials.c -- the machine dynamics stepped by SUNDIALS CVODE (BDF, Newton, a
 * sparse CSR Jacobian factored by KLU), for models too large or stiff for a dense
 * zero-order hold (paper §4: a MIMO model; DESIGN.md §4: FE reductions with thousands of
 * states).
 *
 * Semantics are those of the ZOH path: over each process step the force is held, and
 * x' = A x + B u is integrated from t_k to t_k + dt.  The force jumps at every step
 * boundary, so the right-hand side is discontinuous there; rather than let BDF's history
 * straddle the jump (its error estimate assumes smoothness), every step restarts the
 * integrator (CVodeReInit at t = 0, integrate to the stop time dt; the model is time
 * invariant).  A restart makes CVODE re-initialise its linear solver, and SUNDIALS's KLU
 * module answers that by redoing the symbolic analysis and a fresh numeric factorisation,
 * freeing and allocating both, at every step.  The sparsity of I - gamma A never changes,
 * so this file wraps the KLU solver's `initialize` operation: after the first analysis it
 * keeps the symbolic and numeric objects, and each setup is a klu_refactor in place.
 * The Jacobian's pattern holds every diagonal entry (dynamics_internal.h), so CVODE forms
 * I - gamma J without growing the matrix.  tests/c/test_dynamics_alloc.c counts: after
 * the first advance, none allocates (without the wrapper: 57 calls per advance).
 *
 * The price of the restart: each one starts BDF at order 1 and re-resolves the fast
 * transient that the force jump excites in the stiff modes, 40 to 110 internal steps per
 * process step at rtol 1e-8 on the FE-like chain (bench/bench_dynamics.c); continuing
 * across the jumps instead fails the error test repeatedly.  That is why GRIND_DYN_AUTO
 * prefers the exact dense ZOH up to 1000 states.
 *
 * Set-up follows the SUNDIALS examples' order (context, vector, integrator, tolerances,
 * sparse matrix, KLU, attach), with a check after every call; teardown is the reverse.
 * CVODE's error messages go to the model's last_error instead of stderr.
 */
#include "dynamics_internal.h"

#include <cvode/cvode.h>
#include <cvode/cvode_ls.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_config.h>
#include <sunlinsol/sunlinsol_klu.h>
#include <sunmatrix/sunmatrix_sparse.h>

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if SUNDIALS_VERSION_MAJOR != 6
#error "dynamics_sundials.c is written for the SUNDIALS 6 API"
#endif
_Static_assert(sizeof(sunindextype) == sizeof(int64_t),
               "SUNDIALS must use 64-bit indices like the canonical CSR");
_Static_assert(sizeof(realtype) == sizeof(double), "SUNDIALS must be double precision");

struct grind_dyn_cvode {
  SUNContext ctx;
  N_Vector y;          /* wraps d->x (does not own it) */
  void* mem;           /* CVODE */
  SUNMatrix J;         /* CSR, the pattern of A */
  SUNLinearSolver LS;  /* KLU, its initialize operation replaced by klu_initialize_once */
};

/* x' = A x + B u with u held (d->u). */
static int rhs(realtype t, N_Vector y, N_Vector ydot, void* user) {
  (void)t;
  const grind_dyn* d = user;
  const grind_dyn_ss* ss = &d->ss;
  const double* x = N_VGetArrayPointer(y);
  double* f = N_VGetArrayPointer(ydot);
  const double u0 = d->u[0], u1 = d->u[1];
  for (int i = 0; i < ss->n; i++) {
    double s = ss->B[2 * i] * u0 + ss->B[2 * i + 1] * u1;
    for (int64_t k = ss->rowptr[i]; k < ss->rowptr[i + 1]; k++) s += ss->a[k] * x[ss->colind[k]];
    f[i] = s;
  }
  return 0;
}

/* J = A: a copy of the constant CSR arrays (the pattern and values never change). */
static int jac(realtype t, N_Vector y, N_Vector fy, SUNMatrix J, void* user, N_Vector t1,
               N_Vector t2, N_Vector t3) {
  (void)t, (void)y, (void)fy, (void)t1, (void)t2, (void)t3;
  const grind_dyn* d = user;
  const grind_dyn_ss* ss = &d->ss;
  memcpy(SUNSparseMatrix_IndexPointers(J), ss->rowptr, ((size_t)ss->n + 1) * sizeof(int64_t));
  memcpy(SUNSparseMatrix_IndexValues(J), ss->colind, (size_t)ss->nnz * sizeof(int64_t));
  memcpy(SUNSparseMatrix_Data(J), ss->a, (size_t)ss->nnz * sizeof(double));
  return 0;
}

/* CVODE's messages go to the model, not stderr. */
static void on_error(int code, const char* module, const char* function, char* msg,
                     void* user) {
  grind_dyn* d = user;
  snprintf(d->last_error, sizeof d->last_error, "%s %s (flag %d): %s", module, function,
           code, msg);
}

/* The KLU module re-analyses and re-factors from scratch whenever CVODE (re)initialises
 * its linear solver, i.e. after every CVodeReInit.  Keep the existing factorisation
 * instead: the pattern is fixed, so the next setup can refactor in place.  Only when
 * there is no usable numeric factorisation yet does the original initialize run. */
static int klu_initialize_once(SUNLinearSolver S) {
  if (SUNLinSol_KLUGetSymbolic(S) && SUNLinSol_KLUGetNumeric(S)) return SUNLS_SUCCESS;
  return SUNLinSolInitialize_KLU(S);
}

/* A failed call during set-up: the message names it and carries CVODE's words. */
static int setup_failed(grind_dyn* d, const char* call, long flag, char* err, size_t errsz) {
  if (err && errsz)
    snprintf(err, errsz, "SUNDIALS set-up: %s failed (flag %ld)%s%s", call, flag,
             d->last_error[0] ? ": " : "", d->last_error);
  d->last_error[0] = 0;
  return GRIND_EINVAL;
}

#define CHECK_FLAG(call, flag)                                         \
  do {                                                                 \
    if ((flag) < 0) {                                                  \
      rc = setup_failed(d, call, (long)(flag), err, errsz);            \
      goto fail;                                                       \
    }                                                                  \
  } while (0)
#define CHECK_PTR(call, ptr)                                           \
  do {                                                                 \
    if (!(ptr)) {                                                      \
      rc = setup_failed(d, call, 0, err, errsz);                       \
      goto fail;                                                       \
    }                                                                  \
  } while (0)

int grind_dyn_cvode_make(grind_dyn* d, char* err, size_t errsz) {
  const int64_t n = d->ss.n;
  int rc = GRIND_OK, flag;
  if (n < 1) {
    if (err && errsz) snprintf(err, errsz, "method sundials: the model has no states");
    return GRIND_EINVAL;
  }
  struct grind_dyn_cvode* cv = calloc(1, sizeof *cv);
  if (!cv) {
    if (err && errsz) snprintf(err, errsz, "out of memory (CVODE)");
    return GRIND_ENOMEM;
  }
  d->cv = cv;

  flag = SUNContext_Create(NULL, &cv->ctx);
  CHECK_FLAG("SUNContext_Create", flag);

  cv->y = N_VMake_Serial(n, d->x, cv->ctx);
  CHECK_PTR("N_VMake_Serial", cv->y);

  cv->mem = CVodeCreate(CV_BDF, cv->ctx);
  CHECK_PTR("CVodeCreate", cv->mem);
  flag = CVodeSetErrHandlerFn(cv->mem, on_error, d);
  CHECK_FLAG("CVodeSetErrHandlerFn", flag);
  flag = CVodeInit(cv->mem, rhs, 0.0, cv->y);
  CHECK_FLAG("CVodeInit", flag);
  flag = CVodeSetUserData(cv->mem, d);
  CHECK_FLAG("CVodeSetUserData", flag);

  flag = CVodeSStolerances(cv->mem, d->rtol, d->atol);
  CHECK_FLAG("CVodeSStolerances", flag);
  flag = CVodeSetMaxNumSteps(cv->mem, 100000);
  CHECK_FLAG("CVodeSetMaxNumSteps", flag);
  flag = CVodeSetStopTime(cv->mem, d->dt);
  CHECK_FLAG("CVodeSetStopTime", flag);

  cv->J = SUNSparseMatrix(n, n, d->ss.nnz, CSR_MAT, cv->ctx);
  CHECK_PTR("SUNSparseMatrix", cv->J);

  cv->LS = SUNLinSol_KLU(cv->y, cv->J, cv->ctx);
  CHECK_PTR("SUNLinSol_KLU", cv->LS);
  cv->LS->ops->initialize = klu_initialize_once;

  flag = CVodeSetLinearSolver(cv->mem, cv->LS, cv->J);
  CHECK_FLAG("CVodeSetLinearSolver", flag);
  flag = CVodeSetJacFn(cv->mem, jac);
  CHECK_FLAG("CVodeSetJacFn", flag);
  return GRIND_OK;
fail:
  grind_dyn_cvode_free(d);
  return rc;
}

void grind_dyn_cvode_free(grind_dyn* d) {
  struct grind_dyn_cvode* cv = d ? d->cv : NULL;
  if (!cv) return;
  CVodeFree(&cv->mem);
  if (cv->LS) SUNLinSolFree(cv->LS);
  if (cv->J) SUNMatDestroy(cv->J);
  if (cv->y) N_VDestroy(cv->y);
  if (cv->ctx) SUNContext_Free(&cv->ctx);
  free(cv);
  d->cv = NULL;
}

int grind_dyn_cvode_advance(grind_dyn* d) {
  struct grind_dyn_cvode* cv = d->cv;
  realtype t = 0;
  long v;
  int flag = CVodeReInit(cv->mem, 0.0, cv->y);   /* the force jumped: restart (see top) */
  if (flag >= 0) flag = CVodeSetStopTime(cv->mem, d->dt);
  if (flag >= 0) flag = CVode(cv->mem, d->dt, cv->y, &t, CV_NORMAL);
  if (flag < 0) return GRIND_ENUMERIC;   /* on_error has written last_error */
  if (CVodeGetNumSteps(cv->mem, &v) == CV_SUCCESS) d->stats.solver_steps += v;
  if (CVodeGetNumRhsEvals(cv->mem, &v) == CV_SUCCESS) d->stats.rhs_evals += v;
  if (CVodeGetNumJacEvals(cv->mem, &v) == CV_SUCCESS) d->stats.jac_evals += v;
  if (CVodeGetNumLinSolvSetups(cv->mem, &v) == CV_SUCCESS) d->stats.lin_setups += v;
  return GRIND_OK;
}
