/*
 * dynamics.h -- machine dynamics: the wheel-workpiece relative compliance as a linear
 * MIMO state-space model, stepped with the process (paper §2.5, §4).
 *
 * The paper couples its z-buffer process model to "a MIMO state-space model" of the
 * machine, identified by hammer tests at the wheel hub in feed and infeed (Y and Z,
 * including the cross terms), plus "a residual compliance term" that carries the effect
 * of the high-frequency modes left out (§2.5); the machine's static stiffness was
 * 30 N/um (§4).  This module builds that model (from modal parameters, from dense
 * A, B, C, D matrices, or from a sparse A for large finite-element reductions), and
 * steps it with the process time step with the force held over the step:
 *
 *   x_{k+1} = Phi x_k + Gamma u_k        (exact zero-order hold, small models), or
 *   x' = A x + B u_k on [t_k, t_k + dt]  (large ones: SUNDIALS ARKODE, one fixed step of
 *                                         an L-stable ESDIRK with one KLU factor, the
 *                                         real-time method; or CVODE, BDF + Newton +
 *                                         KLU, adaptive and accurate but slow)
 *   y_k = C x_k + D u_k
 *
 * The output is split on purpose: C x_k (grind_dyn_output_free) is known before the
 * step's force is, while the feedthrough D u_k (grind_dyn_feedthrough) responds to that
 * same force and must be solved implicitly with the process (grind_step_compliant), since
 * an explicit one-step-late coupling of a stiff feedthrough diverges.
 *
 * Conventions (SI throughout):
 *   - Input u = [Fy, Fz], N: the force the WORKPIECE exerts ON THE WHEEL, in the machine
 *     frame (Y feed, Z infeed, up), the same as grind_output.fy_N / fz_N.
 *   - Output y = [dy, dz], m: displacement of the wheel MINUS displacement of the
 *     workpiece, in Y and Z.  Every compliance is given as the body's own response to a
 *     force applied to that body (what a hammer test on it measures).  The wheel feels +u,
 *     the workpiece -u (Newton's third law), so y = H_wheel u - H_workpiece (-u): modes of
 *     both bodies enter with a POSITIVE sign, and a force pushing wheel and workpiece
 *     apart (Fz > 0: the workpiece pushes the wheel up) increases their gap (dz > 0).
 *     The static compliance is therefore symmetric positive (semi-)definite.
 *   - Arrays are row-major: a 2x2 matrix M is {M_yy, M_yz, M_zy, M_zz}.
 *   - Errors return a negative GRIND_E* code (grind_strerror) and write a message into
 *     err that names the entry ("mode 2 (wheel): zeta = -0.01: must be >= 0"; modes and
 *     matrix entries are numbered from 0, as in the arrays).  grind_dyn_make does all the
 *     allocation; grind_dyn_advance never calls the allocator on the zero-order-hold
 *     and fixed-step ARKODE paths (nor, after its first step, on the CVODE one);
 *     numerical trouble in a step is refused (state unchanged), counted, never a silent
 *     NaN.
 */
#ifndef GRIND_DYNAMICS_H
#define GRIND_DYNAMICS_H

#include "grind/grind.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------------------------------ */
/* Specification                                                                         */
/* ------------------------------------------------------------------------------------ */

enum grind_dyn_body { GRIND_DYN_WHEEL = 0, GRIND_DYN_WORKPIECE = 1 };

enum grind_dyn_mode_kind {
  GRIND_DYN_MODE_MASS = 0,    /* modal mass and a unit direction: R = dir dir^T / m */
  GRIND_DYN_MODE_RESIDUE = 1, /* a 2x2 residue matrix R */
};

/* One mode of one body, in the contact frame:
 *   H_r(s) = R / (s^2 + 2 zeta w s + w^2),  w = 2 pi f_hz,
 * so that the mode's static compliance is R / w^2 (m/N).  A mass mode with a direction
 * that is not along an axis has cross terms (R_yz = dir_y dir_z / m).  Each rank-one part
 * of R is two states (modal displacement along its direction, m, and its velocity): a
 * mass mode is 2 states, a residue of rank 2 is 4.  zeta >= 1 (overdamped) is allowed,
 * zeta = 0 (undamped) too. */
