/*
 * test_daemons.c -- the daemons' shared code (daemons/common/gd_common.c) and the
 * generated LCM decoders under hostile input.
 *
 * conf:   the run configuration's machine as the dynamics daemon sets it up (structure,
 *         loop, effects in order, bit-exact), bad effects refused with the file and line
 *         (the parser itself: tests/c/test_runconf.c).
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

/* The part of the run configuration the daemons still read themselves (the library's
 * parser has its own tests, test_runconf.c): the structure, loop and effects of
 * gd_conf_machine, and gd_conf_effects' refusals. */
static void test_conf(void) {
  const char* text =
      "cfg.dt_s = 0x1.4f8b588e368f1p-17\n"
      "machine.kind = modal\n"
      "machine.diverge_limit_m = 0x1.0624dd2f1a9fcp-9\n"
      "machine.D = 0 0 0 0x1.1e54c672874dbp-25\n"
      "mode = 0 0 500 0.05 50 0 1 0 0 0 0\n"
      "effect = servo 0x1p+4 200 1 0x1p-2\n"
      "effect = unbalance 8e-5 30 0\n"
      "effect = runout 1e-6 0x1.921fb54442d18p+0\n";
  grind_runconf c;
  char err[600];
  grind_model m;
  static gd_machine mach;
  static grind_loop L;
  static grind_state s; /* borrowed by the loop, never stepped here */
  CHECK(grind_runconf_parse(&c, text, strlen(text), "d.conf", err, sizeof err) == 0);
  CHECK(grind_runconf_model(&c, &m, err, sizeof err) == 0);
  CHECK(gd_conf_machine(&c, &m, &mach, &L, &s, err, sizeof err) == 0);
  CHECK(mach.dyn != NULL && L.dyn == mach.dyn && L.neffects == 3);
  CHECK(L.diverge_limit_m == 0x1.0624dd2f1a9fcp-9 && mach.diverge_limit_m == L.diverge_limit_m);
  CHECK(mach.servo[0].kv_per_s == 16 && mach.servo[0].max_velocity_m_per_s == 0.25);
  CHECK(mach.unbalance[1].eccentricity_m == 8e-5);
  CHECK(mach.runout[2].phase_rad == 0x1.921fb54442d18p+0);
  /* a loop already full: the effect is refused, naming its line */
  while (L.neffects < GRIND_LOOP_MAX_EFFECTS) {
    grind_effect e = grind_effect_runout(&mach.runout[2]);
    CHECK(grind_loop_add_effect(&L, &e) == 0);
  }
  CHECK(gd_conf_effects(&c, &mach, &L, err, sizeof err) == GRIND_ERANGE);
  CHECK(strstr(err, "d.conf:6:") != NULL && strstr(err, "full") != NULL);
  grind_dyn_free(mach.dyn);
  grind_runconf_free(&c);

  const char* bad = "machine.kind = none\neffect = unbalance 1 2\n";
  CHECK(grind_runconf_parse(&c, bad, strlen(bad), "d.conf", err, sizeof err) == 0);
  CHECK(gd_conf_machine(&c, &m, &mach, &L, &s, err, sizeof err) == GRIND_EINVAL);
  CHECK(strstr(err, "d.conf:2:") != NULL && mach.dyn == NULL);
  grind_runconf_free(&c);

  /* the structure's refusals come from the library, with the key; nothing is left made */
  const char* badm = "machine.kind = modal\nmachine.D = 0 0 0 0\nmode = 0 0 500 0.05\n"
                     "effect = runout 1e-6 0\n";
  CHECK(grind_runconf_parse(&c, badm, strlen(badm), "d.conf", err, sizeof err) == 0);
  CHECK(gd_conf_machine(&c, &m, &mach, &L, &s, err, sizeof err) == GRIND_EINVAL);
  CHECK(strstr(err, "d.conf:3:") != NULL && strstr(err, "mode") != NULL && mach.dyn == NULL);
  grind_runconf_free(&c);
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
