/*
 * model.c -- configuration defaults, validation, and the making of models and states.
 *
 * All allocation of libgrind happens here, once, so that the step never calls the
 * allocator (tests/c/test_alloc.c proves it).  Validation names the field, its value and
 * the allowed range, because a user who mistyped a config deserves to be told which key.
 */
#include "internal.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

const char* grind_strerror(int code) {
  switch (code) {
    case GRIND_OK: return "success";
    case GRIND_EINVAL: return "invalid argument";
    case GRIND_ENOMEM: return "out of memory";
    case GRIND_ERANGE: return "out of range";
    case GRIND_ENUMERIC: return "non-finite value in the step";
    case GRIND_EIO: return "file error or invalid checkpoint";
    default: return "unknown error";
  }
}

size_t grind_sizeof_config(void) { return sizeof(grind_config); }
size_t grind_sizeof_model(void) { return sizeof(grind_model); }
size_t grind_sizeof_state(void) { return sizeof(grind_state); }
size_t grind_record_ncols(void) { return GRIND_REC_NCOLS; }

void grind_config_default(grind_config* c) {
  memset(c, 0, sizeof *c);
  c->wheel_diameter_m = 0.400;
  c->wheel_width_m = 0.057;
  c->wheel_spin = 1;
  c->workpiece_length_m = 0.260;
  c->workpiece_width_m = 0.210;
  c->dx_m = 1e-3;
  c->dy_m = 1e-5;
  c->max_grid_bytes = 0;
  c->K_J_per_m3 = 25.99e9;  /* Table 2: 25.99 J/mm^3 */
  c->n = 0.11569;           /* Table 2 */
  c->mu = 1.8572;           /* Table 2, mu = Fn/Ft */
  c->chip_thickness_ref_m = 1e-3;
  c->contact_stiffness_N_per_m = INFINITY;
  c->dt_s = 1e-5 / (5.0 / 60.0);
  c->filter_tau_s = 0;
}

int grind_fail(char* err, size_t errsz, int code, const char* fmt, ...) {
  if (err && errsz) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, errsz, fmt, ap);
    va_end(ap);
  }
  return code;
}

