/*
 * surface.c -- grind-processd's surfaces (procd.h): each finished segment's profile along
 * Y under the wheel's centre on GRIND_SURFACE (as sim.py's profile_m), in tiles of 256
 * rows; the final z-buffer file; the initial heights.
 */
#include <stdlib.h>
#include <string.h>

#include "procd.h"

#define TILE 256

int surf_init(procd* d) {
  d->sp.z = calloc((size_t)d->model.ny, sizeof *d->sp.z);
  d->sp.offset = -1;
  return d->sp.z ? GRIND_OK : GRIND_ENOMEM;
}

void surf_pump(procd* d, int max_tiles) {
  surface_pub* s = &d->sp;
  const grind_model* m = &d->model;
  for (int t = 0; s->offset >= 0 && (max_tiles <= 0 || t < max_tiles); t++) {
    grindmsg_surface_snapshot_t msg;
    memset(&msg, 0, sizeof msg);
    msg.step = s->step;
    msg.pass_index = s->index;
    msg.column = s->column;
    msg.ny = m->ny;
    msg.offset = s->offset;
    msg.n = m->ny - s->offset < TILE ? m->ny - s->offset : TILE;
    msg.dy_m = m->cfg.dy_m;
    memcpy(msg.z_m, s->z + s->offset, (size_t)msg.n * sizeof(double));
    gd_send_surface(&d->t, &msg);
    s->offset += msg.n;
    if (s->offset >= m->ny) {
      s->offset = -1;
      s->sent++;
    }
  }
}

/* The profile of the segment just finished (d->seg_index; none before the first), whose
 * last step is last_step.  A profile still pending is published whole first. */
void surf_take(procd* d, int64_t last_step) {
  if (d->seg_index < 0) return;
  surface_pub* s = &d->sp;
  if (s->offset >= 0) surf_pump(d, 0);
  const grind_model* m = &d->model;
  int col = (int)((d->seg_x_m + 0.5 * m->cfg.wheel_width_m) / m->cfg.dx_m);
  if (col > m->nx - 1) col = m->nx - 1;
  if (col < 0) col = 0;
  for (int iy = 0; iy < m->ny; iy++) s->z[iy] = grind_zbuffer_height(m, d->state, col, iy);
  s->index = d->seg_index;
  s->column = col;
  s->step = last_step;
  s->offset = 0;
}

int surf_write(const procd* d, const char* path) {
  size_t n = (size_t)d->model.nx * (size_t)d->model.ny;
  double* h = malloc(n * sizeof *h);
  if (!h) return GRIND_ENOMEM;
  grind_zbuffer_heights(&d->model, d->state, h);
  char tmp[600];
  snprintf(tmp, sizeof tmp, "%s.tmp", path);
  FILE* f = fopen(tmp, "wb");
  int rc = GRIND_EIO;
  if (f) {
    rc = fwrite(h, sizeof *h, n, f) == n ? GRIND_OK : GRIND_EIO;
    if (fclose(f) != 0) rc = GRIND_EIO;
    if (rc == GRIND_OK && rename(tmp, path) != 0) rc = GRIND_EIO;
  }
  free(h);
  return rc;
}

int surf_read_heights(procd* d, const char* path, char* err, size_t errsz) {
  size_t n = (size_t)d->model.nx * (size_t)d->model.ny;
  double* h = malloc(n * sizeof *h);
  FILE* f = fopen(path, "rb");
  int rc = GRIND_EIO;
  if (h && f && fread(h, sizeof *h, n, f) == n && fgetc(f) == EOF && gd_all_finite(h, (int)n)) {
    grind_zbuffer_set_heights(&d->model, d->state, h);
    rc = GRIND_OK;
  } else {
    snprintf(err, errsz, "%s: expected %zu finite doubles (nx x ny)", path, n);
  }
  if (f) fclose(f);
  free(h);
  return rc;
}
