/*
 * linalg_eigen.cpp -- the only C++ in libgrind: a small extern "C" shim over Eigen.
 *
 * The machine dynamics need a matrix exponential (exact zero-order hold), eigenvalues
 * (is a user's A stable?) and, for identification, a rank-revealing least-squares solve.
 * Writing those by hand in C is how subtle numerical bugs are born; Eigen has them, well
 * tested.  This file keeps Eigen, and C++, behind linalg.h: row-major double arrays across
 * the boundary, Eigen's own column-major matrices inside, every exception caught here and
 * turned into a negative GRIND_LA_* code.  Everything allocates; it runs at make time.
 */
#include "linalg.h"

/* GCC 12 warns about its own AVX-512 intrinsics (_mm256_undefined_pd) once they are
 * inlined into Eigen's reductions with -march=native; a known false positive. */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include <Eigen/Dense>
#include <unsupported/Eigen/MatrixFunctions>

#include <algorithm>
#include <cmath>
#include <limits>
#include <new>

namespace {

using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;

bool all_finite(const double* v, long count) {
  for (long i = 0; i < count; i++)
    if (!std::isfinite(v[i])) return false;
  return true;
}

/* Parlett-Reinsch balancing (as LAPACK's dgebal without the permutations): replaces A by
 * D^-1 A D, D = diag(d) with powers of two (so exact in floating point), until the
 * off-diagonal norms of every row and its column are within a factor of two.  Returns d. */
Vec balance(Mat& A) {
  const Eigen::Index n = A.rows();
  Vec d = Vec::Ones(n);
  const double radix = 2.0, sqrdx = radix * radix;
  bool done = false;
  for (int sweep = 0; sweep < 64 && !done; sweep++) {
    done = true;
    for (Eigen::Index i = 0; i < n; i++) {
      double c = A.col(i).cwiseAbs().sum() - std::abs(A(i, i));
      double r = A.row(i).cwiseAbs().sum() - std::abs(A(i, i));
      if (c == 0.0 || r == 0.0) continue;
      const double s = c + r;
      double f = 1.0, g = r / radix;
      while (c < g) { f *= radix; c *= sqrdx; }
      g = r * radix;
      while (c > g) { f /= radix; c /= sqrdx; }
      if ((c + r) / f < 0.95 * s) {
        done = false;
        d(i) *= f;
        A.row(i) /= f;
        A.col(i) *= f;
      }
    }
  }
  return d;
}

/* The nearest power of two to v > 0 (1 for anything else). */
double pow2_near(double v) {
  if (!(v > 0) || !std::isfinite(v)) return 1.0;
  return std::ldexp(1.0, (int)std::lround(std::log2(v)));
}

}  // namespace

extern "C" int grind_la_expm_zoh(int n, int m, const double* A, const double* B, double dt,
                                 double* Phi, double* Gamma) {
  try {
    if (n < 0 || m < 0 || !(dt > 0) || !std::isfinite(dt)) return GRIND_LA_EINVAL;
    if (n == 0) return GRIND_LA_OK;
    if (!A || !Phi || (m > 0 && (!B || !Gamma))) return GRIND_LA_EINVAL;
    if (!all_finite(A, (long)n * n) || (m > 0 && !all_finite(B, (long)n * m)))
      return GRIND_LA_ENONFINITE;

    Mat Ab = Eigen::Map<const RowMat>(A, n, n);
    const Vec d = balance(Ab);                       /* Ab = D^-1 A D */
    Mat Bb = Mat::Zero(n, m);
    if (m > 0) Bb = d.cwiseInverse().asDiagonal() * Eigen::Map<const RowMat>(B, n, m);
    /* Input scale sigma: the blocks [A, B sigma] of comparable size (T = diag(D, sigma)). */
    const double na = Ab.cwiseAbs().colwise().sum().maxCoeff();
    const double nb = m > 0 ? Bb.cwiseAbs().colwise().sum().maxCoeff() : 0.0;
    const double sigma = (na > 0 && nb > 0) ? pow2_near(na / nb) : 1.0;

    Mat M = Mat::Zero(n + m, n + m);
    M.topLeftCorner(n, n) = Ab * dt;
    if (m > 0) M.topRightCorner(n, m) = Bb * (sigma * dt);
    const Mat E = M.exp();
    if (!E.allFinite()) return GRIND_LA_ENONFINITE;

    /* Undo the similarity: Phi = D Phib D^-1, Gamma = D Gammab / sigma. */
    Eigen::Map<RowMat> P(Phi, n, n);
    P = d.asDiagonal() * E.topLeftCorner(n, n) * d.cwiseInverse().asDiagonal();
    if (m > 0) {
      Eigen::Map<RowMat> G(Gamma, n, m);
      G = d.asDiagonal() * E.topRightCorner(n, m) / sigma;
    }
    return GRIND_LA_OK;
  } catch (const std::bad_alloc&) {
    return GRIND_LA_ENOMEM;
  } catch (...) {
    return GRIND_LA_EEXCEPT;
  }
}

