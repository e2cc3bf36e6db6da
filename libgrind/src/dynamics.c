/*
 * dynamics.c -- machine dynamics: specification, validation, realisation, discretisation
 * and the zero-order-hold step (paper §2.5, §4; the API is in grind/dynamics.h).
 *
 * The paper's machine is a MIMO state-space model identified from hammer tests in Y and
 * Z with cross terms, plus a residual compliance for the high-frequency modes left out
 * (§2.5).  Users describe it in whichever form they have (modal parameters, dense
 * matrices, a sparse FE reduction); this file checks every entry, naming the one that is
 * wrong, and turns all of them into one canonical CSR realisation (dynamics_internal.h).
 * Small models are then discretised exactly for the process step with the force held
 * over it (zero-order hold, through the matrix exponential of linalg_eigen.cpp); large
 * ones go to SUNDIALS (dynamics_sundials.c): by default to ARKODE with a fixed step dt
 * and one KLU factorisation (the real-time method), on request to CVODE (adaptive,
 * accurate, slow).  Static compliance and frequency response come from sparse LU solves
 * with KLU, so they work for thousands of states.
 *
 * All allocation happens in grind_dyn_make (and in the offline helpers); the ZOH step is
 * one dense matrix-vector product into preallocated scratch.  State changes made from
 * outside the step (reset, set_state, copy, a refused step) raise d->resync, so that the
 * fixed-step ARKODE, which keeps its own copy of the state, restarts from the new one.
 */
#include "dynamics_internal.h"
#include "internal.h"
#include "linalg.h"

#include <klu.h>

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

_Static_assert(sizeof(SuiteSparse_long) == sizeof(int64_t),
               "KLU's SuiteSparse_long must be 64-bit like the canonical CSR indices");

#define TWO_PI 6.283185307179586476925286766559

/* ------------------------------------------------------------------------------------ */
/* Small helpers                                                                         */
/* ------------------------------------------------------------------------------------ */


static const char* body_name(int body) {
  return body == GRIND_DYN_WHEEL ? "wheel" : body == GRIND_DYN_WORKPIECE ? "workpiece" : "?";
}

const char* grind_dyn_method_name(int method) {
  switch (method) {
    case GRIND_DYN_AUTO: return "auto";
    case GRIND_DYN_ZOH: return "zoh";
    case GRIND_DYN_SUNDIALS: return "sundials";
    case GRIND_DYN_SUNDIALS_FIXED: return "arkode-fixed";
    default: return "unknown";
  }
}

void grind_dyn_spec_init(grind_dyn_spec* spec) {
  if (spec) memset(spec, 0, sizeof *spec);
}

/* Eigen-decomposition of the symmetric 2x2 [[a, b], [b, c]]: l[0] >= l[1], unit
 * eigenvectors e[0] = (e00, e01) and e[1]. */
static void sym2_eig(double a, double b, double c, double l[2], double e[2][2]) {
  const double mean = 0.5 * (a + c), r = hypot(0.5 * (a - c), b);
  l[0] = mean + r;
  l[1] = mean - r;
  const double th = (r == 0) ? 0.0 : 0.5 * atan2(2 * b, a - c);
  e[0][0] = cos(th);
  e[0][1] = sin(th);
  e[1][0] = -sin(th);
  e[1][1] = cos(th);
}

/* A 2x2 matrix that must be finite, symmetric and positive semi-definite. */
static int check_sym_psd(const double M[4], int allow_zero, const char* what, char* err,
                         size_t errsz) {
  for (int i = 0; i < 4; i++)
    if (!isfinite(M[i]))
      return grind_fail(err, errsz, GRIND_EINVAL, "%s[%d][%d] = %g: must be finite", what, i / 2,
                  i % 2, M[i]);
  const double scale = fmax(fmax(fabs(M[0]), fabs(M[1])), fmax(fabs(M[2]), fabs(M[3])));
  if (scale == 0)
    return allow_zero ? GRIND_OK
                      : grind_fail(err, errsz, GRIND_EINVAL, "%s = 0: must not be zero", what);
  if (fabs(M[1] - M[2]) > 1e-9 * scale)
    return grind_fail(err, errsz, GRIND_EINVAL, "%s[0][1] = %g, %s[1][0] = %g: must be symmetric",
                what, M[1], what, M[2]);
  double l[2], e[2][2];
  sym2_eig(M[0], 0.5 * (M[1] + M[2]), M[3], l, e);
  if (l[1] < -1e-9 * scale)
    return grind_fail(err, errsz, GRIND_EINVAL,
                "%s: eigenvalues %g and %g: must be positive semi-definite", what, l[0], l[1]);
  return GRIND_OK;
}

static int check_matrix(const grind_dyn_matrix* m, int rows, int cols, const char* what,
                        const char* shape, char* err, size_t errsz) {
  if (m->rows != rows || m->cols != cols)
    return grind_fail(err, errsz, GRIND_EINVAL, "%s: %d x %d: must be %s = %d x %d", what, m->rows,
                m->cols, shape, rows, cols);
  if (!m->v) return grind_fail(err, errsz, GRIND_EINVAL, "%s: NULL values", what);
  for (int i = 0; i < rows; i++)
    for (int j = 0; j < cols; j++)
      if (!isfinite(m->v[(size_t)i * cols + j]))
        return grind_fail(err, errsz, GRIND_EINVAL, "%s[%d][%d] = %g: must be finite", what, i, j,
                    m->v[(size_t)i * cols + j]);
  return GRIND_OK;
}

/* ------------------------------------------------------------------------------------ */
/* Validation of the spec's structure                                                    */
/* ------------------------------------------------------------------------------------ */

