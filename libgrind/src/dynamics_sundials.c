/*
 * dynamics_sundials.c -- the machine dynamics stepped by SUNDIALS, for models too large
 * for a dense zero-order hold (paper §4: a MIMO model; DESIGN.md §4: FE reductions with
 * thousands of states).  Two integrators share the right-hand side x' = A x + B u (u held
 * over the step, read from d->u), the constant sparse CSR Jacobian J = A and KLU:
 *   - GRIND_DYN_SUNDIALS: CVODE (BDF, Newton, error control), restarted every step:
 *     accurate to its tolerances, slow;
 *   - GRIND_DYN_SUNDIALS_FIXED: ARKODE's ARKStep, one fixed step h = dt per process step,
 *     no error control, an L-stable ESDIRK, one KLU factorisation for the whole run: the
 *     real-time method, GRIND_DYN_AUTO's choice above the ZOH threshold.
 * Semantics are those of the ZOH path for both: over each process step the force is held,
 * and x' = A x + B u is integrated from t_k to t_k + dt.
 *
 * CVODE.  The force jumps at every step boundary, so the right-hand side is discontinuous
 * there; rather than let BDF's history straddle the jump (its error estimate assumes
 * smoothness), every step restarts the integrator (CVodeReInit at t = 0, integrate to the
 * stop time dt; the model is time invariant).  A restart makes CVODE re-initialise its
 * linear solver, and SUNDIALS's KLU module answers that by redoing the symbolic analysis
 * and a fresh numeric factorisation, freeing and allocating both, at every step.  The
 * sparsity of I - gamma A never changes, so this file wraps the KLU solver's `initialize`
 * operation: after the first analysis it keeps the symbolic and numeric objects, and each
 * setup is a klu_refactor in place.  The Jacobian's pattern holds every diagonal entry
 * (dynamics_internal.h), so CVODE forms I - gamma J without growing the matrix.
 * tests/c/test_dynamics_alloc.c counts: after the first advance, none allocates (without
 * the wrapper: 57 calls per advance).  The price of the restart: each one starts BDF at
 * order 1 and re-resolves the fast transient that the force jump excites in the stiff
 * modes: at rtol 1e-8 on the FE-like chain about 65 (200 states) to 120 (2048 states)
 * internal steps and 16 refactorisations per process step (bench/bench_dynamics.c), about
 * 300 wall seconds per simulated second at 2048 states and dt = 1.2e-4 s.  Continuing across the jumps instead fails the error
 * test repeatedly.
 *
 * ARKODE, fixed step.  For a large, stiff, LINEAR model stepped at a fixed dt with a
 * piecewise-constant input, error control buys nothing that the step size does not
 * already fix, and restarts are what make CVODE slow.  So: ARKStep with the implicit part
 * only, ARKStepSetFixedStep(dt) (no embedding used, no step-size control), one
 * ARKStepEvolve(ARK_ONE_STEP) per process step with the new u simply stored in d->u (no
 * reinit: the right-hand side is re-evaluated at every stage, the explicit first one
 * included, so the jump is seen from the start of the step), ARKStepSetLinear(mem, 0)
 * (linear, constant Jacobian: one exact Newton iteration per stage, and ARKStep sets up
 * the linear solver only on its first stage or when gamma changes, which a fixed h never
 * does), the stage right-hand sides deduced from the solves (one sparse product less per
 * stage).  Result: one Jacobian copy and one KLU factorisation for the whole run (counted
 * in grind_dyn_stats.lin_setups; tests/c/test_dynamics.c asserts 1), one step and five
 * right-hand sides and four KLU solves per advance, no allocation (test_dynamics_alloc):
 * make takes one warm-up step from rest with no force, which leaves the state at 0 and
 * does the first step's allocations (ARKStep's stage vectors, KLU's analysis) there.
 * ARKStep keeps its own copy of the state, so when x is changed from outside (reset,
 * set_state, copy, a refused step: d->resync) the next advance first restarts it with
 * ARKStepReset, which costs one refactorisation and still allocates nothing.
 *
 * The table: ARKODE_ESDIRK325L2SA_5_2_3 (Kennedy & Carpenter's ESDIRK3(2)5L[2]SA): order
 * 3, L-stable, stiffly accurate, stage order 2, an explicit first stage and four implicit
 * ones with one diagonal gamma = 0.225, so one matrix I - gamma h A serves all of them.
 * Its error against the exact ZOH is that of an order-3 method at h = dt: on a mode
 * x' = lambda x the one-step factor is R(z) = exp(z) + C z^4 + ..., z = lambda h,
 * C = 5.4e-4, so the global error of a mode at frequency f with damping ratio zeta is
 * about C (2 pi f dt)^3 / zeta of its amplitude: small for the modes well below 1/dt
 * (frequency shift -1.3e-8 at 2 pi f dt = 0.05, -1e-5 at 0.3, -3.7e-4 at 0.75, i.e. 1 kHz
 * at the process step, where zeta = 0.03 reads 0.0302).  The modes far above 1/dt are
 * damped (|R| ~ 9.4 / |z| for large |z|) and leave their static deflection, and the
 * steady state under a constant force is exact.  The cheaper ARKODE_ARK324L2SA_DIRK_4_2_3
 * (three implicit stages, 22% faster per step) has C = 0.026, 50 times more: at 1 kHz
 * it adds 28% to a mode's damping ratio (0.0383 for 0.03), which would make chatter look
 * more stable than it is; the order-4 tables (SDIRK_5_3_4, ARK436L2SA) cost 14-28% more
 * per step for a third less error at these z.  ARKODE_SDIRK_2_1_2 is not L-stable (R(-inf) = -1/2).
 *
 * Set-up follows the SUNDIALS examples' order (context, vector, integrator, tolerances,
 * sparse matrix, KLU, attach), with a check after every call; teardown is the reverse.
 * The integrators' error messages go to the model's last_error instead of stderr.
 */
