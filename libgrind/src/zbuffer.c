/*
 * zbuffer.c -- the workpiece as a field of vertical segments (paper §2.2, Fig. 1).
 *
 * Heights are floats relative to a datum held in double; rebasing the datum near the
 * current cut depth keeps single precision sharp however deep a programme goes.
 */
#include "internal.h"

#include <math.h>

void grind_zbuffer_rebase(const grind_model* m, grind_state* s, double new_datum_m) {
  size_t cells = (size_t)m->nx * (size_t)m->ny;
  double shift = s->z_datum_m - new_datum_m;
  float top = -HUGE_VALF;
  for (size_t i = 0; i < cells; i++) {
    float z = (float)((double)s->z[i] + shift);
    s->z[i] = z;
    top = z > top ? z : top;
  }
  s->z_datum_m = new_datum_m;
  /* The sweep is already over every segment: tighten the bound on the highest one, so
   * that the footprint shrinks as the workpiece is ground down. */
  s->z_top_m = new_datum_m + (double)top;
}

double grind_zbuffer_height(const grind_model* m, const grind_state* s, int ix, int iy) {
  return s->z_datum_m + (double)s->z[(size_t)ix * (size_t)m->ny + (size_t)iy];
}

void grind_zbuffer_heights(const grind_model* m, const grind_state* s, double* dst) {
  size_t cells = (size_t)m->nx * (size_t)m->ny;
  for (size_t i = 0; i < cells; i++) dst[i] = s->z_datum_m + (double)s->z[i];
}

double grind_zbuffer_removed_volume(const grind_model* m, const grind_state* s) {
  size_t cells = (size_t)m->nx * (size_t)m->ny;
  double sum = 0;
  for (size_t i = 0; i < cells; i++) sum += (double)s->z[i];
  return -(sum + s->z_datum_m * (double)cells) * m->cfg.dx_m * m->cfg.dy_m;
}

void grind_zbuffer_set_heights(const grind_model* m, grind_state* s, const double* src) {
  size_t cells = (size_t)m->nx * (size_t)m->ny;
  double top = -HUGE_VAL;
  for (size_t i = 0; i < cells; i++) {
    s->z[i] = (float)(src[i] - s->z_datum_m);
    if (src[i] > top) top = src[i];
  }
  s->z_top_m = top;
  s->trail_valid = 0;
}