static int check_mode(const grind_dyn_mode* md, int i, char* err, size_t errsz) {
  if (md->body != GRIND_DYN_WHEEL && md->body != GRIND_DYN_WORKPIECE)
    return grind_fail(err, errsz, GRIND_EINVAL,
                "mode %d: body = %d: must be GRIND_DYN_WHEEL (0) or GRIND_DYN_WORKPIECE (1)",
                i, md->body);
  const char* b = body_name(md->body);
  if (!(isfinite(md->f_hz) && md->f_hz > 0))
    return grind_fail(err, errsz, GRIND_EINVAL, "mode %d (%s): f_hz = %g: must be > 0 and finite",
                i, b, md->f_hz);
  if (!(isfinite(md->zeta) && md->zeta >= 0))
    return grind_fail(err, errsz, GRIND_EINVAL, "mode %d (%s): zeta = %g: must be >= 0", i, b,
                md->zeta);
  if (md->kind == GRIND_DYN_MODE_MASS) {
    if (!(isfinite(md->mass_kg) && md->mass_kg > 0))
      return grind_fail(err, errsz, GRIND_EINVAL, "mode %d (%s): mass_kg = %g: must be > 0", i, b,
                  md->mass_kg);
    const double nd = hypot(md->dir[0], md->dir[1]);
    if (!(isfinite(nd) && fabs(nd - 1) <= 1e-6))
      return grind_fail(err, errsz, GRIND_EINVAL,
                  "mode %d (%s): dir = (%g, %g): must be a unit vector (its length is %g)", i,
                  b, md->dir[0], md->dir[1], nd);
  } else if (md->kind == GRIND_DYN_MODE_RESIDUE) {
    char what[48];
    snprintf(what, sizeof what, "mode %d (%s): residue", i, b);
    int rc = check_sym_psd(md->residue, 0, what, err, errsz);
    if (rc) return rc;
  } else {
    return grind_fail(err, errsz, GRIND_EINVAL,
                "mode %d (%s): kind = %d: must be GRIND_DYN_MODE_MASS (0) or "
                "GRIND_DYN_MODE_RESIDUE (1)", i, b, md->kind);
  }
  return GRIND_OK;
}

static int check_csr(const grind_dyn_csr* a, char* err, size_t errsz) {
  if (a->n < 1) return grind_fail(err, errsz, GRIND_EINVAL, "A_csr.n = %d: must be >= 1", a->n);
  if (a->nnz < 0) return grind_fail(err, errsz, GRIND_EINVAL, "A_csr.nnz = %d: must be >= 0", a->nnz);
  if (!a->rowptr || (a->nnz > 0 && (!a->colind || !a->values)))
    return grind_fail(err, errsz, GRIND_EINVAL, "A_csr: NULL rowptr, colind or values");
  if (a->rowptr[0] != 0)
    return grind_fail(err, errsz, GRIND_EINVAL, "A_csr.rowptr[0] = %d: must be 0", a->rowptr[0]);
  for (int i = 0; i < a->n; i++)
    if (a->rowptr[i + 1] < a->rowptr[i])
      return grind_fail(err, errsz, GRIND_EINVAL, "A_csr.rowptr[%d] = %d: must be >= rowptr[%d] = %d",
                  i + 1, a->rowptr[i + 1], i, a->rowptr[i]);
  if (a->rowptr[a->n] != a->nnz)
    return grind_fail(err, errsz, GRIND_EINVAL, "A_csr.rowptr[%d] = %d: must equal nnz = %d", a->n,
                a->rowptr[a->n], a->nnz);
  for (int i = 0; i < a->n; i++) {
    for (int k = a->rowptr[i]; k < a->rowptr[i + 1]; k++) {
      const int j = a->colind[k];
      if (j < 0 || j >= a->n)
        return grind_fail(err, errsz, GRIND_EINVAL, "A_csr.colind[%d] = %d (row %d): must be in [0, %d)",
                    k, j, i, a->n);
      if (!isfinite(a->values[k]))
        return grind_fail(err, errsz, GRIND_EINVAL, "A[%d][%d] = %g (A_csr.values[%d]): must be finite",
                    i, j, a->values[k], k);
      for (int q = a->rowptr[i]; q < k; q++)
        if (a->colind[q] == j)
          return grind_fail(err, errsz, GRIND_EINVAL, "A_csr: row %d has column %d twice", i, j);
    }
  }
  return GRIND_OK;
}

static int check_options(const grind_dyn_spec* s, char* err, size_t errsz) {
  if (!(isfinite(s->cvode_rtol) && s->cvode_rtol >= 0 && s->cvode_rtol < 1))
    return grind_fail(err, errsz, GRIND_EINVAL, "cvode_rtol = %g: must be in (0, 1), or 0 for 1e-8",
                s->cvode_rtol);
  if (!(isfinite(s->cvode_atol) && s->cvode_atol >= 0))
    return grind_fail(err, errsz, GRIND_EINVAL,
                "cvode_atol = %g: must be > 0, or 0 for the state-scaled default", s->cvode_atol);
  if (s->auto_zoh_max_states < 0)
    return grind_fail(err, errsz, GRIND_EINVAL, "auto_zoh_max_states = %d: must be >= 0 (0: 1000)",
                s->auto_zoh_max_states);
  return GRIND_OK;
}

static int check_structure(const grind_dyn_spec* s, char* err, size_t errsz) {
  if (!s) return grind_fail(err, errsz, GRIND_EINVAL, "spec: NULL");
  int rc = check_options(s, err, errsz);
  if (rc) return rc;
  switch (s->kind) {
    case GRIND_DYN_MODAL:
      if (s->nmodes < 0)
        return grind_fail(err, errsz, GRIND_EINVAL, "nmodes = %d: must be >= 0", s->nmodes);
      if (s->nmodes > 0 && !s->modes)
        return grind_fail(err, errsz, GRIND_EINVAL, "modes: NULL with nmodes = %d", s->nmodes);
      for (int i = 0; i < s->nmodes; i++)
        if ((rc = check_mode(&s->modes[i], i, err, errsz))) return rc;
      return check_sym_psd(s->D, 1, "D", err, errsz);
    case GRIND_DYN_DENSE: {
      if (s->A.rows != s->A.cols)
        return grind_fail(err, errsz, GRIND_EINVAL, "A: %d x %d: must be square", s->A.rows,
                    s->A.cols);
      const int n = s->A.rows;
      if (n < 1) return grind_fail(err, errsz, GRIND_EINVAL, "A: %d x %d: must have n >= 1", n, n);
      if ((rc = check_matrix(&s->A, n, n, "A", "n x n", err, errsz))) return rc;
      if ((rc = check_matrix(&s->B, n, 2, "B", "n x 2", err, errsz))) return rc;
      if ((rc = check_matrix(&s->C, 2, n, "C", "2 x n", err, errsz))) return rc;
      break;
    }
    case GRIND_DYN_SPARSE: {
      if ((rc = check_csr(&s->A_csr, err, errsz))) return rc;
      const int n = s->A_csr.n;
      if ((rc = check_matrix(&s->B, n, 2, "B", "n x 2", err, errsz))) return rc;
      if ((rc = check_matrix(&s->C, 2, n, "C", "2 x n", err, errsz))) return rc;
      break;
    }
    default:
      return grind_fail(err, errsz, GRIND_EINVAL,
                  "kind = %d: must be GRIND_DYN_MODAL (0), GRIND_DYN_DENSE (1) or "
                  "GRIND_DYN_SPARSE (2)", s->kind);
  }
  for (int i = 0; i < 4; i++)
    if (!isfinite(s->D[i]))
      return grind_fail(err, errsz, GRIND_EINVAL, "D[%d][%d] = %g: must be finite", i / 2, i % 2,
                  s->D[i]);
  return GRIND_OK;
}

