/*
 * engage.c -- the wheel's engagement with the z-buffer (paper §2.2, eq. 6; Fig. 2).
 *
 * Per step the wheel is a circle in the Y-Z plane, extruded over its width along X.  For
 * every row under it we compute once the height of the wheel's surface and the contact
 * angle beta; then each column under the wheel is cut to those heights in one contiguous,
 * vectorisable loop (the z-buffer is column-major for exactly this).  What a column loses
 * in the step is its strip volume; eq. 6's trapezium between segments i and i+1, summed
 * over a column whose first and last touched segments lose nothing, is the sum of the
 * segment reductions times dx*dy, which is what we add up.  Eq. 7 applies the force of
 * element i at the radius of segment i+1; summed over a column that weights segment k by
 * the mean of the angles of rows k and k+1, which is what w_sin and w_cos hold.
 */
#include "internal.h"

#include <math.h>
#include <string.h>

/* How far behind the wheel's lowest point (towards where it came from) rows may still be
 * cut, or a negative number when all of them may.  After a step every row of its
 * footprint lies at or below that step's wheel profile (the cut made it so, and rows the
 * step skipped satisfied it already).  Travelling by dY > 0 with the lowest point at most
 * `drop` lower than before, a row |u| behind the new lowest point had been behind by
 * |u| - dY, and the wheel profile there rose by at least (2|u| dY - dY^2) / 2R (the arc
 * rises at least as fast as its parabola); it cannot cut that row if this exceeds drop,
 * i.e. beyond |u| = drop R / dY + dY / 2.  Valid only while X and the direction of travel
 * stay the same and the step is shorter than half the footprint. */
static double trailing_reach(const grind_model* m, const grind_state* s, const grind_pose* p,
                             double half, double lift_m) {
  if (!s->trail_valid || p->x_m != s->prev_x_m) return -1;
  double step_y = p->y_m - s->prev_y_m, dist = fabs(step_y);
  if (dist == 0 || (step_y > 0) != (s->prev_dir > 0) || dist > 0.5 * half) return -1;
  double drop = s->prev_zeff_m - (p->z_m + lift_m);
  if (drop < 0) drop = 0;
  return drop * m->radius_m / dist + dist + 2 * m->cfg.dy_m;
}

int grind_engage_prepare(const grind_model* m, grind_state* s, const grind_pose* p,
                         double lift_m, grind_footprint* fp) {
  const double R = m->radius_m, dx = m->cfg.dx_m, dy = m->cfg.dy_m;
  double depth = s->z_top_m - p->z_m;
  if (depth <= 0) return 0;
  double half = depth >= R ? R : sqrt(depth * (2 * R - depth));

  long ix0 = lround(p->x_m / dx), ix1 = ix0 + m->wheel_cols;
  if (ix0 < 0) ix0 = 0;
  if (ix1 > m->nx) ix1 = m->nx;
  double ylo = p->y_m - half, yhi = p->y_m + half;
  double reach = lift_m >= 0 ? trailing_reach(m, s, p, half, lift_m) : -1;
  fp->trimmed = 0;
  if (reach >= 0 && reach < half) {
    fp->trimmed = 1;
    if (p->y_m > s->prev_y_m) ylo = p->y_m - reach;
    else yhi = p->y_m + reach;
  }
  double lo = floor(ylo / dy - 0.5), hi = ceil(yhi / dy - 0.5) + 1;
  if (lo < 0) lo = 0;
  if (hi > m->ny) hi = m->ny;
  if (ix1 <= ix0 || hi <= lo) return 0;
  if (hi - lo > m->max_rows - 1) hi = lo + m->max_rows - 1; /* cannot happen: half <= R */
  fp->ix0 = (int)ix0;
  fp->ix1 = (int)ix1;
  fp->iy0 = (int)lo;
  fp->iy1 = (int)hi;

  /* Row geometry in two branch-free (vectorisable) loops: first each row's contact angle
   * and wheel height, then the eq. 7 weights as the mean over rows k and k+1.  The row
   * after the last is computed into the spare slot at index n (max_rows has two). */
  const double zrel = p->z_m - s->z_datum_m, inv_r = 1.0 / R;
  const double u0 = ((double)fp->iy0 + 0.5) * dy - p->y_m;
  const int n = fp->iy1 - fp->iy0;
  float* restrict wz = s->wheel_z;
  float* restrict ws = s->w_sin;
  float* restrict wc = s->w_cos;
#pragma omp simd
  for (int k = 0; k <= n; k++) {
    double u = u0 + (double)k * dy;
    double sb = u * inv_r;
    sb = sb > 1 ? 1 : sb;
    sb = sb < -1 ? -1 : sb;
    double cb = sqrt(1 - sb * sb);
    /* R - sqrt(R^2 - u^2) = u^2 / (R (1 + cos beta)), without cancellation for |u| << R;
     * a row beyond the wheel (|u| >= R) is pushed out of reach.  Computed for every row
     * and then selected (1 + cb >= 1), so that the loop has no branch and vectorises. */
    double rise = u * u / (R * (1 + cb));
    rise = fabs(u) < R ? rise : 1e30;
    wz[k] = (float)(zrel + rise);
    ws[k] = (float)sb;
    wc[k] = (float)cb;
  }
#pragma omp simd
  for (int k = 0; k < n; k++) {
    ws[k] = 0.5f * (ws[k] + ws[k + 1]);
    wc[k] = 0.5f * (wc[k] + wc[k + 1]);
  }
  return 1;
}

