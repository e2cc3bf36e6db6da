/*
 * test_daemons.c -- the generated LCM decoders under hostile input (the run
 * configuration the daemons read is the library's: tests/c/test_runconf.c).
 *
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
  if (!strcmp(which, "decode") || !strcmp(which, "all")) test_decode();
  if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
  return failures ? 1 : 0;
}