/* ------------------------------------------------------------------------------------ */
/* Realisation: every kind to the canonical CSR form                                     */
/* ------------------------------------------------------------------------------------ */

static void ss_free(grind_dyn_ss* ss) {
  free(ss->rowptr);
  free(ss->colind);
  free(ss->a);
  free(ss->B);
  free(ss->C);
  memset(ss, 0, sizeof *ss);
}

static int ss_alloc(grind_dyn_ss* ss, int n, int64_t nnz) {
  memset(ss, 0, sizeof *ss);
  ss->n = n;
  ss->nnz = nnz;
  ss->rowptr = calloc((size_t)n + 1, sizeof *ss->rowptr);
  ss->colind = calloc(nnz > 0 ? (size_t)nnz : 1, sizeof *ss->colind);
  ss->a = calloc(nnz > 0 ? (size_t)nnz : 1, sizeof *ss->a);
  ss->B = calloc(n > 0 ? 2 * (size_t)n : 1, sizeof *ss->B);
  ss->C = calloc(n > 0 ? 2 * (size_t)n : 1, sizeof *ss->C);
  if (!ss->rowptr || !ss->colind || !ss->a || !ss->B || !ss->C) {
    ss_free(ss);
    return GRIND_ENOMEM;
  }
  return GRIND_OK;
}

/* One rank-one part of a mode: R = lambda e e^T. */
typedef struct mode_part {
  double w, zeta, lambda, e[2];
} mode_part;

/* The rank-one parts of mode md (1 or 2); returns their number. */
static int mode_parts(const grind_dyn_mode* md, mode_part p[2]) {
  const double w = TWO_PI * md->f_hz;
  if (md->kind == GRIND_DYN_MODE_MASS) {
    p[0] = (mode_part){w, md->zeta, 1.0 / md->mass_kg, {md->dir[0], md->dir[1]}};
    const double nd = hypot(md->dir[0], md->dir[1]);   /* exactly unit */
    p[0].e[0] /= nd;
    p[0].e[1] /= nd;
    return 1;
  }
  const double* R = md->residue;
  double l[2], e[2][2];
  sym2_eig(R[0], 0.5 * (R[1] + R[2]), R[3], l, e);
  int np = 0;
  for (int k = 0; k < 2; k++)
    if (l[k] > 1e-12 * l[0]) p[np++] = (mode_part){w, md->zeta, l[k], {e[k][0], e[k][1]}};
  return np;
}

/* Modal: per rank-one part, states q (displacement along e, m) and q' (m/s):
 *   q'' + 2 zeta w q' + w^2 q = lambda e^T u,   y += e q,
 * which is H = lambda e e^T / (s^2 + 2 zeta w s + w^2) = R / (...), block-diagonal A. */
static int realise_modal(const grind_dyn_spec* s, grind_dyn_ss* ss) {
  int n = 0;
  mode_part p[2];
  for (int i = 0; i < s->nmodes; i++) n += 2 * mode_parts(&s->modes[i], p);
  int rc = ss_alloc(ss, n, 2 * (int64_t)n);   /* rows q and q': 2 entries each */
  if (rc) return rc;
  int r = 0;
  int64_t k = 0;
  for (int i = 0; i < s->nmodes; i++) {
    const int np = mode_parts(&s->modes[i], p);
    for (int j = 0; j < np; j++, r += 2) {
      /* row r: q' = v (diagonal present as an explicit zero) */
      ss->rowptr[r] = k;
      ss->colind[k] = r;     ss->a[k++] = 0.0;
      ss->colind[k] = r + 1; ss->a[k++] = 1.0;
      /* row r+1: v' = -w^2 q - 2 zeta w v + lambda e^T u */
      ss->rowptr[r + 1] = k;
      ss->colind[k] = r;     ss->a[k++] = -p[j].w * p[j].w;
      ss->colind[k] = r + 1; ss->a[k++] = -2 * p[j].zeta * p[j].w;
      ss->B[2 * (r + 1) + 0] = p[j].lambda * p[j].e[0];
      ss->B[2 * (r + 1) + 1] = p[j].lambda * p[j].e[1];
      ss->C[r] = p[j].e[0];
      ss->C[n + r] = p[j].e[1];
    }
  }
  ss->rowptr[n] = k;
  ss->nnz = k;
  return GRIND_OK;
}

static int realise_dense(const grind_dyn_spec* s, grind_dyn_ss* ss) {
  const int n = s->A.rows;
  int64_t nnz = 0;
  for (int i = 0; i < n; i++)
    for (int j = 0; j < n; j++)
      if (i == j || s->A.v[(size_t)i * n + j] != 0) nnz++;
  int rc = ss_alloc(ss, n, nnz);
  if (rc) return rc;
  int64_t k = 0;
  for (int i = 0; i < n; i++) {
    ss->rowptr[i] = k;
    for (int j = 0; j < n; j++) {
      const double v = s->A.v[(size_t)i * n + j];
      if (i == j || v != 0) {
        ss->colind[k] = j;
        ss->a[k++] = v;
      }
    }
  }
  ss->rowptr[n] = k;
  memcpy(ss->B, s->B.v, 2 * (size_t)n * sizeof(double));
  memcpy(ss->C, s->C.v, 2 * (size_t)n * sizeof(double));
  return GRIND_OK;
}

