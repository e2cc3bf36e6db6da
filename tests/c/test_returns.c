/*
 * test_returns.c -- the return between strokes (grind_return, grind/source.h).
 *
 * steps:     grind_return_steps is ceil(T / dt), 0 for T = 0, a whole ratio (to 1e-9) as it is.
 * segments:  three +Y strokes at 10, 20, 30 um with a return of T between them: each
 *            stroke's segment is its steps then the return's ceil(T / dt) (none after the
 *            last); the stroke's steps are grind_pass_pose's bit for bit; the clock goes on
 *            through the return (t of each step = the step before + dt, to rounding); the
 *            return is a lift at the stroke's end, a traverse at clear_z_m to the next
 *            stroke's first Y (reached exactly enough, 1e-15 m) and a descent there whose
 *            line meets the next stroke's depth at its first step; every setpoint's path
 *            gives its own pose bit for bit and moves at most GRIND_RETURN_MAX_STEP_M a
 *            step; the cursor saved in a return and restored goes back there.
 * zero:      time_s = 0 (or no return) gives the source without one, setpoint for setpoint.
 * refusals:  negative, NaN or infinite times, a clearance that is not above the top face
 *            or below a stroke, a return too short for its travel: GRIND_EINVAL with a
 *            message naming the key, the value and what is allowed.
 * closed forms, through grind_source_run on a rigid machine with thermal growth, spindle
 *            droop and wheel wear: over the return nothing is cut (raw forces and MRR 0, the
 *            z-buffer unchanged byte for byte), thermal growth decays as
 *            delta_end exp(-n dt / tau), the speed deficit as exp(-n dt / (J d)), the wear's
 *            removed volume is carried unchanged; the same with the feed drives on (they
 *            follow the lift, traverse and descent without cutting).
 * runner:    grind_source_run on the programme without returns equals grind_loop_run_pass
 *            stroke by stroke with a rebase before each (what ./grind sim did), bit for bit.
 */
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "grind/source.h"

static int same_pose(const grind_pose* a, const grind_pose* b) {
  return memcmp(a, b, sizeof *a) == 0;
}