#include "dynamics_internal.h"

#include <stdio.h>   /* before the ARKODE headers, which use FILE */

#include <arkode/arkode_arkstep.h>
#include <cvode/cvode.h>
#include <cvode/cvode_ls.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_config.h>
#include <sunlinsol/sunlinsol_klu.h>
#include <sunmatrix/sunmatrix_sparse.h>

#include <limits.h>
#include <stdlib.h>
#include <string.h>

#if SUNDIALS_VERSION_MAJOR != 6
#error "dynamics_sundials.c is written for the SUNDIALS 6 API"
#endif
_Static_assert(sizeof(sunindextype) == sizeof(int64_t),
               "SUNDIALS must use 64-bit indices like the canonical CSR");
_Static_assert(sizeof(realtype) == sizeof(double), "SUNDIALS must be double precision");

struct grind_dyn_cvode {
  int arkode;          /* 0: mem is CVODE's; 1: ARKStep's (GRIND_DYN_SUNDIALS_FIXED) */
  SUNContext ctx;
  N_Vector y;          /* wraps d->x (does not own it) */
  void* mem;           /* CVODE or ARKStep */
  SUNMatrix J;         /* CSR, the pattern of A */
  SUNLinearSolver LS;  /* KLU, its initialize operation replaced by klu_initialize_once */
  /* ARKStep: its time (the model is time invariant: only a running clock for tout) and
   * its cumulative counters at the previous advance (the stats add the differences) */
  realtype t;
  long nst, nfi, nje, nls;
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
  if (cv->arkode)
    ARKStepFree(&cv->mem);
  else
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

/* ------------------------------------------------------------------------------------ */
/* ARKODE, fixed step (GRIND_DYN_SUNDIALS_FIXED)                                         */
/* ------------------------------------------------------------------------------------ */

/* The Butcher table: L-stable, stiffly accurate, order 3, stage order 2, explicit first
 * stage and four implicit ones sharing the diagonal gamma = 0.225 (one matrix
 * I - gamma h A for all of them).  See the top comment for why this one. */
#define GRIND_ARK_TABLE ARKODE_ESDIRK325L2SA_5_2_3
#define GRIND_ARK_NEVER (1L << 30)   /* "steps between setups / Jacobians": never again */

int grind_dyn_arkode_make(grind_dyn* d, double atol, char* err, size_t errsz) {
  const int64_t n = d->ss.n;
  int rc = GRIND_OK, flag;
  if (n < 1) {
    if (err && errsz) snprintf(err, errsz, "method arkode-fixed: the model has no states");
    return GRIND_EINVAL;
  }
  struct grind_dyn_cvode* cv = calloc(1, sizeof *cv);
  if (!cv) {
    if (err && errsz) snprintf(err, errsz, "out of memory (ARKODE)");
    return GRIND_ENOMEM;
  }
  cv->arkode = 1;
  d->cv = cv;

  flag = SUNContext_Create(NULL, &cv->ctx);
  CHECK_FLAG("SUNContext_Create", flag);

  cv->y = N_VMake_Serial(n, d->x, cv->ctx);
  CHECK_PTR("N_VMake_Serial", cv->y);

  /* x' = A x + B u entirely implicit (no explicit part), from t = 0 */
  cv->mem = ARKStepCreate(NULL, rhs, 0.0, cv->y, cv->ctx);
  CHECK_PTR("ARKStepCreate", cv->mem);
  flag = ARKStepSetErrHandlerFn(cv->mem, on_error, d);
  CHECK_FLAG("ARKStepSetErrHandlerFn", flag);
  flag = ARKStepSetUserData(cv->mem, d);
  CHECK_FLAG("ARKStepSetUserData", flag);
  flag = ARKStepSetTableNum(cv->mem, GRIND_ARK_TABLE, ARKODE_ERK_NONE);
  CHECK_FLAG("ARKStepSetTableNum", flag);
  /* one step of exactly dt per advance, no error estimate, no step-size control */
  flag = ARKStepSetFixedStep(cv->mem, d->dt);
  CHECK_FLAG("ARKStepSetFixedStep", flag);
  /* Tolerances only weight norms that the linear, direct solve never tests (the Newton
   * iteration of a linear problem stops after its one exact step); set for completeness. */
  flag = ARKStepSStolerances(cv->mem, 1e-8, atol);
  CHECK_FLAG("ARKStepSStolerances", flag);

  cv->J = SUNSparseMatrix(n, n, d->ss.nnz, CSR_MAT, cv->ctx);
  CHECK_PTR("SUNSparseMatrix", cv->J);
  cv->LS = SUNLinSol_KLU(cv->y, cv->J, cv->ctx);
  CHECK_PTR("SUNLinSol_KLU", cv->LS);
  cv->LS->ops->initialize = klu_initialize_once;
  flag = ARKStepSetLinearSolver(cv->mem, cv->LS, cv->J);
  CHECK_FLAG("ARKStepSetLinearSolver", flag);
  flag = ARKStepSetJacFn(cv->mem, jac);
  CHECK_FLAG("ARKStepSetJacFn", flag);

  /* Linear with a constant Jacobian: one Newton iteration per stage (exact: J = A), and
   * ARKStep then sets up the linear solver only on its first stage or when gamma = h
   * a_ii changes, which a fixed h never does: one Jacobian copy, one KLU factorisation.
   * The two frequencies are set to "never" as well, belt and braces: any of these
   * re-setups would cost a refactorisation per step and is checked in the tests. */
  flag = ARKStepSetLinear(cv->mem, 0);
  CHECK_FLAG("ARKStepSetLinear", flag);
  flag = ARKStepSetLSetupFrequency(cv->mem, (int)GRIND_ARK_NEVER);
  CHECK_FLAG("ARKStepSetLSetupFrequency", flag);
  flag = ARKStepSetJacEvalFrequency(cv->mem, GRIND_ARK_NEVER);
  CHECK_FLAG("ARKStepSetJacEvalFrequency", flag);
  /* each stage's f(z_i) from the solve, (z_i - data) / gamma, instead of another
   * evaluation of A z_i + B u: the same value to rounding, one sparse product less */
  flag = ARKStepSetDeduceImplicitRhs(cv->mem, SUNTRUE);
  CHECK_FLAG("ARKStepSetDeduceImplicitRhs", flag);

  /* Warm-up: one step from x = 0 with u = 0 (d->u is still zero), which leaves x exactly
   * 0 and does everything the first step does once: ARKStep's stage vectors, KLU's
   * analysis and factorisation, the Jacobian copy (73 allocator calls on the 40-state
   * chain).  So make does all the allocation, and every advance, the first included,
   * none.  The factorisation and Jacobian copy stay in the counters (lin_setups = 1);
   * the step and its right-hand sides do not. */
  realtype t = 0;
  flag = ARKStepEvolve(cv->mem, d->dt, cv->y, &t, ARK_ONE_STEP);
  CHECK_FLAG("ARKStepEvolve (the warm-up step)", flag);
  cv->t = t;
  long fe;
  flag = ARKStepGetNumSteps(cv->mem, &cv->nst);
  CHECK_FLAG("ARKStepGetNumSteps", flag);
  flag = ARKStepGetNumRhsEvals(cv->mem, &fe, &cv->nfi);
  CHECK_FLAG("ARKStepGetNumRhsEvals", flag);
  return GRIND_OK;
fail:
  grind_dyn_cvode_free(d);
  return rc;
}

int grind_dyn_arkode_advance(grind_dyn* d) {
  struct grind_dyn_cvode* cv = d->cv;
  int flag = 0;
  /* x was changed behind the integrator's back (reset, set_state, copy, a refused step):
   * ARKStep keeps its own copy of the current state, so restart it from d->x. */
  if (d->resync) {
    flag = ARKStepReset(cv->mem, cv->t, cv->y);
    if (flag < 0) return GRIND_ENUMERIC;
    d->resync = 0;
  }
  /* The held force is read by rhs from d->u: between steps it only changes there.  One
   * internal step of exactly h = dt. */
  realtype t = cv->t;
  flag = ARKStepEvolve(cv->mem, cv->t + d->dt, cv->y, &t, ARK_ONE_STEP);
  if (flag < 0) {
    d->resync = 1;   /* the caller restores x; ARKStep's copy must follow */
    return GRIND_ENUMERIC;
  }
  cv->t = t;
  long v, fe;
  if (ARKStepGetNumSteps(cv->mem, &v) == ARK_SUCCESS) {
    d->stats.solver_steps += v - cv->nst;
    cv->nst = v;
  }
  if (ARKStepGetNumRhsEvals(cv->mem, &fe, &v) == ARK_SUCCESS) {
    d->stats.rhs_evals += v - cv->nfi;
    cv->nfi = v;
  }
  if (ARKStepGetNumJacEvals(cv->mem, &v) == ARK_SUCCESS) {
    d->stats.jac_evals += v - cv->nje;
    cv->nje = v;
  }
  if (ARKStepGetNumLinSolvSetups(cv->mem, &v) == ARK_SUCCESS) {
    d->stats.lin_setups += v - cv->nls;
    cv->nls = v;
  }
  return GRIND_OK;
}