/* Sparse: rows sorted by column, a zero diagonal inserted where the user had none. */
static int realise_sparse(const grind_dyn_spec* s, grind_dyn_ss* ss) {
  const grind_dyn_csr* A = &s->A_csr;
  const int n = A->n;
  int64_t nnz = A->nnz;
  for (int i = 0; i < n; i++) {
    int has = 0;
    for (int k = A->rowptr[i]; k < A->rowptr[i + 1]; k++) has |= A->colind[k] == i;
    nnz += !has;
  }
  int rc = ss_alloc(ss, n, nnz);
  if (rc) return rc;
  int64_t k = 0;
  for (int i = 0; i < n; i++) {
    ss->rowptr[i] = k;
    const int64_t k0 = k;
    int has = 0;
    for (int q = A->rowptr[i]; q < A->rowptr[i + 1]; q++) {
      has |= A->colind[q] == i;
      ss->colind[k] = A->colind[q];
      ss->a[k++] = A->values[q];
    }
    if (!has) {
      ss->colind[k] = i;
      ss->a[k++] = 0.0;
    }
    /* insertion sort of the row (rows are short) */
    for (int64_t p = k0 + 1; p < k; p++) {
      const int64_t c = ss->colind[p];
      const double v = ss->a[p];
      int64_t q = p - 1;
      while (q >= k0 && ss->colind[q] > c) {
        ss->colind[q + 1] = ss->colind[q];
        ss->a[q + 1] = ss->a[q];
        q--;
      }
      ss->colind[q + 1] = c;
      ss->a[q + 1] = v;
    }
  }
  ss->rowptr[n] = k;
  memcpy(ss->B, s->B.v, 2 * (size_t)n * sizeof(double));
  memcpy(ss->C, s->C.v, 2 * (size_t)n * sizeof(double));
  return GRIND_OK;
}

/* Dense row-major copy of the canonical A (n * n doubles, malloc'd). */
static double* ss_dense_A(const grind_dyn_ss* ss) {
  const size_t n = (size_t)ss->n;
  double* A = calloc(n * n > 0 ? n * n : 1, sizeof *A);
  if (!A) return NULL;
  for (size_t i = 0; i < n; i++)
    for (int64_t k = ss->rowptr[i]; k < ss->rowptr[i + 1]; k++)
      A[i * n + (size_t)ss->colind[k]] = ss->a[k];
  return A;
}

/* Largest real part of the eigenvalues of the canonical A (n >= 1). */
static int ss_max_real_eig(const grind_dyn_ss* ss, double* re) {
  double* A = ss_dense_A(ss);
  if (!A) return GRIND_ENOMEM;
  const int rc = grind_la_max_real_eig(ss->n, A, re);
  free(A);
  return rc == GRIND_LA_OK ? GRIND_OK : rc == GRIND_LA_ENOMEM ? GRIND_ENOMEM : GRIND_EINVAL;
}

/* Validates spec and realises it into ss; for DENSE and SPARSE (n <= 500) checks that A
 * is stable.  *max_re receives the largest real part of A's eigenvalues (NAN when not
 * computed).  On error ss is left empty. */
static int prepare(const grind_dyn_spec* s, grind_dyn_ss* ss, double* max_re, char* err,
                   size_t errsz) {
  memset(ss, 0, sizeof *ss);
  *max_re = NAN;
  int rc = check_structure(s, err, errsz);
  if (rc) return rc;
  rc = s->kind == GRIND_DYN_MODAL ? realise_modal(s, ss)
       : s->kind == GRIND_DYN_DENSE ? realise_dense(s, ss)
                                    : realise_sparse(s, ss);
  if (rc) return grind_fail(err, errsz, rc, "out of memory realising the model");
  memcpy(ss->D, s->D, sizeof ss->D);
  if (ss->n >= 1 && ss->n <= GRIND_DYN_EIG_CHECK_MAX) {
    rc = ss_max_real_eig(ss, max_re);
    if (rc) {
      ss_free(ss);
      return grind_fail(err, errsz, rc, "A: the eigenvalue computation failed");
    }
    /* Modal models are stable by construction (zeta = 0 is allowed: undamped modes). */
    if (s->kind != GRIND_DYN_MODAL && !(*max_re < 0)) {
      ss_free(ss);
      return grind_fail(err, errsz, GRIND_EINVAL,
                  "A: largest real part of its eigenvalues = %g: must be < 0 (the model is "
                  "unstable or undamped)", *max_re);
    }
  }
  return GRIND_OK;
}

int grind_dyn_validate(const grind_dyn_spec* spec, char* err, size_t errsz) {
  grind_dyn_ss ss;
  double re;
  int rc = prepare(spec, &ss, &re, err, errsz);
  ss_free(&ss);
  return rc;
}

/* ------------------------------------------------------------------------------------ */
/* Sparse solves with KLU (static compliance, frequency response)                        */
/* ------------------------------------------------------------------------------------ */

/* KLU factors compressed columns; a CSR matrix read as CSC is its transpose, so the
 * factor of "M^T" is built from M's CSR arrays and klu_l_tsolve then solves M x = b. */
typedef struct sparse_lu {
  klu_l_common common;
  klu_l_symbolic* sym;
  klu_l_numeric* num;
} sparse_lu;

static int lu_analyze(sparse_lu* lu, int64_t n, int64_t* rowptr, int64_t* colind) {
  memset(lu, 0, sizeof *lu);
  klu_l_defaults(&lu->common);
  lu->sym = klu_l_analyze(n, (SuiteSparse_long*)rowptr, (SuiteSparse_long*)colind, &lu->common);
  return lu->sym ? GRIND_OK : lu->common.status == KLU_OUT_OF_MEMORY ? GRIND_ENOMEM : GRIND_EINVAL;
}

