/*
 * test_programme.c -- programme.c: pass kinematics and the recorder.
 *
 * A pass's poses come from the step index (y = y_start + dir Vw dt k), the stroke covers
 * the workpiece plus an overrun at both ends, and grind_pass_run records exactly what
 * stepping the same poses by hand gives, in chunks or at once.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "fixture.h"

static void test_kinematics(void) {
  const cut_case k = {0.02, 10, 1322};
  grind_config c;
  fixture_config(&c, &k);
  grind_model m;
  grind_state* s;
  if (fixture_make(&c, &m, &s)) { CHECK(0); return; }
  const double R = 0.5 * c.wheel_diameter_m, a = k.infeed_mm * 1e-3, L = c.workpiece_length_m;
  const double half = sqrt(a * (2 * R - a)); /* the wheel's half-chord at depth a */
  for (int dir = -1; dir <= 1; dir += 2) {
    grind_pass pass = fixture_pass(&k);
    pass.direction = dir;
    const int64_t n = grind_pass_steps(&m, &pass);
    grind_pose first, last, mid;
    grind_pass_pose(&m, &pass, 0, &first);
    grind_pass_pose(&m, &pass, n - 1, &last);
    grind_pass_pose(&m, &pass, n / 2, &mid);
    const double vdt = pass.table_speed_m_per_s * c.dt_s;
    /* clear of the workpiece at both ends, by at least the half-chord */
    if (dir > 0) {
      CHECK(first.y_m <= -half && last.y_m >= L + half);
    } else {
      CHECK(first.y_m >= L + half && last.y_m <= -half);
    }
    CHECK_CLOSE(mid.y_m, first.y_m + dir * vdt * (double)(n / 2), 1e-12);
    CHECK_CLOSE(first.y_m, grind_pass_y_start(&m, &pass), 1e-15);
    CHECK(mid.z_m == pass.z_m && mid.x_m == pass.x_m &&
          mid.omega_rad_per_s == pass.omega_rad_per_s);
    /* not much longer than needed either: L + 2 (half-chord at the depth plus the 5 um
     * spare of programme.c, plus a few rows) */
    const double spare = sqrt((a + 5e-6) * (2 * R - a - 5e-6));
    CHECK((double)n * vdt <= L + 2 * spare + 10 * c.dy_m);
  }
  grind_pass bad = fixture_pass(&k);
  bad.table_speed_m_per_s = 0;
  CHECK_EQ_INT(grind_pass_steps(&m, &bad), 0);
  grind_state_free(s);
}

static void test_recorder(void) {
  const cut_case k = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &k);
  c.filter_tau_s = 3 * c.dt_s;
  grind_model m;
  grind_state *by_hand, *rec_state;
  if (fixture_make(&c, &m, &by_hand) || fixture_make(&c, &m, &rec_state)) { CHECK(0); return; }
  grind_pass pass = fixture_pass(&k);
  const int64_t n = grind_pass_steps(&m, &pass);
  double* rec = calloc((size_t)n * GRIND_REC_NCOLS, sizeof *rec);
  if (!rec) { CHECK(0); return; }
  const double t0 = 2.5;
  /* in two chunks */
  CHECK_EQ_INT(grind_pass_run(&m, rec_state, &pass, 0, n / 3, t0, rec), n / 3);
  CHECK_EQ_INT(grind_pass_run(&m, rec_state, &pass, n / 3, n, t0,
                              rec + (size_t)(n / 3) * GRIND_REC_NCOLS), n - n / 3);
  int differ = 0;
  for (int64_t j = 0; j < n; j++) {
    grind_pose p;
    grind_pass_pose(&m, &pass, j, &p);
    grind_step(&m, by_hand, &p);
    const double* r = rec + (size_t)j * GRIND_REC_NCOLS;
    const grind_output* o = &by_hand->out;
    if (r[GRIND_REC_T] != t0 + (double)j * c.dt_s || r[GRIND_REC_Y] != p.y_m ||
        r[GRIND_REC_Z] != p.z_m || r[GRIND_REC_FN] != o->fn_N || r[GRIND_REC_FT] != o->ft_N ||
        r[GRIND_REC_FX] != o->fx_N || r[GRIND_REC_FY] != o->fy_N ||
        r[GRIND_REC_FZ] != o->fz_N || r[GRIND_REC_TORQUE] != o->torque_Nm ||
        r[GRIND_REC_MRR] != o->mrr_m3_per_s || r[GRIND_REC_CELLS] != o->engaged_cells ||
        r[GRIND_REC_DEFLECTION] != o->contact_deflection_m ||
        r[GRIND_REC_FN_RAW] != by_hand->raw.fn_N || r[GRIND_REC_FT_RAW] != by_hand->raw.ft_N)
      differ++;
  }
  CHECK_EQ_INT(differ, 0);
  /* the torque is Ft R (the spindle load), in the middle of the pass */
  const double* r = rec + (size_t)(n / 2) * GRIND_REC_NCOLS;
  CHECK_CLOSE(r[GRIND_REC_TORQUE], r[GRIND_REC_FT] * 0.5 * c.wheel_diameter_m, 1e-12);
  CHECK(r[GRIND_REC_FN] > 0);
  free(rec);
  grind_state_free(by_hand);
  grind_state_free(rec_state);
}

int main(void) {
  test_kinematics();
  test_recorder();
  return check_status();
}