typedef struct grind_dyn_mode {
  int body;            /* GRIND_DYN_WHEEL or GRIND_DYN_WORKPIECE (documentation and
                        * messages; both enter y with a positive sign, see above) */
  int kind;            /* GRIND_DYN_MODE_MASS or GRIND_DYN_MODE_RESIDUE */
  double f_hz;         /* natural frequency, > 0 */
  double zeta;         /* damping ratio, >= 0 */
  double mass_kg;      /* MASS: modal mass at the contact, > 0 */
  double dir[2];       /* MASS: unit direction (Y, Z) of the mode shape at the contact */
  double residue[4];   /* RESIDUE: 2x2 symmetric positive semi-definite, nonzero,
                        * m/N (rad/s)^2 */
} grind_dyn_mode;

enum grind_dyn_kind {
  GRIND_DYN_MODAL = 0,   /* modes + residual compliance D */
  GRIND_DYN_DENSE = 1,   /* A, B, C dense, D */
  GRIND_DYN_SPARSE = 2,  /* A in CSR, B, C dense, D */
};

/* A dense row-major matrix: rows x cols doubles at v. */
typedef struct grind_dyn_matrix {
  int rows, cols;
  const double* v;
} grind_dyn_matrix;

/* A square sparse matrix in compressed sparse rows: the entries of row i are
 * values[rowptr[i] .. rowptr[i+1]) in columns colind[...]; rowptr[0] = 0,
 * rowptr[n] = nnz, no column twice in a row (any order). */
typedef struct grind_dyn_csr {
  int n, nnz;
  const int* rowptr;    /* [n + 1] */
  const int* colind;    /* [nnz] */
  const double* values; /* [nnz] */
} grind_dyn_csr;

/* What grind_dyn_make builds from.  Start from grind_dyn_spec_init (all zero, default
 * options) and fill the part for the kind.  The spec is only read during the call. */
typedef struct grind_dyn_spec {
  int kind;                     /* enum grind_dyn_kind */

  /* GRIND_DYN_MODAL */
  int nmodes;                   /* >= 0 (0: only the residual compliance, no states) */
  const grind_dyn_mode* modes;  /* [nmodes] */

  /* GRIND_DYN_DENSE: A (n x n, stable: every eigenvalue's real part < 0).
   * GRIND_DYN_SPARSE: A_csr (n x n; its stability is checked when n <= 500).
   * Both: B (n x 2) maps u to x', C (2 x n) maps x to y. */
  grind_dyn_matrix A;
  grind_dyn_csr A_csr;
  grind_dyn_matrix B;
  grind_dyn_matrix C;

  /* All kinds: direct feedthrough, 2x2 row-major, m/N.  For MODAL it is the residual
   * (static) compliance of the modes left out and must be symmetric positive
   * semi-definite; for DENSE and SPARSE any finite matrix. */
  double D[4];

  /* Options; 0 selects the default. */
  double cvode_rtol;            /* CVODE relative tolerance; default 1e-8 */
  double cvode_atol;            /* CVODE absolute tolerance (state units); default
                                 * rtol x the largest state of the static response to a
                                 * 1 N force, i.e. scaled to the model's own states */
  int auto_zoh_max_states;      /* GRIND_DYN_AUTO uses ZOH up to this many states, the
                                 * fixed-step ARKODE above; default 1000 (make: ~2 s for
                                 * the exponential, then 0.4 ms per step) */
} grind_dyn_spec;

/* Zeroes spec (kind MODAL, no modes, D = 0, default options). */
GRIND_API void grind_dyn_spec_init(grind_dyn_spec* spec);

/* Validates spec; 0 or GRIND_EINVAL with a message naming the entry. */
GRIND_API int grind_dyn_validate(const grind_dyn_spec* spec, char* err, size_t errsz);

/* Static compliance G = D - C A^{-1} B (2x2 row-major, m/N) of the realised model: for
 * a modal model, sum_r R_r / w_r^2 + D.  The paper's machine (30 N/um) has G_zz = 1/3e7.
 * Allocates (a sparse LU); not for the step. */
GRIND_API int grind_dyn_static_compliance(const grind_dyn_spec* spec, double G[4],
                                          char* err, size_t errsz);

/* Frequency response H(j w) = C (j w I - A)^{-1} B + D of the realised model at the
 * nfreq frequencies f_hz[] (Hz, >= 0): H_re and H_im receive nfreq 2x2 row-major blocks
 * ([4 * nfreq] each).  For a modal model, H = sum_r R_r / (w_r^2 - w^2 + 2 j zeta_r w_r w)
 * + D.  Allocates; not for the step. */
GRIND_API int grind_dyn_frf(const grind_dyn_spec* spec, int nfreq, const double* f_hz,
                            double* H_re, double* H_im, char* err, size_t errsz);