static int lu_factor(sparse_lu* lu, int64_t* rowptr, int64_t* colind, double* a) {
  if (lu->num) klu_l_free_numeric(&lu->num, &lu->common);
  lu->num = klu_l_factor((SuiteSparse_long*)rowptr, (SuiteSparse_long*)colind, a, lu->sym,
                         &lu->common);
  return lu->num ? GRIND_OK : lu->common.status == KLU_OUT_OF_MEMORY ? GRIND_ENOMEM : GRIND_EINVAL;
}

/* Solves M X = R in place for nrhs column-major right-hand sides of length n. */
static int lu_solve(sparse_lu* lu, int64_t n, int nrhs, double* R) {
  return klu_l_tsolve(lu->sym, lu->num, n, nrhs, R, &lu->common) ? GRIND_OK : GRIND_EINVAL;
}

static void lu_free(sparse_lu* lu) {
  if (lu->num) klu_l_free_numeric(&lu->num, &lu->common);
  if (lu->sym) klu_l_free_symbolic(&lu->sym, &lu->common);
}

/* G = D - C A^{-1} B; if xref is not NULL, the largest |entry| of A^{-1} B (the static
 * state response to a 1 N force) in *xref. */
static int ss_static(const grind_dyn_ss* ss, double G[4], double* xref, char* err,
                     size_t errsz) {
  memcpy(G, ss->D, 4 * sizeof(double));
  if (xref) *xref = 0;
  const int n = ss->n;
  if (n == 0) return GRIND_OK;
  double* X = malloc(2 * (size_t)n * sizeof *X);   /* column-major n x 2 */
  if (!X) return grind_fail(err, errsz, GRIND_ENOMEM, "out of memory (static compliance)");
  for (int i = 0; i < n; i++) {
    X[i] = ss->B[2 * i];
    X[n + i] = ss->B[2 * i + 1];
  }
  sparse_lu lu;
  int rc = lu_analyze(&lu, n, ss->rowptr, ss->colind);
  if (!rc) rc = lu_factor(&lu, ss->rowptr, ss->colind, ss->a);
  if (!rc) rc = lu_solve(&lu, n, 2, X);
  lu_free(&lu);
  if (rc) {
    free(X);
    return grind_fail(err, errsz, rc, "A: singular (KLU status %ld): no static compliance",
                lu.common.status);
  }
  double m = 0;
  for (int j = 0; j < 2; j++)
    for (int i = 0; i < n; i++) {
      G[0 * 2 + j] -= ss->C[i] * X[(size_t)j * n + i];
      G[1 * 2 + j] -= ss->C[n + i] * X[(size_t)j * n + i];
      m = fmax(m, fabs(X[(size_t)j * n + i]));
    }
  free(X);
  if (xref) *xref = m;
  return GRIND_OK;
}

int grind_dyn_static_compliance(const grind_dyn_spec* spec, double G[4], char* err,
                                size_t errsz) {
  grind_dyn_ss ss;
  double re;
  int rc = prepare(spec, &ss, &re, err, errsz);
  if (!rc) rc = ss_static(&ss, G, NULL, err, errsz);
  ss_free(&ss);
  return rc;
}

/* H(jw) through the real 2n system [[-A, -w I], [w I, -A]] [xr; xi] = [B; 0], which is
 * (j w I - A)(xr + j xi) = B split into real and imaginary parts. */
int grind_dyn_frf(const grind_dyn_spec* spec, int nfreq, const double* f_hz, double* H_re,
                  double* H_im, char* err, size_t errsz) {
  if (nfreq < 0 || (nfreq > 0 && (!f_hz || !H_re || !H_im)))
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_dyn_frf: nfreq = %d or NULL arrays", nfreq);
  for (int q = 0; q < nfreq; q++)
    if (!(isfinite(f_hz[q]) && f_hz[q] >= 0))
      return grind_fail(err, errsz, GRIND_EINVAL, "f_hz[%d] = %g: must be >= 0 and finite", q,
                  f_hz[q]);
  grind_dyn_ss ss;
  double re;
  int rc = prepare(spec, &ss, &re, err, errsz);
  if (rc) return rc;
  const int64_t n = ss.n, N = 2 * n, nnz = 2 * ss.nnz + 2 * n;
  int64_t* rp = malloc((size_t)(N + 1) * sizeof *rp);
  int64_t* ci = malloc((size_t)(nnz > 0 ? nnz : 1) * sizeof *ci);
  double* v = malloc((size_t)(nnz > 0 ? nnz : 1) * sizeof *v);
  double* X = malloc((size_t)(N > 0 ? 2 * N : 1) * sizeof *X);
  sparse_lu lu = {0};
  if (!rp || !ci || !v || !X) {
    rc = grind_fail(err, errsz, GRIND_ENOMEM, "out of memory (frequency response)");
    goto done;
  }
  /* Pattern (values of the w blocks filled per frequency); rows sorted by column. */
  int64_t k = 0;
  for (int64_t i = 0; i < n; i++) {
    rp[i] = k;
    for (int64_t p = ss.rowptr[i]; p < ss.rowptr[i + 1]; p++) {
      ci[k] = ss.colind[p];
      v[k++] = -ss.a[p];
    }
    ci[k] = n + i;
    v[k++] = 0;   /* -w */
  }
  for (int64_t i = 0; i < n; i++) {
    rp[n + i] = k;
    ci[k] = i;
    v[k++] = 0;   /* +w */
    for (int64_t p = ss.rowptr[i]; p < ss.rowptr[i + 1]; p++) {
      ci[k] = n + ss.colind[p];
      v[k++] = -ss.a[p];
    }
  }
  rp[N] = k;
  if (n > 0 && (rc = lu_analyze(&lu, N, rp, ci))) {
    rc = grind_fail(err, errsz, rc, "frequency response: KLU analysis failed");
    goto done;
  }
  for (int q = 0; q < nfreq; q++) {
    const double w = TWO_PI * f_hz[q];
    double* hr = H_re + 4 * q;
    double* hi = H_im + 4 * q;
    memcpy(hr, ss.D, 4 * sizeof(double));
    memset(hi, 0, 4 * sizeof(double));
    if (n == 0) continue;
    for (int64_t i = 0; i < n; i++) {
      v[rp[i + 1] - 1] = -w;   /* last entry of row i: column n + i */
      v[rp[n + i]] = w;        /* first entry of row n + i: column i */
    }
    if ((rc = lu_factor(&lu, rp, ci, v))) {
      rc = grind_fail(err, errsz, rc, "f_hz[%d] = %g: j w I - A is singular (an undamped mode?)",
                q, f_hz[q]);
      goto done;
    }
    for (int j = 0; j < 2; j++)
      for (int64_t i = 0; i < N; i++) X[j * N + i] = i < n ? ss.B[2 * i + j] : 0.0;
    if ((rc = lu_solve(&lu, N, 2, X))) {
      rc = grind_fail(err, errsz, rc, "frequency response: KLU solve failed");
      goto done;
    }
    for (int o = 0; o < 2; o++)
      for (int j = 0; j < 2; j++) {
        double sr = 0, si = 0;
        for (int64_t i = 0; i < n; i++) {
          sr += ss.C[o * n + i] * X[j * N + i];
          si += ss.C[o * n + i] * X[j * N + n + i];
        }
        hr[2 * o + j] += sr;
        hi[2 * o + j] += si;
      }
  }
done:
  lu_free(&lu);
  free(rp);
  free(ci);
  free(v);
  free(X);
  ss_free(&ss);
  return rc;
}