static void add_effect(grind_loop_model* lm, const char* name, const double* keys) {
  const grind_effect_desc* d = grind_effect_find(name);
  double si[GRIND_EFFECT_MAX_PARAMS];
  char err[256] = "";
  CHECK(d != NULL);
  if (!d) return;
  CHECK_EQ_INT(grind_effect_params_si(d, keys, si, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_loop_add_effect(lm, d, si, err, sizeof err), GRIND_OK);
  if (err[0]) fprintf(stderr, "%s\n", err);
}

static void test_steps(const grind_model* m) {
  const double dt = m->cfg.dt_s;
  grind_return r = {0, 1e-3};
  CHECK_EQ_INT(grind_return_steps(m, &r), 0);
  CHECK_EQ_INT(grind_return_steps(m, NULL), 0);
  r.time_s = 10 * dt;   /* 10 dt as a product: a whole ratio, to rounding */
  CHECK_EQ_INT(grind_return_steps(m, &r), 10);
  r.time_s = 10.5 * dt;
  CHECK_EQ_INT(grind_return_steps(m, &r), 11);
  r.time_s = 2.0;
  CHECK_EQ_INT(grind_return_steps(m, &r), (int64_t)ceil(2.0 / dt));
  r.time_s = 0.5 * dt;  /* under a step: one step */
  CHECK_EQ_INT(grind_return_steps(m, &r), 1);
}

static void test_segments(const grind_model* m, const grind_pass* passes) {
  const double dt = m->cfg.dt_s;
  const grind_return ret = {0.05, 1e-3};
  const int64_t nr = grind_return_steps(m, &ret), a = nr / 10;
  CHECK_EQ_INT(nr, (int64_t)ceil(0.05 / dt));
  grind_programme_source ps;
  char err[256];
  CHECK_EQ_INT(grind_programme_source_make_returns(&ps, m, passes, 3, &ret, err, sizeof err),
               GRIND_OK);
  grind_source src = grind_programme_source_as_source(&ps);
  int64_t n[3], first = 0;
  for (int i = 0; i < 3; i++) {
    n[i] = grind_pass_steps(m, &passes[i]);
    CHECK_EQ_INT(ps.first[i], first);
    CHECK_EQ_INT(ps.return_first[i], first + n[i]);
    first += n[i] + (i < 2 ? nr : 0);
  }
  CHECK_EQ_INT(ps.first[3], first);
  int64_t bad_stroke = 0, bad_path = 0, bad_seg = 0, bad_clock = 0, too_fast = 0, bad_clear = 0;
  double t_prev = -dt, max_gap = 0;
  int64_t step = 0;
  for (int i = 0; i < 3; i++) {
    const int64_t seg = step, end = ps.first[i + 1];
    for (; step < end; step++) {
      grind_setpoint sp;
      CHECK_EQ_INT(src.next(src.self, step, &sp), 1);
      bad_seg += sp.segment_start != seg || sp.segment_end != end ||
                 sp.datum_z_m != passes[i].z_m;
      max_gap = fmax(max_gap, fabs(sp.t_s - t_prev - dt));
      bad_clock += !(sp.t_s > t_prev);
      t_prev = sp.t_s;
      grind_pose path;
      grind_setpoint_path(&sp, step, &path);
      bad_path += !same_pose(&path, &sp.cmd);
      too_fast += fmax(fabs(sp.dref_y_m), fabs(sp.dref_z_m)) > GRIND_RETURN_MAX_STEP_M;
      const int64_t k = step - seg;
      if (k < n[i]) {   /* the stroke: as without a return */
        grind_pose want;
        grind_pass_pose(m, &passes[i], k, &want);
        bad_stroke += !same_pose(&sp.cmd, &want);
        continue;
      }
      const int64_t j = k - n[i];
      grind_pose last, next;
      grind_pass_pose(m, &passes[i], n[i] - 1, &last);
      grind_pass_pose(m, &passes[i + 1], 0, &next);
      if (j < a) {        /* lift at the stroke's end */
        bad_clear += sp.cmd.y_m != last.y_m || sp.cmd.x_m != passes[i].x_m ||
                     !(sp.cmd.z_m > passes[i].z_m);
        if (j == a - 1) CHECK_NEAR(sp.cmd.z_m, ret.clear_z_m, 1e-15);
      } else if (j < nr - a) {   /* the traverse: at the clearance */
        bad_clear += sp.cmd.z_m != ret.clear_z_m || sp.cmd.x_m != passes[i + 1].x_m;
        if (j == nr - a - 1) CHECK_NEAR(sp.cmd.y_m, next.y_m, 1e-15);
      } else {            /* the descent at the next stroke's start */
        bad_clear += sp.cmd.y_m != next.y_m || !(sp.cmd.z_m > passes[i + 1].z_m) ||
                     !(sp.cmd.z_m < ret.clear_z_m);
        if (j == nr - 1) {   /* its line meets the next stroke's depth at the next step */
          grind_pose at;
          grind_setpoint_path(&sp, step + 1, &at);
          CHECK_NEAR(at.z_m, passes[i + 1].z_m, 1e-15);
        }
      }
      CHECK_NEAR(sp.t_s, ps.return_t0[i] + (double)j * dt, 0);
    }
  }
  CHECK_EQ_INT(bad_stroke, 0);
  CHECK_EQ_INT(bad_path, 0);
  CHECK_EQ_INT(bad_seg, 0);
  CHECK_EQ_INT(bad_clock, 0);
  CHECK_EQ_INT(too_fast, 0);
  CHECK_EQ_INT(bad_clear, 0);
  CHECK(max_gap < 1e-12);
  /* the clock: each stroke starts n dt + nr dt after the one before (to rounding) */
  CHECK_NEAR(ps.t0[1], (double)(n[0] + nr) * dt, 1e-12);
  CHECK_NEAR(ps.t0[2], (double)(n[0] + n[1] + 2 * nr) * dt, 1e-12);
  grind_setpoint sp;
  CHECK_EQ_INT(src.next(src.self, ps.first[3], &sp), 0);

  /* the cursor saved inside the first return, moved on, restored */
  unsigned char buf[16];
  CHECK(src.state_bytes <= sizeof buf);
  CHECK_EQ_INT(src.next(src.self, ps.return_first[0] + 3, &sp), 1);
  src.save(src.self, buf);
  CHECK_EQ_INT(src.next(src.self, ps.return_first[1] + 3, &sp), 1);
  src.restore(src.self, buf);
  CHECK_EQ_INT(ps.cursor, 0);
  CHECK_EQ_INT(src.next(src.self, ps.return_first[0] + 4, &sp), 1);
  CHECK(sp.segment_start == 0 && sp.segment_end == ps.first[1]);
  grind_programme_source_free(&ps);
}

static void test_zero(const grind_model* m, const grind_pass* passes) {
  grind_programme_source a, b, c;
  char err[256];
  const grind_return none = {0, 0};
  CHECK_EQ_INT(grind_programme_source_make(&a, m, passes, 3, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(grind_programme_source_make_returns(&b, m, passes, 3, &none, err, sizeof err),
               GRIND_OK);
  CHECK_EQ_INT(grind_programme_source_make_returns(&c, m, passes, 3, NULL, err, sizeof err),
               GRIND_OK);
  grind_source sa = grind_programme_source_as_source(&a),
               sb = grind_programme_source_as_source(&b),
               sc = grind_programme_source_as_source(&c);
  CHECK_EQ_INT(a.first[3], b.first[3]);
  int64_t differ = 0;
  for (int64_t k = 0; k <= a.first[3]; k++) {
    grind_setpoint x, y, z;
    memset(&x, 0, sizeof x);
    memset(&y, 0, sizeof y);
    memset(&z, 0, sizeof z);
    int ra = sa.next(sa.self, k, &x), rb = sb.next(sb.self, k, &y), rc = sc.next(sc.self, k, &z);
    differ += ra != rb || ra != rc || memcmp(&x, &y, sizeof x) != 0 ||
              memcmp(&x, &z, sizeof x) != 0;
  }
  CHECK_EQ_INT(differ, 0);
  grind_programme_source_free(&a);
  grind_programme_source_free(&b);
  grind_programme_source_free(&c);
}

static void refused(const grind_model* m, const grind_pass* passes, double T, double zc,
                    const char* want1, const char* want2) {
  grind_programme_source ps;
  char err[512] = "";
  const grind_return r = {T, zc};
  int rc = grind_programme_source_make_returns(&ps, m, passes, 3, &r, err, sizeof err);
  CHECK_EQ_INT(rc, GRIND_EINVAL);
  if (!strstr(err, want1) || !strstr(err, want2)) {
    fprintf(stderr, "    message: %s\n    wanted: '%s' and '%s'\n", err, want1, want2);
    CHECK(0);
  }
  CHECK(ps.passes == NULL);
}

static void test_refusals(const grind_model* m, const grind_pass* passes) {
  refused(m, passes, -1.0, 1e-3, "return.time_s = -1", "allowed: a finite number >= 0");
  refused(m, passes, NAN, 1e-3, "return.time_s = nan", ">= 0");
  refused(m, passes, INFINITY, 1e-3, "return.time_s = inf", ">= 0");
  refused(m, passes, 1.0, 0.0, "return.clear_z_m = 0", "allowed: a finite number > 0");
  refused(m, passes, 1.0, NAN, "return.clear_z_m = nan", "> 0");
  grind_pass high[3];
  memcpy(high, passes, sizeof high);
  high[1].z_m = 2e-3;   /* a stroke 2 mm above the top face: the clearance is below it */
  refused(m, high, 1.0, 1e-3, "return.clear_z_m = 0.001", "above every stroke's depth (stroke 1");
  /* 30 mm + overruns back in 2 steps: far over 1 cm a step */
  refused(m, passes, 2 * m->cfg.dt_s, 1e-3, "would move", "allowed: at most 10 mm a step");
  grind_programme_source ps;
  char err[256];
  const grind_return ok = {0.05, 1e-3};
  CHECK_EQ_INT(grind_programme_source_make_returns(&ps, m, passes, 3, &ok, err, sizeof err),
               GRIND_OK);
  grind_programme_source_free(&ps);
}

/* Runs steps [k0, k1) of src, records into rec (k1 - k0 rows). */
static void run(const grind_loop_model* lm, grind_loop_data* ld, grind_state* s,
                const grind_source* src, int64_t k0, int64_t k1, double* rec) {
  CHECK_EQ_INT(grind_source_run(lm, ld, s, src, k0, k1, rec), k1 - k0);
}

static void test_closed_forms(const grind_model* m, grind_state* s, const grind_pass* passes,
                              int servo) {
  const double g_um_per_kW = 1.0, tau = 0.05, d_rpm_per_Nm = 3.0, J = 0.5, G = 5.0;
  grind_loop_model lm;
  char err[256];
  CHECK_EQ_INT(grind_loop_model_init(&lm, m, NULL, err, sizeof err), GRIND_OK);
  if (servo) {
    const double sv[4] = {30.0, 60.0, 1.0, 20.0};   /* the defaults */
    add_effect(&lm, "servo", sv);
  }
  const double th[2] = {g_um_per_kW, tau}, dr[2] = {d_rpm_per_Nm, J}, we[1] = {G};
  add_effect(&lm, "droop", dr);
  add_effect(&lm, "wear", we);
  add_effect(&lm, "thermal", th);
  grind_loop_data ld;
  grind_loop_reset(&lm, &ld);
  grind_state_reset(m, s);
  const grind_return ret = {0.1, 1e-3};
  grind_programme_source ps;
  CHECK_EQ_INT(grind_programme_source_make_returns(&ps, m, passes, 3, &ret, err, sizeof err),
               GRIND_OK);
  grind_source src = grind_programme_source_as_source(&ps);
  const int64_t nr = ps.return_steps;
  const double T = (double)nr * m->cfg.dt_s;
  const double tau_droop = J * d_rpm_per_Nm * 2 * M_PI / 60;
  double* rec = malloc((size_t)nr * GRIND_REC_NCOLS * sizeof *rec);
  const size_t zbytes = (size_t)m->nx * (size_t)m->ny * sizeof(float);
  float* z0 = malloc(zbytes);
  if (!rec || !z0) {
    CHECK(0);
    return;
  }
  for (int i = 0; i < 2; i++) {
    run(&lm, &ld, s, &src, ps.first[i], ps.return_first[i], NULL);   /* the stroke */
    const double delta = grind_loop_effect_state(&lm, &ld, "thermal")[0];
    const double deficit = grind_loop_effect_state(&lm, &ld, "droop")[0];
    const double worn = grind_loop_effect_state(&lm, &ld, "wear")[0];
    const double removed = s->removed_m3;
    CHECK(delta > 1e-8 && deficit > 1e-3 && worn > 0);   /* the stroke cut: states moved */
    memcpy(z0, s->z, zbytes);
    run(&lm, &ld, s, &src, ps.return_first[i], ps.first[i + 1], rec);   /* the return */
    int64_t cut = 0;
    for (int64_t k = 0; k < nr; k++) {
      const double* r = rec + (size_t)k * GRIND_REC_NCOLS;
      cut += r[GRIND_REC_FN_RAW] != 0 || r[GRIND_REC_FT_RAW] != 0 || r[GRIND_REC_MRR] != 0 ||
             r[GRIND_REC_CELLS] != 0;
    }
    CHECK_EQ_INT(cut, 0);
    CHECK(memcmp(z0, s->z, zbytes) == 0);
    CHECK(s->removed_m3 == removed);
    CHECK_CLOSE(grind_loop_effect_state(&lm, &ld, "thermal")[0], delta * exp(-T / tau), 1e-9);
    CHECK_CLOSE(grind_loop_effect_state(&lm, &ld, "droop")[0], deficit * exp(-T / tau_droop),
                1e-9);
    CHECK(grind_loop_effect_state(&lm, &ld, "wear")[0] == worn);
  }
  CHECK(grind_loop_effect_state(&lm, &ld, "runout") == NULL);
  free(rec);
  free(z0);
  grind_programme_source_free(&ps);
}

static void test_runner(const grind_model* m, grind_state* s, const grind_pass* passes) {
  grind_loop_model lm;
  char err[256];
  CHECK_EQ_INT(grind_loop_model_init(&lm, m, NULL, err, sizeof err), GRIND_OK);
  const double th[2] = {1.0, 0.05};
  add_effect(&lm, "thermal", th);
  grind_programme_source ps;
  CHECK_EQ_INT(grind_programme_source_make(&ps, m, passes, 3, err, sizeof err), GRIND_OK);
  grind_source src = grind_programme_source_as_source(&ps);
  const int64_t total = ps.first[3];
  double* a = malloc((size_t)total * GRIND_REC_NCOLS * sizeof *a);
  double* b = malloc((size_t)total * GRIND_REC_NCOLS * sizeof *b);
  if (!a || !b) {
    CHECK(0);
    return;
  }
  grind_loop_data ld;
  grind_loop_reset(&lm, &ld);
  grind_state_reset(m, s);
  run(&lm, &ld, s, &src, 0, 1000, a);   /* in two calls, as sim.py chunks */
  run(&lm, &ld, s, &src, 1000, total, a + (size_t)1000 * GRIND_REC_NCOLS);
  CHECK_EQ_INT(grind_source_run(&lm, &ld, s, &src, total, total + 5, NULL), 0);   /* ended */
  grind_loop_reset(&lm, &ld);
  grind_state_reset(m, s);
  double t = 0;
  for (int i = 0; i < 3; i++) {
    const int64_t n = grind_pass_steps(m, &passes[i]);
    grind_zbuffer_rebase(m, s, passes[i].z_m);
    CHECK_EQ_INT(grind_loop_run_pass(&lm, &ld, s, &passes[i], 0, n, t,
                                     b + (size_t)ps.first[i] * GRIND_REC_NCOLS), n);
    t += (double)n * m->cfg.dt_s;
  }
  CHECK(memcmp(a, b, (size_t)total * GRIND_REC_NCOLS * sizeof *a) == 0);
  free(a);
  free(b);
  grind_programme_source_free(&ps);
}

int main(void) {
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  grind_model m;
  grind_state* s;
  if (fixture_make(&c, &m, &s)) return 1;
  grind_pass base = fixture_pass(&kc);
  grind_pass passes[3] = {base, base, base};
  passes[1].z_m = 2 * base.z_m;
  passes[2].z_m = 3 * base.z_m;
  test_steps(&m);
  test_segments(&m, passes);
  test_zero(&m, passes);
  test_refusals(&m, passes);
  test_closed_forms(&m, s, passes, 0);
  test_closed_forms(&m, s, passes, 1);
  test_runner(&m, s, passes);
  grind_state_free(s);
  return check_status();
}