/* A positive finite value, or a message naming it. */
#define REQUIRE_POS(field)                                                              \
  do {                                                                                  \
    if (!(isfinite(c->field) && c->field > 0))                                          \
      return grind_fail(err, errsz, GRIND_EINVAL, #field " = %g: must be a positive finite number", c->field); \
  } while (0)

static double physical_memory_bytes(void) {
  long pages = sysconf(_SC_PHYS_PAGES), size = sysconf(_SC_PAGESIZE);
  return (pages > 0 && size > 0) ? (double)pages * (double)size : 1e9;
}

int grind_model_make(const grind_config* c, grind_model* m, char* err, size_t errsz) {
  if (!c || !m) return grind_fail(err, errsz, GRIND_EINVAL, "grind_model_make: NULL argument");
  REQUIRE_POS(wheel_diameter_m);
  REQUIRE_POS(wheel_width_m);
  REQUIRE_POS(workpiece_length_m);
  REQUIRE_POS(workpiece_width_m);
  REQUIRE_POS(dx_m);
  REQUIRE_POS(dy_m);
  REQUIRE_POS(K_J_per_m3);
  REQUIRE_POS(mu);
  REQUIRE_POS(chip_thickness_ref_m);
  REQUIRE_POS(dt_s);
  if (c->wheel_spin != 1 && c->wheel_spin != -1)
    return grind_fail(err, errsz, GRIND_EINVAL, "wheel_spin = %d: must be +1 or -1", c->wheel_spin);
  if (!(isfinite(c->n) && c->n >= 0 && c->n < 1))
    return grind_fail(err, errsz, GRIND_EINVAL, "n = %g: must be in [0, 1) so that eps = 1 - n > 0", c->n);
  if (!(c->contact_stiffness_N_per_m > 0) || isnan(c->contact_stiffness_N_per_m))
    return grind_fail(err, errsz, GRIND_EINVAL, "contact_stiffness_N_per_m = %g: must be > 0 (inf for rigid)",
                c->contact_stiffness_N_per_m);
  if (!(isfinite(c->filter_tau_s) && c->filter_tau_s >= 0))
    return grind_fail(err, errsz, GRIND_EINVAL, "filter_tau_s = %g: must be >= 0 (0 disables the filter)",
                c->filter_tau_s);
  if (c->wheel_width_m > c->workpiece_width_m * (1 + 1e-12))
    return grind_fail(err, errsz, GRIND_EINVAL,
                "wheel_width_m = %g is wider than workpiece_width_m = %g: the wheel must fit "
                "on the workpiece", c->wheel_width_m, c->workpiece_width_m);
  if (c->dx_m > c->wheel_width_m)
    return grind_fail(err, errsz, GRIND_EINVAL, "dx_m = %g: must not exceed wheel_width_m = %g", c->dx_m,
                c->wheel_width_m);
  if (c->dy_m > c->wheel_diameter_m / 4)
    return grind_fail(err, errsz, GRIND_EINVAL, "dy_m = %g: must be much finer than the wheel (<= D/4 = %g)",
                c->dy_m, c->wheel_diameter_m / 4);

  if (!(isfinite(c->max_grid_bytes) && c->max_grid_bytes >= 0))
    return grind_fail(err, errsz, GRIND_EINVAL, "max_grid_bytes = %g: must be >= 0 (0: half of this machine's RAM)",
                c->max_grid_bytes);
  double nx = round(c->workpiece_width_m / c->dx_m), ny = round(c->workpiece_length_m / c->dy_m);
  if (!(nx >= 1 && ny >= 2) || nx > 1e9 || ny > 2e9)
    return grind_fail(err, errsz, GRIND_EINVAL, "grid of %.0f x %.0f segments (dx_m = %g, dy_m = %g): allowed are "
                "1 to 1e9 columns and 2 to 2e9 rows", nx, ny, c->dx_m, c->dy_m);
  double cap = c->max_grid_bytes > 0 ? c->max_grid_bytes : 0.5 * physical_memory_bytes();
  double bytes = nx * ny * sizeof(float);
  if (bytes > cap) {
    grind_fail(err, errsz, GRIND_ENOMEM,
         "grid of %.0f x %.0f segments (dx_m = %g, dy_m = %g) needs %.3g bytes (%.1f GiB); "
         "allowed: at most max_grid_bytes = %.3g bytes (%.1f GiB)%s", nx, ny, c->dx_m, c->dy_m,
         bytes, bytes / 1073741824.0, cap, cap / 1073741824.0,
         c->max_grid_bytes > 0 ? "" : " (0: half of this machine's RAM)");
    return GRIND_ENOMEM;
  }
  if (fabs(nx * c->dx_m - c->workpiece_width_m) > 1e-9 * c->workpiece_width_m + 1e-12 ||
      fabs(ny * c->dy_m - c->workpiece_length_m) > 1e-9 * c->workpiece_length_m + 1e-12)
    return grind_fail(err, errsz, GRIND_EINVAL,
                "workpiece_width_m = %g, workpiece_length_m = %g: not a whole number of cells "
                "dx_m = %g, dy_m = %g; allowed are cells that divide the workpiece",
                c->workpiece_width_m, c->workpiece_length_m, c->dx_m, c->dy_m);
  /* The wheel covers whole columns: a width that is not a multiple of dx would be rounded
   * to one, changing the force by up to dx/b and breaking mesh independence. */
  double cols = c->wheel_width_m / c->dx_m;
  if (fabs(cols - round(cols)) > 1e-6 * cols)
    return grind_fail(err, errsz, GRIND_EINVAL,
                "dx_m = %g does not divide wheel_width_m = %g into whole columns (%.4g); "
                "allowed are dx_m = wheel_width_m / N for a whole N", c->dx_m,
                c->wheel_width_m, cols);

  memset(m, 0, sizeof *m);
  m->cfg = *c;
  m->nx = (int)nx;
  m->ny = (int)ny;
  m->radius_m = 0.5 * c->wheel_diameter_m;
  m->wheel_cols = (int)round(c->wheel_width_m / c->dx_m);
  if (m->wheel_cols < 1) m->wheel_cols = 1;
  if (m->wheel_cols > m->nx) m->wheel_cols = m->nx;
  double rows = ceil(c->wheel_diameter_m / c->dy_m) + 3;
  if (rows > m->ny + 1) rows = m->ny + 1;
  m->max_rows = (int)rows;
  m->eps = 1.0 - c->n;
  m->ec_scale = c->K_J_per_m3 * pow(c->chip_thickness_ref_m, c->n);
  m->contact_compliance_m_per_N =
      isinf(c->contact_stiffness_N_per_m) ? 0.0 : 1.0 / c->contact_stiffness_N_per_m;
  m->filter_alpha = c->filter_tau_s > 0 ? -expm1(-c->dt_s / c->filter_tau_s) : 1.0;
  return GRIND_OK;
}

grind_state* grind_state_make(const grind_model* m, char* err, size_t errsz) {
  grind_state* s = calloc(1, sizeof *s);
  if (!s) goto err;
  size_t cells = (size_t)m->nx * (size_t)m->ny, rows = (size_t)m->max_rows;
  s->z = malloc(cells * sizeof *s->z);
  s->wheel_z = malloc(rows * sizeof *s->wheel_z);
  s->w_sin = malloc(rows * sizeof *s->w_sin);
  s->w_cos = malloc(rows * sizeof *s->w_cos);
  s->strip_dv = malloc((size_t)m->nx * sizeof *s->strip_dv);
  s->strip_sin = malloc((size_t)m->nx * sizeof *s->strip_sin);
  s->strip_cos = malloc((size_t)m->nx * sizeof *s->strip_cos);
  s->strip_cells = malloc((size_t)m->nx * sizeof *s->strip_cells);
  s->cut_undo = malloc(rows * (size_t)m->wheel_cols * sizeof *s->cut_undo);
  if (!s->z || !s->wheel_z || !s->w_sin || !s->w_cos || !s->strip_dv || !s->strip_sin ||
      !s->strip_cos || !s->strip_cells || !s->cut_undo)
    goto err;
  grind_state_reset(m, s);
  return s;
err:
  if (err && errsz)
    snprintf(err, errsz, "out of memory making a state of %d x %d segments", m->nx, m->ny);
  grind_state_free(s);
  return NULL;
}

void grind_state_free(grind_state* s) {
  if (!s) return;
  free(s->z);
  free(s->wheel_z);
  free(s->w_sin);
  free(s->w_cos);
  free(s->strip_dv);
  free(s->strip_sin);
  free(s->strip_cos);
  free(s->strip_cells);
  free(s->cut_undo);
  free(s);
}

void grind_state_reset(const grind_model* m, grind_state* s) {
  size_t cells = (size_t)m->nx * (size_t)m->ny;
  memset(s->z, 0, cells * sizeof *s->z);
  s->z_datum_m = 0;
  s->z_top_m = 0;
  memset(&s->raw, 0, sizeof s->raw);
  memset(&s->out, 0, sizeof s->out);
  s->trail_valid = 0;
  s->prev_dir = 0;
  s->prev_x_m = s->prev_y_m = s->prev_zeff_m = s->prev_lift_m = s->prev2_lift_m = 0;
  s->step = 0;
  s->cells_swept = 0;
  s->removed_m3 = 0;
  memset(s->warnings, 0, sizeof s->warnings);
}

void grind_state_copy(const grind_model* m, grind_state* d, const grind_state* s) {
  memcpy(d->z, s->z, (size_t)m->nx * (size_t)m->ny * sizeof *s->z);
  d->z_datum_m = s->z_datum_m;
  d->z_top_m = s->z_top_m;
  d->raw = s->raw;
  d->out = s->out;
  d->trail_valid = s->trail_valid;
  d->prev_dir = s->prev_dir;
  d->prev_x_m = s->prev_x_m;
  d->prev_y_m = s->prev_y_m;
  d->prev_zeff_m = s->prev_zeff_m;
  d->prev_lift_m = s->prev_lift_m;
  d->prev2_lift_m = s->prev2_lift_m;
  d->step = s->step;
  d->cells_swept = s->cells_swept;
  d->removed_m3 = s->removed_m3;
  memcpy(d->warnings, s->warnings, sizeof s->warnings);
}

void grind_output_to_array(const grind_output* o, double v[GRIND_OUT_N]) {
  v[GRIND_OUT_FN] = o->fn_N;
  v[GRIND_OUT_FT] = o->ft_N;
  v[GRIND_OUT_FX] = o->fx_N;
  v[GRIND_OUT_FY] = o->fy_N;
  v[GRIND_OUT_FZ] = o->fz_N;
  v[GRIND_OUT_TORQUE] = o->torque_Nm;
  v[GRIND_OUT_MRR] = o->mrr_m3_per_s;
  v[GRIND_OUT_DEFLECTION] = o->contact_deflection_m;
  v[GRIND_OUT_CELLS] = o->engaged_cells;
}

void grind_output_from_array(const double v[GRIND_OUT_N], grind_output* o) {
  o->fn_N = v[GRIND_OUT_FN];
  o->ft_N = v[GRIND_OUT_FT];
  o->fx_N = v[GRIND_OUT_FX];
  o->fy_N = v[GRIND_OUT_FY];
  o->fz_N = v[GRIND_OUT_FZ];
  o->torque_Nm = v[GRIND_OUT_TORQUE];
  o->mrr_m3_per_s = v[GRIND_OUT_MRR];
  o->contact_deflection_m = v[GRIND_OUT_DEFLECTION];
  o->engaged_cells = v[GRIND_OUT_CELLS];
}