/* ------------------------------------------------------------------------------------ */
/* Test model: the FE-like chain                                                         */
/* ------------------------------------------------------------------------------------ */

void grind_dyn_spec_free(grind_dyn_spec* spec) { free(spec); }

int grind_dyn_chain_spec(const grind_dyn_chain* c, grind_dyn_spec** out, char* err,
                         size_t errsz) {
  if (!out) return grind_fail(err, errsz, GRIND_EINVAL, "grind_dyn_chain_spec: NULL out");
  *out = NULL;
  if (!c) return grind_fail(err, errsz, GRIND_EINVAL, "chain: NULL");
  if (c->nodes < 1 || c->nodes > 1 << 22)
    return grind_fail(err, errsz, GRIND_EINVAL, "chain.nodes = %d: must be in [1, %d]", c->nodes,
                1 << 22);
  if (!(isfinite(c->node_mass_kg) && c->node_mass_kg > 0))
    return grind_fail(err, errsz, GRIND_EINVAL, "chain.node_mass_kg = %g: must be > 0",
                c->node_mass_kg);
  const double* K = c->link_stiffness_N_per_m;
  int rc = check_sym_psd(K, 0, "chain.link_stiffness_N_per_m", err, errsz);
  if (rc) return rc;
  if (!(K[0] * K[3] - K[1] * K[2] > 0))
    return grind_fail(err, errsz, GRIND_EINVAL,
                "chain.link_stiffness_N_per_m: determinant %g: must be positive definite",
                K[0] * K[3] - K[1] * K[2]);
  if (!(isfinite(c->alpha_s) && c->alpha_s >= 0))
    return grind_fail(err, errsz, GRIND_EINVAL, "chain.alpha_s = %g: must be >= 0", c->alpha_s);
  if (!(isfinite(c->beta_per_s) && c->beta_per_s >= 0))
    return grind_fail(err, errsz, GRIND_EINVAL, "chain.beta_per_s = %g: must be >= 0", c->beta_per_s);
  for (int i = 0; i < 4; i++)
    if (!isfinite(c->D[i]))
      return grind_fail(err, errsz, GRIND_EINVAL, "chain.D[%d][%d] = %g: must be finite", i / 2,
                  i % 2, c->D[i]);

  const int N = c->nodes, n = 4 * N;
  /* Position rows: 2 entries each; velocity rows: 4 per neighbouring node (itself and up
   * to two neighbours). */
  const int64_t nnz = (int64_t)2 * 2 * N + (int64_t)2 * 4 * (3 * N - 2);
  const size_t bytes = sizeof(grind_dyn_spec) + sizeof(int) * ((size_t)n + 1 + (size_t)nnz) +
                       sizeof(double) * ((size_t)nnz + 4 * (size_t)n) + 64;
  grind_dyn_spec* s = calloc(1, bytes);
  if (!s) return grind_fail(err, errsz, GRIND_ENOMEM, "chain: out of memory (%zu bytes)", bytes);
  /* Layout: the spec, then the double arrays (aligned), then the int arrays. */
  double* values = (double*)(s + 1);
  double* B = values + nnz;
  double* C = B + 2 * (size_t)n;
  int* rowptr = (int*)(C + 2 * (size_t)n);
  int* colind = rowptr + n + 1;

  const double m = c->node_mass_kg, al = c->alpha_s, be = c->beta_per_s;
  int k = 0;
  for (int i = 0; i < N; i++) {
    const int b = 4 * i;
    /* y' = vy, z' = vz (explicit zero diagonals) */
    rowptr[b] = k;
    colind[k] = b;         values[k++] = 0;
    colind[k] = b + 2;     values[k++] = 1;
    rowptr[b + 1] = k;
    colind[k] = b + 1;     values[k++] = 0;
    colind[k] = b + 3;     values[k++] = 1;
    /* m v' = -sum_j K_ij p_j - sum_j (alpha K_ij + beta M_ij) v_j (+ F at the tip) */
    for (int r = 0; r < 2; r++) {
      rowptr[b + 2 + r] = k;
      for (int j = i - 1; j <= i + 1; j++) {
        if (j < 0 || j >= N) continue;
        /* K_ij: on the diagonal the links on either side; off it -K_link */
        const double f = (j == i) ? (i == N - 1 ? 1.0 : 2.0) : -1.0;
        for (int q = 0; q < 2; q++) {
          colind[k] = 4 * j + q;
          values[k++] = -f * K[2 * r + q] / m;
        }
        for (int q = 0; q < 2; q++) {
          const double cd = al * f * K[2 * r + q] + (j == i && q == r ? be * m : 0.0);
          colind[k] = 4 * j + 2 + q;
          values[k++] = -cd / m;
        }
      }
    }
  }
  rowptr[n] = k;
  const int tip = 4 * (N - 1);
  B[2 * (tip + 2) + 0] = 1.0 / m;
  B[2 * (tip + 3) + 1] = 1.0 / m;
  C[tip] = 1.0;
  C[n + tip + 1] = 1.0;

  s->kind = GRIND_DYN_SPARSE;
  s->A_csr = (grind_dyn_csr){n, k, rowptr, colind, values};
  s->B = (grind_dyn_matrix){n, 2, B};
  s->C = (grind_dyn_matrix){2, n, C};
  memcpy(s->D, c->D, sizeof s->D);
  *out = s;
  return GRIND_OK;
}

