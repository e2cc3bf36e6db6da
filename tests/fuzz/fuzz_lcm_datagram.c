/*
 * fuzz_lcm_datagram.c -- one UDP datagram as it arrives on the daemons' LCM group, down
 * the whole receive path (daemons/common: gd_transport_datagram -> gd_udpm_take /
 * gd_udpm_parse -> the channel, size and fingerprint checks -> the lcm-gen decoder ->
 * the handler), with handlers that do what the daemons' do first: the checks of
 * gd_wire.c (gd_axis_check, gd_force_check; a checked axis state's pose,
 * gd_axis_pose_at) and the status name read as grind-dynamicsd reads it.
 *
 * Then the payload of a well-formed datagram goes to each of the five lcm-gen decoders
 * (the .lcm files of lcmtypes/) whatever its channel, and a message that decodes must encode back to
 * the same bytes (the types are fixed size: the encoding is a bijection on them).
 *
 * Properties checked besides the sanitizers': every datagram is counted exactly once, as
 * delivered, ignored or refused under one reason.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_common.h"
#include "gd_transport.h"
#include "gd_udpm.h"
#include "gd_wire.h"
#include "grindmsg_daemon_status_t.h"
#include "grindmsg_run_control_t.h"
#include "grindmsg_surface_snapshot_t.h"

static volatile double sink;

static void on_axis(void* user, const grindmsg_axis_state_t* m) {
  if (gd_axis_check(m) != 0) return;
  grind_pose p;
  gd_axis_pose_at(m, m->step, &p);
  gd_axis_pose_at(m, m->segment_start, &p);
  sink = p.y_m + p.z_m;
}

static void on_force(void* user, const grindmsg_process_force_t* m) {
  if (gd_force_check(m) == 0) sink = m->out[0];
}

static void on_status(void* user, const grindmsg_daemon_status_t* m) {
  grindmsg_daemon_status_t s = *m;
  s.name[sizeof s.name - 1] = 0;
  s.message[sizeof s.message - 1] = 0;
  sink = (double)strlen((const char*)s.name) + (double)strlen((const char*)s.message);
}

static void on_control(void* user, const grindmsg_run_control_t* c) { sink = (double)c->step; }

/* decode, and a decoded message encodes back to the bytes it came from */
#define ROUND_TRIP(type)                                                              \
  do {                                                                                \
    static grindmsg_##type m;                                                         \
    static unsigned char back[GD_UDPM_MAX_PAYLOAD];                                   \
    int got = grindmsg_##type##_decode(p, 0, (int)n, &m);                             \
    if (got > 0) {                                                                    \
      if (got > (int)n) abort();                                                      \
      int put = grindmsg_##type##_encode(back, 0, (int)sizeof back, &m);              \
      if (put != got || memcmp(back, p, (size_t)got) != 0) {                          \
        fprintf(stderr, #type ": decode/encode round trip differs\n");                \
        abort();                                                                      \
      }                                                                               \
      grindmsg_##type##_decode_cleanup(&m);                                           \
    }                                                                                 \
  } while (0)

int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static gd_counters k;
  memset(&k, 0, sizeof k);
  gd_transport t;
  memset(&t, 0, sizeof t);
  t.k = &k;
  t.h = (gd_handlers){NULL, on_axis, on_force, on_status, on_control};
  gd_transport_datagram(&t, data, size);

  int64_t refused = 0;
  for (int i = 0; i < GD_REFUSED_N; i++) refused += k.udpm_refused[i];
  if (k.udpm_datagrams != 1 || k.udpm_delivered + k.udpm_ignored + refused != 1 ||
      refused != k.rx_bad_decode) {
    fprintf(stderr, "datagram counted %lld times (delivered %lld, ignored %lld, refused "
            "%lld)\n", (long long)k.udpm_datagrams, (long long)k.udpm_delivered,
            (long long)k.udpm_ignored, (long long)refused);
    abort();
  }

  const char* channel;
  const unsigned char* p;
  size_t n;
  if (gd_udpm_parse(data, size, 0, &channel, &p, &n) != GD_UDPM_OK) return 0;
  if (p < data || p + n != data + size || strlen(channel) > GD_UDPM_MAX_CHANNEL) abort();
  ROUND_TRIP(axis_state_t);
  ROUND_TRIP(process_force_t);
  ROUND_TRIP(daemon_status_t);
  ROUND_TRIP(run_control_t);
  ROUND_TRIP(surface_snapshot_t);
  return 0;
}
