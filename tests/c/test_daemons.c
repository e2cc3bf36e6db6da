/*
 * test_daemons.c -- the daemons' shared code (daemons/common/gd_common.c) and the
 * generated LCM decoders under hostile input.
 *
 * conf:   the run configuration file: hexadecimal floats arrive bit-exact, repeated keys
 *         keep their order, a bad line is refused with the file and line in the message.
 * decode: every message type's decoder on random, truncated and corrupted buffers never
 *         crashes and accepts only buffers of exactly the encoded size.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gd_common.h"
#include "grindmsg_axis_state_t.h"
#include "grindmsg_daemon_status_t.h"
#include "grindmsg_process_force_t.h"
#include "grindmsg_run_control_t.h"
#include "grindmsg_surface_snapshot_t.h"

static int failures;
#define CHECK(c)                                                       \
  do {                                                                 \
    if (!(c)) {                                                        \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #c); \
      failures++;                                                      \
    }                                                                  \
  } while (0)

static int write_file(const char* path, const char* text) {
  FILE* f = fopen(path, "w");
  if (!f) return -1;
  fputs(text, f);
  return fclose(f);
}

static void test_conf(void) {
  const char* path = "test_daemons_run.conf";
  /* 0x1.999999999999ap-4 is 0.1 exactly as a double; 1e-5 in decimal, too. */
  write_file(path,
             "# comment\ncfg.dt_s = 0x1.4f8b588e368f1p-17\ncfg.dy_m = 1e-5\n"
             "cfg.contact_stiffness_N_per_m = inf\ncfg.wheel_spin = -1\n"
             "pass = 0x0p+0 -0x1.47ae147ae147bp-7 0x1.5555555555555p-4 0x1.14d5d4d2d3e1cp+7 1\n"
             "pass = 0 -0.02 0.08333 138.4 -1\n");
  gd_conf c;
  char err[600];
  CHECK(gd_conf_read(&c, path, err, sizeof err) == 0);
  grind_model m;
  CHECK(gd_conf_model(&c, &m, err, sizeof err) == 0);
  CHECK(m.cfg.dt_s == 0x1.4f8b588e368f1p-17);
  CHECK(m.cfg.dy_m == 1e-5);
  CHECK(isinf(m.cfg.contact_stiffness_N_per_m) && m.cfg.wheel_spin == -1);
  grind_pass* p;
  int n;
  CHECK(gd_conf_passes(&c, &p, &n, err, sizeof err) == 0 && n == 2);
  if (n == 2) {
    CHECK(p[0].z_m == -0x1.47ae147ae147bp-7 && p[0].direction == 1);
    CHECK(p[1].z_m == -0.02 && p[1].direction == -1);
    free(p);
  }
  gd_conf_free(&c);

  write_file(path, "cfg.dt_s = 1e-5\npass = 0 0 nan 1 1\n");
  CHECK(gd_conf_read(&c, path, err, sizeof err) == 0);
  CHECK(gd_conf_passes(&c, &p, &n, err, sizeof err) < 0);
  CHECK(strstr(err, "test_daemons_run.conf:2") != NULL);
  gd_conf_free(&c);

  write_file(path, "cfg.dx_m = -1\n");
  CHECK(gd_conf_read(&c, path, err, sizeof err) == 0);
  CHECK(gd_conf_model(&c, &m, err, sizeof err) < 0 && strstr(err, "dx") != NULL);
  gd_conf_free(&c);

  write_file(path, "no equals sign here\n");
  CHECK(gd_conf_read(&c, path, err, sizeof err) < 0 && strstr(err, ":1:") != NULL);
  remove(path);
}

/* Decodes buf[0..len) as every type; returns how many accepted it. */
static int decode_all(const unsigned char* buf, int len) {
  int ok = 0;
  grindmsg_axis_state_t a;
  grindmsg_process_force_t f;
  grindmsg_daemon_status_t s;
  grindmsg_run_control_t r;
  grindmsg_surface_snapshot_t z;
  ok += grindmsg_axis_state_t_decode(buf, 0, len, &a) == len;
  ok += grindmsg_process_force_t_decode(buf, 0, len, &f) == len;
  ok += grindmsg_daemon_status_t_decode(buf, 0, len, &s) == len;
  ok += grindmsg_run_control_t_decode(buf, 0, len, &r) == len;
  ok += grindmsg_surface_snapshot_t_decode(buf, 0, len, &z) == len;
  return ok;
}

static void test_decode(void) {
  static unsigned char buf[4096], good[4096];
  srand(12345);
  for (int i = 0; i < 20000; i++) {
    int len = rand() % (int)sizeof buf;
    for (int j = 0; j < len; j++) buf[j] = (unsigned char)rand();
    CHECK(decode_all(buf, len) == 0);
  }
  grindmsg_axis_state_t a;
  memset(&a, 0, sizeof a);
  a.step = 7;
  a.omega_rad_per_s = 138.4;
  int n = grindmsg_axis_state_t_encode(good, 0, sizeof good, &a);
  CHECK(n == grindmsg_axis_state_t_encoded_size(&a) && decode_all(good, n) == 1);
  for (int len = 0; len < n; len++) CHECK(decode_all(good, len) == 0); /* truncated */
  for (int j = 0; j < 8; j++) {        /* a flipped fingerprint byte */
    memcpy(buf, good, (size_t)n);
    buf[j] ^= 0xFF;
    CHECK(decode_all(buf, n) == 0);
  }
  grindmsg_daemon_status_t s;
  memset(&s, 0, sizeof s);
  n = grindmsg_daemon_status_t_encode(good, 0, sizeof good, &s);
  CHECK(n > 0 && n == grindmsg_daemon_status_t_encoded_size(&s));
  for (int len = 0; len < n; len++) CHECK(decode_all(good, len) == 0);
  for (int i = 0; i < 5000; i++) {     /* corrupted payloads past the fingerprint */
    memcpy(buf, good, (size_t)n);
    buf[8 + rand() % (n - 8)] = (unsigned char)rand();
    (void)decode_all(buf, n);          /* may decode (values are checked later): no crash */
  }
}

int main(int argc, char** argv) {
  const char* which = argc > 1 ? argv[1] : "all";
  if (!strcmp(which, "conf") || !strcmp(which, "all")) test_conf();
  if (!strcmp(which, "decode") || !strcmp(which, "all")) test_decode();
  if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
  return failures ? 1 : 0;
}