/* ------------------------------------------------------------------------------------ */
/* Make, free, reset                                                                     */
/* ------------------------------------------------------------------------------------ */

void grind_dyn_free(grind_dyn* d) {
  if (!d) return;
  grind_dyn_cvode_free(d);
  free(d->x);
  free(d->xnew);
  free(d->Phi);
  free(d->Gamma);
  ss_free(&d->ss);
  free(d);
}

int grind_dyn_make(const grind_dyn_spec* spec, double dt_s, int method, grind_dyn** out,
                   char* err, size_t errsz) {
  if (!out) return grind_fail(err, errsz, GRIND_EINVAL, "grind_dyn_make: NULL out");
  *out = NULL;
  if (!(isfinite(dt_s) && dt_s > 0))
    return grind_fail(err, errsz, GRIND_EINVAL, "dt_s = %g: must be a positive finite number", dt_s);
  if (method != GRIND_DYN_AUTO && method != GRIND_DYN_ZOH && method != GRIND_DYN_SUNDIALS &&
      method != GRIND_DYN_SUNDIALS_FIXED)
    return grind_fail(err, errsz, GRIND_EINVAL,
                "method = %d: must be GRIND_DYN_AUTO (0), GRIND_DYN_ZOH (1), "
                "GRIND_DYN_SUNDIALS (2) or GRIND_DYN_SUNDIALS_FIXED (3)", method);
  grind_dyn* d = calloc(1, sizeof *d);
  if (!d) return grind_fail(err, errsz, GRIND_ENOMEM, "out of memory");
  d->dt = dt_s;
  int rc = prepare(spec, &d->ss, &d->max_re, err, errsz);
  if (rc) goto fail;
  const int n = d->ss.n;
  double xref = 0;
  if ((rc = ss_static(&d->ss, d->G, &xref, err, errsz))) goto fail;

  /* ZOH's dense step costs n^2 but is exact and, measured on the FE-like chain at the
   * process step, 50-300 times faster per step than CVODE up to 2048 states; its make
   * (the n^3 matrix exponential) is what bounds it: about 2 s at 1000 states.  Above
   * that AUTO takes the fixed-step ARKODE, the one whose cost per step is fixed and
   * linear in the sparse factor (the real-time choice); CVODE stays available on request
   * as the accurate, adaptive, slow one. */
  const int zmax = spec->auto_zoh_max_states > 0 ? spec->auto_zoh_max_states : 1000;
  int m = method == GRIND_DYN_AUTO ? (n <= zmax ? GRIND_DYN_ZOH : GRIND_DYN_SUNDIALS_FIXED)
                                   : method;
  if (n == 0) m = GRIND_DYN_ZOH;   /* a pure feedthrough has nothing to integrate */
  if (m == GRIND_DYN_ZOH && n > GRIND_DYN_ZOH_MAX) {
    rc = grind_fail(err, errsz, GRIND_EINVAL,
              "method zoh: %d states: dense Phi is limited to %d states; use "
              "GRIND_DYN_SUNDIALS_FIXED or GRIND_DYN_SUNDIALS", n, GRIND_DYN_ZOH_MAX);
    goto fail;
  }
  d->x = calloc(n > 0 ? (size_t)n : 1, sizeof *d->x);
  d->xnew = calloc(n > 0 ? (size_t)n : 1, sizeof *d->xnew);
  if (!d->x || !d->xnew) goto nomem;

  if (m == GRIND_DYN_ZOH) {
    d->Phi = calloc(n > 0 ? (size_t)n * n : 1, sizeof *d->Phi);
    d->Gamma = calloc(n > 0 ? 2 * (size_t)n : 1, sizeof *d->Gamma);
    if (!d->Phi || !d->Gamma) goto nomem;
    if (n > 0) {
      double* A = ss_dense_A(&d->ss);
      if (!A) goto nomem;
      const int la = grind_la_expm_zoh(n, 2, A, d->ss.B, dt_s, d->Phi, d->Gamma);
      free(A);
      if (la != GRIND_LA_OK) {
        rc = grind_fail(err, errsz, la == GRIND_LA_ENOMEM ? GRIND_ENOMEM : GRIND_EINVAL,
                  "A: the matrix exponential for the zero-order hold failed (code %d)", la);
        goto fail;
      }
    }
  } else if (m == GRIND_DYN_SUNDIALS_FIXED) {
    /* no error control: rtol and atol stay 0 in the info; ARKODE's norm weights only */
    const double atol = 1e-8 * (xref > 0 && isfinite(xref) ? xref : 1e-9);
    if ((rc = grind_dyn_arkode_make(d, atol, err, errsz))) goto fail;
  } else {
    d->rtol = spec->cvode_rtol > 0 ? spec->cvode_rtol : 1e-8;
    /* Default atol: rtol x the static state response to a 1 N force; a floor keeps it
     * positive for models whose B does not reach some states statically. */
    d->atol = spec->cvode_atol > 0 ? spec->cvode_atol
                                   : d->rtol * (xref > 0 && isfinite(xref) ? xref : 1e-9);
    if ((rc = grind_dyn_cvode_make(d, err, errsz))) goto fail;
  }
  d->method = m;
  *out = d;
  return GRIND_OK;
nomem:
  rc = grind_fail(err, errsz, GRIND_ENOMEM, "out of memory (%d states)", d->ss.n);
fail:
  grind_dyn_free(d);
  return rc;
}

void grind_dyn_reset(grind_dyn* d) {
  if (!d) return;
  if (d->ss.n > 0) memset(d->x, 0, (size_t)d->ss.n * sizeof *d->x);
  memset(&d->stats, 0, sizeof d->stats);
  d->last_error[0] = 0;
  d->resync = 1;
}