/* A large sparse test model, FE-like: a chain of `nodes` point masses, each with Y and
 * Z degrees of freedom (4 states: y, z, vy, vz), node 0 tied to the ground and node i
 * to node i-1 by identical links of 2x2 stiffness K_link (cross terms when off-diagonal)
 * and Rayleigh damping C = alpha K + beta M.  The force acts on, and the output is, the
 * last node, so the static compliance is nodes * K_link^{-1}.  4 * nodes states. */
typedef struct grind_dyn_chain {
  int nodes;                         /* >= 1 */
  double node_mass_kg;               /* > 0 */
  double link_stiffness_N_per_m[4];  /* symmetric positive definite */
  double alpha_s;                    /* stiffness-proportional damping, >= 0 */
  double beta_per_s;                 /* mass-proportional damping, >= 0 */
  double D[4];                       /* feedthrough copied into the spec */
} grind_dyn_chain;

/* Builds the chain as a GRIND_DYN_SPARSE spec in one allocation (the spec and its
 * arrays); free it with grind_dyn_spec_free. */
GRIND_API int grind_dyn_chain_spec(const grind_dyn_chain* chain, grind_dyn_spec** out,
                                   char* err, size_t errsz);
GRIND_API void grind_dyn_spec_free(grind_dyn_spec* spec);

/* ------------------------------------------------------------------------------------ */
/* Discretised model and its state                                                        */
/* ------------------------------------------------------------------------------------ */

enum grind_dyn_method {
  GRIND_DYN_AUTO = 0,      /* ZOH up to auto_zoh_max_states (1000) states, SUNDIALS_FIXED
                            * above (the real-time choice) */
  GRIND_DYN_ZOH = 1,       /* exact zero-order hold, dense Phi and Gamma (n <= 4096) */
  GRIND_DYN_SUNDIALS = 2,  /* CVODE BDF, Newton, sparse CSR Jacobian, KLU: adaptive, to
                            * cvode_rtol/atol; restarted every step, so slow (~300 wall
                            * seconds per simulated second at 2048 states) */
  GRIND_DYN_SUNDIALS_FIXED = 3, /* ARKODE ARKStep, fixed step h = dt, no error control,
                            * ESDIRK3(2)5L[2]SA (L-stable, order 3), the sparse I - gamma h A
                            * factored once by KLU and reused for every step */
};

/* Which method, and what the fixed-step one costs in accuracy.
 *
 * ZOH is exact for the held force at any dt but dense: n^2 per step, n^3 to make.  For a
 * large, stiff, linear model stepped at a fixed dt with a piecewise-constant input the
 * real-time tool is GRIND_DYN_SUNDIALS_FIXED: one step of an implicit Runge-Kutta method
 * per advance (five sparse products, four solves with the one KLU factor), a cost fixed
 * and known in advance: no error control, no restarts, no refactorisation
 * (stats.lin_setups stays 1).  Measured on the FE-like chain (bench/bench_dynamics.c, a
 * 2-core machine): about 70 us per step at 200 states, 650 us at 2048, 50 times less
 * than CVODE.  Its error against the ZOH is that of an order-3 method at h = dt: on a
 * mode the one-step factor is off by about 5.4e-4 (2 pi f dt)^4, which adds up to about
 * 5.4e-4 (2 pi f dt)^3 / zeta of the mode's amplitude (relative frequency shift -1.3e-8
 * at 2 pi f dt = 0.05, -1e-5 at 0.3, -3.7e-4 at 0.75, i.e. 1 kHz at dt = 1.2e-4 s, where
 * a damping ratio of 0.03 reads 0.0302), so the modes well below 1/dt are accurate; the
 * modes far above 1/dt are damped out (L-stable) and leave only their static
 * deflection, and the steady state under a constant force is exact (D - C A^-1 B u).
 * GRIND_DYN_SUNDIALS integrates the same held-force problem to its tolerances
 * adaptively; it is the reference for large models, not a real-time method. */

/* The discretised model and its state (x, counters, the integrator's memory).  The
 * model part (A, B, C, D, Phi, Gamma, dt) is fixed at make; everything else changes. */
typedef struct grind_dyn grind_dyn;

/* Validates spec, realises it, discretises it for the step dt_s with the chosen method
 * and allocates everything the steps will need.  *out receives the model with x = 0.
 * On error returns a negative code, sets *out = NULL and writes a message into err. */
GRIND_API int grind_dyn_make(const grind_dyn_spec* spec, double dt_s, int method,
                             grind_dyn** out, char* err, size_t errsz);