/* One column: cut col[0..n) to the wheel heights raised by lift, summing what it lost.
 * GRIND_CUT_SAVE also keeps the heights before the cut in save[0..n); GRIND_CUT_AGAIN
 * cuts from those kept heights instead of col's (it replaces the kept cut by one at
 * another lift).  The three loops do the same arithmetic in the same order. */
static inline void cut_column(float* restrict col, float* restrict save,
                              const float* restrict wz, const float* restrict ws,
                              const float* restrict wc, int n, float lift, int mode,
                              float acc[4]) {
  float sum = 0, ssin = 0, scos = 0, cells = 0;
  if (mode == GRIND_CUT_SAVE) {
#pragma omp simd reduction(+ : sum, ssin, scos, cells)
    for (int k = 0; k < n; k++) {
      float h = col[k], w = wz[k] + lift;
      float c = h < w ? h : w;
      float d = h - c;
      save[k] = h;
      col[k] = c;
      sum += d;
      ssin += d * ws[k];
      scos += d * wc[k];
      cells += d > 0 ? 1.0f : 0.0f;
    }
  } else if (mode == GRIND_CUT_AGAIN) {
#pragma omp simd reduction(+ : sum, ssin, scos, cells)
    for (int k = 0; k < n; k++) {
      float h = save[k], w = wz[k] + lift;
      float c = h < w ? h : w;
      float d = h - c;
      col[k] = c;
      sum += d;
      ssin += d * ws[k];
      scos += d * wc[k];
      cells += d > 0 ? 1.0f : 0.0f;
    }
  } else {
#pragma omp simd reduction(+ : sum, ssin, scos, cells)
    for (int k = 0; k < n; k++) {
      float h = col[k], w = wz[k] + lift;
      float c = h < w ? h : w;
      float d = h - c;
      col[k] = c;
      sum += d;
      ssin += d * ws[k];
      scos += d * wc[k];
      cells += d > 0 ? 1.0f : 0.0f;
    }
  }
  acc[0] = sum;
  acc[1] = ssin;
  acc[2] = scos;
  acc[3] = cells;
}

void grind_engage_cut(const grind_model* m, grind_state* s, const grind_footprint* fp,
                      float lift_m, int mode) {
  const double area = m->cfg.dx_m * m->cfg.dy_m;
  const int n = fp->iy1 - fp->iy0;
  s->cells_swept += (int64_t)n * (fp->ix1 - fp->ix0);
  float* save = s->cut_undo;
  for (int ix = fp->ix0; ix < fp->ix1; ix++, save += n) {
    float acc[4];
    float* col = s->z + (size_t)ix * (size_t)m->ny + (size_t)fp->iy0;
    cut_column(col, save, s->wheel_z, s->w_sin, s->w_cos, n, lift_m, mode, acc);
    s->strip_dv[ix] = (double)acc[0] * area;
    s->strip_sin[ix] = acc[1];
    s->strip_cos[ix] = acc[2];
    s->strip_cells[ix] = acc[3];
  }
}

void grind_engage_undo(const grind_model* m, grind_state* s, const grind_footprint* fp) {
  const int n = fp->iy1 - fp->iy0;
  const float* save = s->cut_undo;
  for (int ix = fp->ix0; ix < fp->ix1; ix++, save += n)
    memcpy(s->z + (size_t)ix * (size_t)m->ny + (size_t)fp->iy0, save, (size_t)n * sizeof *save);
}
