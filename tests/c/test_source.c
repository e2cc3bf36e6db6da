/*
 * test_source.c -- setpoint sources (grind/source.h).
 *
 * programme: three strokes (both directions, two depths); at every step the source's
 *            commanded pose is grind_pass_pose's, bit for bit, its time the offline
 *            simulator's (stroke start times accumulated stroke by stroke, then + k dt),
 *            its segment the stroke; the path of any step's setpoint reproduces every
 *            pose of the stroke bit for bit (what the real-time process daemon relies on);
 *            the end is 0; a saved cursor restored goes back.
 * table:     the poses as given, one segment, the path the line to the next pose.
 */
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "grind/source.h"

static int same_pose(const grind_pose* a, const grind_pose* b) {
  return memcmp(a, b, sizeof *a) == 0;
}

int main(void) {
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  grind_model m;
  char err[256];
  if (grind_model_make(&c, &m, err, sizeof err) < 0) return 1;
  grind_pass base = fixture_pass(&kc);
  grind_pass passes[3] = {base, base, base};
  passes[1].direction = -passes[0].direction;
  passes[1].z_m = base.z_m - 0.01e-3;
  passes[2].z_m = passes[1].z_m;
  grind_programme_source ps;
  CHECK_EQ_INT(grind_programme_source_make(&ps, &m, passes, 3, err, sizeof err), GRIND_OK);
  grind_source src = grind_programme_source_as_source(&ps);

  int64_t step = 0, bad_pose = 0, bad_path = 0;
  double t0 = 0.0;
  for (int i = 0; i < 3; i++) {
    int64_t n = grind_pass_steps(&m, &passes[i]);
    grind_setpoint mid;
    for (int64_t k = 0; k < n; k++, step++) {
      grind_setpoint sp;
      CHECK_EQ_INT(src.next(src.self, step, &sp), 1);
      grind_pose want, path;
      grind_pass_pose(&m, &passes[i], k, &want);
      bad_pose += !same_pose(&sp.cmd, &want) || sp.t_s != t0 + (double)k * c.dt_s ||
                  sp.segment_start != step - k || sp.segment_end != step - k + n ||
                  sp.datum_z_m != passes[i].z_m;
      grind_setpoint_path(&sp, step, &path);
      bad_path += !same_pose(&path, &want);
      if (k == n / 2) mid = sp;
    }
    for (int64_t k = 0; k < n; k++) { /* one mid-stroke setpoint's path gives them all */
      grind_pose want, path;
      grind_pass_pose(&m, &passes[i], k, &want);
      grind_setpoint_path(&mid, step - n + k, &path);
      bad_path += !same_pose(&path, &want);
    }
    t0 += (double)n * c.dt_s;
  }
  CHECK_EQ_INT(bad_pose, 0);
  CHECK_EQ_INT(bad_path, 0);
  grind_setpoint sp;
  CHECK_EQ_INT(src.next(src.self, step, &sp), 0);          /* the programme has ended */
  CHECK_EQ_INT(src.next(src.self, -1, &sp), GRIND_ERANGE);

  /* save at stroke 0, move on to stroke 2, restore: stroke 0 again */
  unsigned char buf[16];
  CHECK(src.state_bytes <= sizeof buf);
  CHECK_EQ_INT(src.next(src.self, 3, &sp), 1);
  src.save(src.self, buf);
  CHECK_EQ_INT(src.next(src.self, ps.first[2] + 7, &sp), 1);
  CHECK(sp.segment_start == ps.first[2]);
  src.restore(src.self, buf);
  CHECK_EQ_INT(ps.cursor, 0);
  CHECK_EQ_INT(src.next(src.self, 4, &sp), 1);
  CHECK(sp.segment_start == 0);
  grind_programme_source_free(&ps);

  /* a table */
  grind_pose poses[3] = {{0.001, 0.010, -1e-5, 100}, {0.001, 0.0102, -1.5e-5, 100},
                         {0.001, 0.0105, -1.5e-5, 100}};
  grind_table_source ts = {&m, poses, 3, -1e-5};
  grind_source tab = grind_table_source_as_source(&ts);
  CHECK_EQ_INT(tab.next(tab.self, 1, &sp), 1);
  CHECK(same_pose(&sp.cmd, &poses[1]) && sp.segment_start == 0 && sp.segment_end == 3);
  CHECK(sp.datum_z_m == -1e-5 && sp.t_s == 1.0 * c.dt_s);
  grind_pose p2;
  grind_setpoint_path(&sp, 2, &p2);
  CHECK_NEAR(p2.y_m, poses[2].y_m, 1e-18);
  CHECK_NEAR(p2.z_m, poses[2].z_m, 1e-18);
  CHECK_EQ_INT(tab.next(tab.self, 3, &sp), 0);

  /* A stroke too slow to count its steps (tests/fuzz, runconf: a table speed of 1e-300
   * m/s made grind_pass_steps convert ~1e300 to int64, undefined behaviour): the count is
   * clamped to GRIND_PASS_MAX_STEPS (grind.h) and the programme refuses it, naming the
   * stroke.  travel / (v dt) for the 0.26 m workpiece is far above 1e12 at each speed. */
  grind_pass slow[2] = {base, base};
  const double speeds[3] = {1e-300, 1e-12, 4.9e-300};
  for (int i = 0; i < 3; i++) {
    slow[1].table_speed_m_per_s = speeds[i];
    CHECK(grind_pass_steps(&m, &slow[1]) == (int64_t)1e12);
    err[0] = 0;
    CHECK_EQ_INT(grind_programme_source_make(&ps, &m, slow, 2, err, sizeof err), GRIND_EINVAL);
    CHECK(strstr(err, "stroke 1") != NULL && strstr(err, "steps") != NULL);
  }
  /* the fastest refused is just above the limit: 1e12 steps of dt */
  slow[1].table_speed_m_per_s = c.workpiece_length_m / (2e12 * c.dt_s);
  CHECK_EQ_INT(grind_programme_source_make(&ps, &m, slow, 2, err, sizeof err), GRIND_EINVAL);
  slow[1].table_speed_m_per_s = base.table_speed_m_per_s;
  CHECK_EQ_INT(grind_programme_source_make(&ps, &m, slow, 2, err, sizeof err), GRIND_OK);
  grind_programme_source_free(&ps);
  return check_status();
}