extern "C" int grind_la_max_real_eig(int n, const double* A, double* re) {
  try {
    if (n < 1 || !A || !re) return GRIND_LA_EINVAL;
    if (!all_finite(A, (long)n * n)) return GRIND_LA_ENONFINITE;
    Mat Ab = Eigen::Map<const RowMat>(A, n, n);
    balance(Ab);                                     /* eigenvalues are unchanged */
    Eigen::EigenSolver<Mat> es(Ab, /*computeEigenvectors=*/false);
    if (es.info() != Eigen::Success) return GRIND_LA_ENOCONV;
    *re = es.eigenvalues().real().maxCoeff();
    return GRIND_LA_OK;
  } catch (const std::bad_alloc&) {
    return GRIND_LA_ENOMEM;
  } catch (...) {
    return GRIND_LA_EEXCEPT;
  }
}

extern "C" int grind_la_lstsq(int rows, int cols, const double* M, const double* b, double* x,
                              double* cov_unscaled) {
  try {
    if (cols < 1 || rows < cols || !M || !b || !x) return GRIND_LA_EINVAL;
    if (!all_finite(M, (long)rows * cols) || !all_finite(b, rows)) return GRIND_LA_ENONFINITE;
    Mat Ms = Eigen::Map<const RowMat>(M, rows, cols);
    const Eigen::Map<const Vec> bv(b, rows);
    /* Equilibrate the columns, so that the rank test does not depend on their units. */
    Vec cs = Ms.colwise().norm().transpose();
    for (int j = 0; j < cols; j++) {
      if (cs(j) == 0.0) return GRIND_LA_ESINGULAR;
      cs(j) = 1.0 / cs(j);
    }
    Ms = Ms * cs.asDiagonal();
    Eigen::BDCSVD<Mat> svd(Ms, Eigen::ComputeThinU | Eigen::ComputeThinV);
    if (svd.info() != Eigen::Success) return GRIND_LA_ENOCONV;
    const Vec& s = svd.singularValues();
    const double tol = s(0) * std::max(rows, cols) * std::numeric_limits<double>::epsilon();
    if (!(s(cols - 1) > tol)) return GRIND_LA_ESINGULAR;
    const Vec sinv = s.cwiseInverse();
    const Vec xs = svd.matrixV() * (sinv.asDiagonal() * (svd.matrixU().transpose() * bv));
    const Vec xv = cs.asDiagonal() * xs;
    if (!xv.allFinite()) return GRIND_LA_ENONFINITE;
    Eigen::Map<Vec>(x, cols) = xv;
    if (cov_unscaled) {
      const Mat W = cs.asDiagonal() * svd.matrixV() * sinv.asDiagonal();
      Eigen::Map<RowMat>(cov_unscaled, cols, cols) = W * W.transpose();
    }
    return GRIND_LA_OK;
  } catch (const std::bad_alloc&) {
    return GRIND_LA_ENOMEM;
  } catch (...) {
    return GRIND_LA_EEXCEPT;
  }
}