/* ------------------------------------------------------------------------------------ */
/* Access                                                                                */
/* ------------------------------------------------------------------------------------ */

int grind_dyn_nstates(const grind_dyn* d) { return d ? d->ss.n : 0; }

void grind_dyn_get_info(const grind_dyn* d, grind_dyn_info* info) {
  memset(info, 0, sizeof *info);
  info->nstates = d->ss.n;
  info->method = d->method;
  info->dt_s = d->dt;
  memcpy(info->D, d->ss.D, sizeof info->D);
  memcpy(info->static_compliance, d->G, sizeof info->static_compliance);
  info->max_real_eig = d->max_re;
  info->rtol = d->rtol;
  info->atol = d->atol;
}

void grind_dyn_output_free(const grind_dyn* d, double y[2]) {
  const int n = d->ss.n;
  const double *x = d->x, *c0 = d->ss.C, *c1 = d->ss.C + n;
  double s0 = 0, s1 = 0;
#pragma omp simd reduction(+ : s0, s1)
  for (int i = 0; i < n; i++) {
    s0 += c0[i] * x[i];
    s1 += c1[i] * x[i];
  }
  y[0] = s0;
  y[1] = s1;
}

void grind_dyn_feedthrough(const grind_dyn* d, double D[4]) {
  memcpy(D, d->ss.D, 4 * sizeof(double));
}

void grind_dyn_output(const grind_dyn* d, const double u[2], double y[2]) {
  grind_dyn_output_free(d, y);
  y[0] += d->ss.D[0] * u[0] + d->ss.D[1] * u[1];
  y[1] += d->ss.D[2] * u[0] + d->ss.D[3] * u[1];
}

void grind_dyn_get_state(const grind_dyn* d, double* x) {
  if (d->ss.n > 0) memcpy(x, d->x, (size_t)d->ss.n * sizeof *x);
}

int grind_dyn_set_state(grind_dyn* d, const double* x) {
  for (int i = 0; i < d->ss.n; i++)
    if (!isfinite(x[i])) return GRIND_EINVAL;
  if (d->ss.n > 0) memcpy(d->x, x, (size_t)d->ss.n * sizeof *x);
  d->resync = 1;
  return GRIND_OK;
}

int grind_dyn_copy(grind_dyn* dst, const grind_dyn* src) {
  if (!dst || !src || dst->ss.n != src->ss.n || dst->method != src->method ||
      dst->dt != src->dt)
    return GRIND_EINVAL;
  grind_dyn_get_state(src, dst->x);
  dst->resync = 1;
  dst->stats = src->stats;
  memcpy(dst->last_error, src->last_error, sizeof dst->last_error);
  return GRIND_OK;
}

void grind_dyn_get_stats(const grind_dyn* d, grind_dyn_stats* st) { *st = d->stats; }

const char* grind_dyn_last_error(const grind_dyn* d) { return d->last_error; }

/* ------------------------------------------------------------------------------------ */
/* The step                                                                              */
/* ------------------------------------------------------------------------------------ */

static int all_finite(const double* x, int n) {
  double probe = 0;   /* x * 0 is 0 for finite x, NaN for Inf and NaN */
#pragma omp simd reduction(+ : probe)
  for (int i = 0; i < n; i++) probe += x[i] * 0.0;
  return probe == 0;
}

/* x_{k+1} = Phi x_k + Gamma u_k: the exact solution of x' = A x + B u over dt with u held
 * (zero-order hold), so the step adds no discretisation error of its own. */
static void zoh_step(const grind_dyn* d, const double u[2], double* xn) {
  const int n = d->ss.n;
  const double* x = d->x;
  for (int i = 0; i < n; i++) {
    const double* row = d->Phi + (size_t)i * n;
    double s = d->Gamma[2 * i] * u[0] + d->Gamma[2 * i + 1] * u[1];
#pragma omp simd reduction(+ : s)
    for (int j = 0; j < n; j++) s += row[j] * x[j];
    xn[i] = s;
  }
}

/* Counts a refused step and says why (no floating-point formatting on this path). */
static int refuse(grind_dyn* d, int64_t* counter, const char* why) {
  d->stats.failures++;
  (*counter)++;
  snprintf(d->last_error, sizeof d->last_error, "step %lld: %s", (long long)d->stats.steps,
           why);
  return GRIND_ENUMERIC;
}

int grind_dyn_advance(grind_dyn* d, const double u[2]) {
  const int n = d->ss.n;
  if (!isfinite(u[0]) || !isfinite(u[1]))
    return refuse(d, &d->stats.nonfinite, "the force u is not finite; state kept");
  d->u[0] = u[0];
  d->u[1] = u[1];
  if (n == 0) {
    d->stats.steps++;
    return GRIND_OK;
  }
  if (d->method == GRIND_DYN_ZOH) {
    zoh_step(d, u, d->xnew);
    if (!all_finite(d->xnew, n))
      return refuse(d, &d->stats.nonfinite, "the new state is not finite; state kept");
    double* t = d->x;   /* the new state becomes current; the old one is scratch */
    d->x = d->xnew;
    d->xnew = t;
  } else {
    memcpy(d->xnew, d->x, (size_t)n * sizeof *d->x);   /* checkpoint x_k */
    const int rc = d->method == GRIND_DYN_SUNDIALS_FIXED ? grind_dyn_arkode_advance(d)
                                                         : grind_dyn_cvode_advance(d);
    if (rc) {
      memcpy(d->x, d->xnew, (size_t)n * sizeof *d->x);
      d->resync = 1;
      d->stats.failures++;
      d->stats.solver_failures++;
      return GRIND_ENUMERIC;   /* last_error filled by the integrator */
    }
    if (!all_finite(d->x, n)) {
      memcpy(d->x, d->xnew, (size_t)n * sizeof *d->x);
      d->resync = 1;   /* the fixed-step integrator holds the non-finite state */
      return refuse(d, &d->stats.nonfinite, "the new state is not finite; state kept");
    }
  }
  d->stats.steps++;
  return GRIND_OK;
}
