/*
 * linalg.h -- the dense linear algebra libgrind borrows from Eigen, behind a C interface.
 *
 * libgrind is C11; the few dense operations that are hard to get right by hand (the
 * matrix exponential for the exact zero-order-hold discretisation of the machine
 * dynamics, the eigenvalues that tell whether a user's A is stable, a rank-revealing
 * least-squares solve for identification, paper eq. 16) are done by Eigen in one C++17
 * file, linalg_eigen.cpp.  This header is its whole interface: plain row-major double
 * arrays in, plain arrays out, a negative GRIND_LA_* code on failure.  No C++ exception
 * crosses it.  Private to the library (not installed); all functions allocate, so they
 * belong at make time, never in a step.
 */
#ifndef GRIND_LINALG_H
#define GRIND_LINALG_H

#ifdef __cplusplus
extern "C" {
#endif

enum grind_la_error {
  GRIND_LA_OK = 0,
  GRIND_LA_EINVAL = -1,    /* a size is negative, a pointer NULL, dt not positive, ... */
  GRIND_LA_ENONFINITE = -2, /* an input entry, or the result, is NaN or infinite */
  GRIND_LA_ESINGULAR = -3, /* lstsq: the columns are linearly dependent (rank < cols) */
  GRIND_LA_ENOCONV = -4,   /* an iterative decomposition did not converge */
  GRIND_LA_ENOMEM = -5,    /* std::bad_alloc */
  GRIND_LA_EEXCEPT = -6,   /* any other C++ exception, caught at the boundary */
};

/* Zero-order-hold discretisation of x' = A x + B u with u held over dt:
 *   x(t + dt) = Phi x(t) + Gamma u,  Phi = e^{A dt},  Gamma = int_0^dt e^{A s} ds B,
 * read off the exponential of the augmented matrix [[A, B], [0, 0]] dt, whose top blocks
 * are [Phi, Gamma].  The augmented matrix is balanced first (a diagonal similarity by
 * powers of two on the states, and a scale on the inputs) so that states of very
 * different units (m next to m/s, omega^2 ~ 1e8) keep their relative accuracy.
 * A: n x n, B: n x m, Phi: n x n, Gamma: n x m, all row-major.  n = 0 is accepted. */
int grind_la_expm_zoh(int n, int m, const double* A, const double* B, double dt,
                      double* Phi, double* Gamma);

/* Largest real part of the eigenvalues of the n x n row-major A, in *re (n >= 1). */
int grind_la_max_real_eig(int n, const double* A, double* re);

/* Least squares: x minimising |M x - b|_2 for the rows x cols row-major M (rows >= cols
 * >= 1), through an SVD.  If cov_unscaled is not NULL it receives (M^T M)^{-1}
 * (cols x cols, row-major); multiply by the residual variance |M x - b|^2 / (rows - cols)
 * for the parameter covariance.  GRIND_LA_ESINGULAR when M has numerically dependent
 * columns (then x is not written). */
int grind_la_lstsq(int rows, int cols, const double* M, const double* b, double* x,
                   double* cov_unscaled);

#ifdef __cplusplus
}
#endif
#endif /* GRIND_LINALG_H */