GRIND_API void grind_dyn_free(grind_dyn* d);
/* x = 0, counters cleared; allocates nothing. */
GRIND_API void grind_dyn_reset(grind_dyn* d);

/* Number of states n (the length of the state vector). */
GRIND_API int grind_dyn_nstates(const grind_dyn* d);

/* What make chose. */
typedef struct grind_dyn_info {
  int nstates;
  int method;                   /* GRIND_DYN_ZOH, _SUNDIALS or _SUNDIALS_FIXED (never AUTO) */
  double dt_s;
  double D[4];                  /* feedthrough */
  double static_compliance[4];  /* D - C A^{-1} B */
  double max_real_eig;          /* of A; NAN when not computed (sparse, n > 500) */
  double rtol, atol;            /* CVODE tolerances in use (0 for ZOH and SUNDIALS_FIXED:
                                 * no error control) */
} grind_dyn_info;
GRIND_API void grind_dyn_get_info(const grind_dyn* d, grind_dyn_info* info);

/* y = C x_k: the relative displacement at the current time without the feedthrough. */
GRIND_API void grind_dyn_output_free(const grind_dyn* d, double y[2]);
/* D, row-major 2x2: the part of y_k = C x_k + D u_k that responds to u_k itself. */
GRIND_API void grind_dyn_feedthrough(const grind_dyn* d, double D[4]);
/* The whole output C x_k + D u (a convenience for logging and tests). */
GRIND_API void grind_dyn_output(const grind_dyn* d, const double u[2], double y[2]);

/* x_{k+1} from x_k with u = [Fy, Fz] held over dt.  Allocates nothing: the ZOH path is
 * one matrix-vector product; the SUNDIALS path restarts CVODE and refactors KLU in place
 * (only its very first advance allocates, for KLU's analysis); the SUNDIALS_FIXED path
 * takes one ARKODE step with the KLU factor it keeps (make took a warm-up step, so none
 * of its advances allocates).  After grind_dyn_reset, set_state, copy or a refused step,
 * SUNDIALS_FIXED's next advance restarts ARKODE from the new state and refactors once
 * (no allocation either).  Returns 0, or
 * GRIND_ENUMERIC when u is not finite, the integrator failed or the new state is not
 * finite: then the state is left at x_k, the failure is counted (grind_dyn_get_stats)
 * and grind_dyn_last_error says why. */
GRIND_API int grind_dyn_advance(grind_dyn* d, const double u[2]);

/* State vector copies (checkpoints, initial conditions): x has nstates doubles.  For a
 * modal model the states are, mode by mode (and rank-one part by part), the modal
 * displacement along the mode's direction (m) and its velocity (m/s); for the chain,
 * node by node, y, z, vy, vz. */
GRIND_API void grind_dyn_get_state(const grind_dyn* d, double* x);
/* GRIND_EINVAL (state unchanged) if an entry is not finite. */
GRIND_API int grind_dyn_set_state(grind_dyn* d, const double* x);
/* Copies the state and counters of src into dst (made from the same spec and dt). */
GRIND_API int grind_dyn_copy(grind_dyn* dst, const grind_dyn* src);

/* Counters since make or reset. */
typedef struct grind_dyn_stats {
  int64_t steps;            /* successful advances */
  int64_t failures;         /* refused advances (each also counted below) */
  int64_t nonfinite;        /*   non-finite force or resulting state */
  int64_t solver_failures;  /*   the integrator (CVODE, ARKODE) returned an error */
  int64_t solver_steps;     /* CVODE / ARKODE internal steps, summed over advances
                             * (ARKODE fixed step: one per advance) */
  int64_t rhs_evals;        /* right-hand-side evaluations (A x + B u) */
  int64_t jac_evals;        /* Jacobian evaluations (copies of A) */
  int64_t lin_setups;       /* linear-solver setups (KLU factorisations; fixed-step
                             * ARKODE: the 1 of make, or 1 per restart after a state
                             * change, for the whole run) */
} grind_dyn_stats;
GRIND_API void grind_dyn_get_stats(const grind_dyn* d, grind_dyn_stats* st);

/* The reason for the last refused advance ("" if none). */
GRIND_API const char* grind_dyn_last_error(const grind_dyn* d);
/* "auto", "zoh", "sundials", "arkode-fixed" ("unknown" otherwise). */
GRIND_API const char* grind_dyn_method_name(int method);

#ifdef __cplusplus
}
#endif
#endif /* GRIND_DYNAMICS_H */
