/*
 * probe_cut.c -- the compute probe: the bare cut of the reference pass as a minimal loop.
 *
 * What it does, per step: the wheel's lowest point advances by exactly one row (dy); for
 * each of the wheel_cols columns under the wheel, the rows of the window (3 behind the
 * lowest point, the contact half-length ahead, as the library's rigid footprint) are cut
 * to the wheel arc (paper §2.2, eq. 6: each segment clipped to the arc, the clipped height
 * summed as removed volume) and the eq. 7 projection sums are formed per cell (removed
 * height x sin and x cos of the contact angle) with the count of shortened segments: the
 * same arithmetic per cell as libgrind's cut (engage.c, cut_column).  The window's totals
 * (a force sum over the wheel width) are accumulated per step.
 *
 * What it leaves out, and the library has to amortise: the arc is computed once (the
 * library computes it per step, because a pose need not advance by whole rows); no strip
 * force law (eqs. 1-5, a pow per column), no contact solve, no output filter, no pose or
 * footprint bookkeeping.  It is compiled with the library's flags (-O3 plus
 * GRIND_OPT_FLAGS: -fopenmp-simd, -march=native), so its loop vectorises as ours do.
 */
#include "probe_cut.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bench_util.h"

/* One column's window: clip to the arc, sum the removed height, its projections, count. */
static inline void probe_column(float* restrict col, const float* restrict wz,
                                const float* restrict ws, const float* restrict wc, int n,
                                float acc[4]) {
  float sum = 0, ssin = 0, scos = 0, cells = 0;
#pragma omp simd reduction(+ : sum, ssin, scos, cells)
  for (int k = 0; k < n; k++) {
    float h = col[k], w = wz[k];
    float c = h < w ? h : w;
    float d = h - c;
    col[k] = c;
    sum += d;
    ssin += d * ws[k];
    scos += d * wc[k];
    cells += d > 0 ? 1.0f : 0.0f;
  }
  acc[0] = sum;
  acc[1] = ssin;
  acc[2] = scos;
  acc[3] = cells;
}

struct probe_cut {
  int nx, ny, cols, behind, ahead, rows;
  double dx, dy;
  float *z, *wz, *ws, *wc;
};

void probe_cut_free(probe_cut* p) {
  if (!p) return;
  free(p->z);
  free(p->wz);
  free(p->ws);
  free(p->wc);
  free(p);
}

probe_cut* probe_cut_make(int nx, int ny, int wheel_cols, double dx, double dy, double R,
                          double a) {
  probe_cut* p = calloc(1, sizeof *p);
  if (!p) return NULL;
  p->nx = nx;
  p->ny = ny;
  p->cols = wheel_cols < nx ? wheel_cols : nx;
  p->dx = dx;
  p->dy = dy;
  p->behind = 3;
  p->ahead = (int)ceil(sqrt(a * (2 * R - a)) / dy) + 1;
  p->rows = p->behind + p->ahead; /* window rows: offsets -behind .. ahead-1 */
  p->z = malloc((size_t)nx * (size_t)ny * sizeof *p->z);
  p->wz = malloc((size_t)(p->rows + 1) * sizeof *p->wz);
  p->ws = malloc((size_t)(p->rows + 1) * sizeof *p->ws);
  p->wc = malloc((size_t)(p->rows + 1) * sizeof *p->wc);
  if (!p->z || !p->wz || !p->ws || !p->wc) {
    probe_cut_free(p);
    return NULL;
  }
  /* The arc once: row offset j from the lowest point, u = j dy. */
  for (int i = 0; i <= p->rows; i++) {
    double u = (double)(i - p->behind) * dy, sb = u / R, cb = sqrt(1 - sb * sb);
    p->wz[i] = (float)(-a + u * u / (R * (1 + cb)));
    p->ws[i] = (float)sb;
    p->wc[i] = (float)cb;
  }
  for (int i = 0; i < p->rows; i++) {
    p->ws[i] = 0.5f * (p->ws[i] + p->ws[i + 1]);
    p->wc[i] = 0.5f * (p->wc[i] + p->wc[i + 1]);
  }
  return p;
}

double probe_cut_pass(probe_cut* p, probe_result* r) {
  const int nx = p->nx, ny = p->ny, cols = p->cols, rows = p->rows;
  float* z = p->z;
  memset(z, 0, (size_t)nx * (size_t)ny * sizeof *z); /* flat workpiece, untimed */
  const long steps = (long)ny + rows; /* the lowest point from row -ahead to ny + behind */
  double cells = 0, engaged = 0, vol = 0, check = 0;
  const double t0 = now_s();
  for (long st = 0; st < steps; st++) {
    long lo = st - p->ahead - p->behind, hi = lo + rows; /* window rows [lo, hi) */
    long k0 = lo < 0 ? -lo : 0;                          /* offset into the arc */
    if (lo < 0) lo = 0;
    if (hi > ny) hi = ny;
    const int n = (int)(hi - lo);
    if (n <= 0) continue;
    double tv = 0, tsin = 0, tcos = 0, tcells = 0; /* window totals: the force sum */
    for (int ix = 0; ix < cols; ix++) {
      float acc[4];
      probe_column(z + (size_t)ix * (size_t)ny + (size_t)lo, p->wz + k0, p->ws + k0,
                   p->wc + k0, n, acc);
      tv += acc[0];
      tsin += acc[1];
      tcos += acc[2];
      tcells += acc[3];
    }
    cells += (double)n * cols;
    engaged += tcells;
    vol += tv * p->dx * p->dy;
    check += tv + tsin + tcos;
  }
  const double t = now_s() - t0;
  r->cells = cells;
  r->engaged = engaged;
  r->volume_m3 = vol;
  r->checksum = check;
  return t;
}
