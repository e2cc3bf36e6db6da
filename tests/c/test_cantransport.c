/*
 * test_cantransport.c -- the per-step messages as CAN frames (daemons/common/gd_canmsg.h;
 * the layout docs/cantransport.md states).
 *
 * The expected values come from the layout as documented, not from the codec: the table
 * below restates every field's resolution 2^-e and range, and the expected decoded value
 * of x is rint(x / r) * r (round to nearest, ties to even), computed here.
 *
 * roundtrip:  random axis states, forces and run controls over their fields' whole ranges
 *             (and at realistic magnitudes) encode into the stated frames (ids, DLC 8, the
 *             step's low byte first in each) and decode to the quantised values, within
 *             half a resolution of the originals; the fields not carried come back as the
 *             layout says.
 * edges:      the largest and smallest values of each field pass, one resolution beyond
 *             (or a value that rounds beyond, a NaN, an infinity) refuses the message,
 *             naming the field; steps, sequence, segment, flags and status likewise.
 * sets:       the receiver hands on only whole sets: wrong DLCs, unknown and foreign ids,
 *             a member missing, repeated, or from another set, a new set before the last
 *             ended, reserved bits set: each refused (or ignored) and counted as stated,
 *             and a set in progress survives what is not one of its members.
 * fuzz:       random frames in the transport's block never crash the receiver, are all
 *             accounted for, and whatever decodes is finite (fixed point cannot make a
 *             NaN); all-0xFF and NaN-like payloads decode to values gd_wire's checks refuse.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "check.h"
#include "gd_canmsg.h"
#include "gd_common.h"
#include "gd_wire.h"

/* ---- the layout, as docs/cantransport.md states it ---------------------------------- */

typedef struct spec {
  const char* name;
  double res;        /* resolution */
  double lo, hi;     /* representable: [lo, hi) */
} spec;

#define P2(e) ldexp(1.0, (e))

static uint64_t rng = 0x9E3779B97F4A7C15ull;
static uint64_t next_u64(void) {
  rng ^= rng << 13;
  rng ^= rng >> 7;
  rng ^= rng << 17;
  return rng;
}
static double uniform(double lo, double hi) {
  return lo + (hi - lo) * ((double)(next_u64() >> 11) * 0x1p-53);
}

/* A value to test in [lo, hi): the whole range, or (every other draw) a realistic
 * magnitude a decade or more inside it. */
static double draw(const spec* s) {
  if (next_u64() & 1) return uniform(s->lo, s->hi - s->res);
  double scale = P2(-(int)(next_u64() % 12));
  return uniform(s->lo * scale, (s->hi - s->res) * scale);
}

static double quantised(const spec* s, double x) { return rint(x / s->res) * s->res; }

static void check_field(const spec* s, double x, double got) {
  double want = quantised(s, x);
  if (!(got == want && fabs(got - x) <= 0.5 * s->res)) {
    fprintf(stderr, "    %s: sent %.17g, expected %.17g (resolution %.3g), got %.17g\n",
            s->name, x, want, s->res, got);
    CHECK(got == want && fabs(got - x) <= 0.5 * s->res);
  }
}

enum { AX_X, AX_Y, AX_Z, AX_DATUM, AX_OMEGA, AX_C, AX_E, AX_ANGLE, AX_DY, AX_DZ, AX_N };
static const spec axis_spec[AX_N] = {
    {"x_m", P2(-30), -2, 2},          {"y_m", P2(-30), -2, 2},
    {"z_m", P2(-30), -2, 2},          {"datum_z_m", P2(-30), -2, 2},
    {"omega_rad_per_s", P2(-19), 0, 8192},
    {"extra_compliance_m_per_N", P2(-50), 0, P2(-18)},
    {"energy_scale", P2(-20), 0, 16}, {"wheel_angle_rad", P2(-12), -8, 8},
    {"dref_y_m", P2(-40), -P2(-9), P2(-9)}, {"dref_z_m", P2(-40), -P2(-9), P2(-9)},
};
static double* axis_member(grindmsg_axis_state_t* a, int i) {
  double* m[AX_N] = {&a->x_m, &a->y_m, &a->z_m, &a->datum_z_m, &a->omega_rad_per_s,
                     &a->extra_compliance_m_per_N, &a->energy_scale, &a->wheel_angle_rad,
                     &a->dref_y_m, &a->dref_z_m};
  return m[i];
}

/* The force's fields: index into out[] (0..8) or raw[] (9 + i). */
typedef struct fspec {
  spec s;
  int raw, index;
} fspec;
#define FORCE(r, i, name, res, lim) {{name, res, -(lim), lim}, r, i}
static const fspec force_spec[] = {
    FORCE(0, GRIND_OUT_FN, "out fn", P2(-10), 8192), FORCE(0, GRIND_OUT_FT, "out ft", P2(-10), 8192),
    FORCE(0, GRIND_OUT_FX, "out fx", P2(-10), 8192), FORCE(0, GRIND_OUT_FY, "out fy", P2(-10), 8192),
    FORCE(0, GRIND_OUT_FZ, "out fz", P2(-10), 8192),
    FORCE(0, GRIND_OUT_TORQUE, "out torque", P2(-12), 2048),
    FORCE(0, GRIND_OUT_MRR, "out mrr", P2(-40), P2(-17)),
    FORCE(0, GRIND_OUT_DEFLECTION, "out deflection", P2(-34), P2(-11)),
    {{"out cells", 1, 0, 16777216}, 0, GRIND_OUT_CELLS},
    FORCE(1, GRIND_OUT_FN, "raw fn", P2(-10), 8192), FORCE(1, GRIND_OUT_FT, "raw ft", P2(-10), 8192),
    FORCE(1, GRIND_OUT_FY, "raw fy", P2(-10), 8192), FORCE(1, GRIND_OUT_FZ, "raw fz", P2(-10), 8192),
    FORCE(1, GRIND_OUT_TORQUE, "raw torque", P2(-12), 2048),
    FORCE(1, GRIND_OUT_MRR, "raw mrr", P2(-40), P2(-17)),
};
#define NFORCE ((int)(sizeof force_spec / sizeof force_spec[0]))
static double* force_member(grindmsg_process_force_t* f, int i) {
  return force_spec[i].raw ? &f->raw[force_spec[i].index] : &f->out[force_spec[i].index];
}

/* ---- helpers ------------------------------------------------------------------------- */

static gd_canmsg_rx rx;
static gd_canmsg_out out;

static void rx_all(void) {
  int want[GD_CANMSG_KINDS] = {1, 1, 1};
  gd_canmsg_rx_init(&rx, want);
}

/* Feeds n frames; the kind completed by the last one (-1 none). */
static int feed(const gd_can_frame* f, int n) {
  int kind = -1;
  for (int i = 0; i < n; i++) kind = gd_canmsg_rx_feed(&rx, &f[i], &out);
  return kind;
}

static void check_frames(const gd_can_frame* f, int n, uint32_t first, int64_t step) {
  for (int i = 0; i < n; i++) {
    CHECK_EQ_INT(f[i].id, first + (uint32_t)i);
    CHECK_EQ_INT(f[i].ext, 0);
    CHECK_EQ_INT(f[i].dlc, 8);
    CHECK_EQ_INT(f[i].data[0], (uint8_t)(step & 0xFF));
  }
}

static grindmsg_axis_state_t random_axis(void) {
  grindmsg_axis_state_t a;
  memset(&a, 0, sizeof a);
  a.step = (int64_t)(next_u64() % 2147483647u);
  a.seq = (int64_t)(next_u64() % 100000000u);
  a.flags = (int32_t)(next_u64() % 4);
  a.segment_start = a.step - (int64_t)(next_u64() % 16777216u);
  if (a.segment_start < 0) a.segment_start = 0;
  a.segment_end = (next_u64() & 3) ? a.step + 1 + (int64_t)(next_u64() % 16777215u) : -1;
  for (int i = 0; i < AX_N; i++) *axis_member(&a, i) = draw(&axis_spec[i]);
  a.cmd_y_m = a.y_m + 1e-6;   /* not carried: must not matter */
  a.ref_step = a.step - 5;
  a.utime = 123;
  return a;
}

/* ---- roundtrip ----------------------------------------------------------------------- */

static void test_roundtrip(void) {
  gd_can_frame f[GD_CANMSG_MAX_FRAMES];
  CHECK_EQ_INT(gd_canmsg_frames(GD_CANMSG_AXIS), 7);
  CHECK_EQ_INT(gd_canmsg_frames(GD_CANMSG_FORCE), 7);
  CHECK_EQ_INT(gd_canmsg_frames(GD_CANMSG_CONTROL), 3);
  rx_all();
  int64_t prev_sent = -1, prev_got = -1;
  for (int it = 0; it < 20000; it++) {
    grindmsg_axis_state_t a = random_axis();
    if (prev_sent >= 0) a.seq = prev_sent + 1 + (int64_t)(next_u64() % 30000); /* gaps < 2^15 */
    const char* field = NULL;
    CHECK_EQ_INT(gd_canmsg_encode_axis(&a, f, &field), 0);
    check_frames(f, 7, 0x110, a.step);
    CHECK_EQ_INT(feed(f, 7), GD_CANMSG_AXIS);
    const grindmsg_axis_state_t* b = &out.axis;
    CHECK_EQ_INT(b->step, a.step);
    /* the sequence modulo 2^16, unwrapped: the first as is, then the same differences */
    if (prev_sent < 0) CHECK_EQ_INT(b->seq, a.seq % 65536);
    else CHECK_EQ_INT(b->seq - prev_got, a.seq - prev_sent);
    prev_sent = a.seq;
    prev_got = b->seq;
    CHECK_EQ_INT(b->flags, a.flags);
    CHECK_EQ_INT(b->segment_start, a.segment_start);
    CHECK_EQ_INT(b->segment_end, a.segment_end);
    for (int i = 0; i < AX_N; i++)
      check_field(&axis_spec[i], *axis_member(&a, i), *axis_member((grindmsg_axis_state_t*)b, i));
    /* not carried: the path anchored at the step's own pose */
    CHECK(b->cmd_y_m == b->y_m && b->cmd_z_m == b->z_m && b->ref_y_m == b->y_m &&
          b->ref_z_m == b->z_m && b->ref_step == b->step && b->utime == 0);
  }
  /* the sequence across steps: unwrapped from 16 bits, differences kept */
  rx_all();
  grindmsg_axis_state_t a = random_axis();
  int64_t seqs[] = {65530, 65535, 65536, 65540, 70000, 100000, 131072, 131073};
  int64_t first = -1;
  for (int i = 0; i < (int)(sizeof seqs / sizeof seqs[0]); i++) {
    a.seq = seqs[i];
    CHECK_EQ_INT(gd_canmsg_encode_axis(&a, f, NULL), 0);
    CHECK_EQ_INT(feed(f, 7), GD_CANMSG_AXIS);
    if (first < 0) first = out.axis.seq;
    CHECK_EQ_INT(out.axis.seq - first, seqs[i] - seqs[0]);
  }

  for (int it = 0; it < 20000; it++) {
    grindmsg_process_force_t m;
    memset(&m, 0, sizeof m);
    m.step = (int64_t)(next_u64() % 2147483648u);
    m.status = -(int32_t)(next_u64() % 129);
    m.segment_start = 77;
    m.removed_m3 = 1e-6;
    for (int i = 0; i < NFORCE; i++) *force_member(&m, i) = draw(&force_spec[i].s);
    m.out[GRIND_OUT_CELLS] = rint(m.out[GRIND_OUT_CELLS]);
    m.raw[GRIND_OUT_FX] = 5;
    m.raw[GRIND_OUT_DEFLECTION] = 1e-6;
    m.raw[GRIND_OUT_CELLS] = 9;
    CHECK_EQ_INT(gd_canmsg_encode_force(&m, f, NULL), 0);
    check_frames(f, 7, 0x120, m.step);
    CHECK_EQ_INT(feed(f, 7), GD_CANMSG_FORCE);
    const grindmsg_process_force_t* b = &out.force;
    CHECK_EQ_INT(b->step, m.step);
    CHECK_EQ_INT(b->status, m.status);
    for (int i = 0; i < NFORCE; i++)
      check_field(&force_spec[i].s, *force_member(&m, i),
                  *force_member((grindmsg_process_force_t*)b, i));
    /* not carried: 0 */
    CHECK(b->segment_start == 0 && b->removed_m3 == 0 && b->raw[GRIND_OUT_FX] == 0 &&
          b->raw[GRIND_OUT_DEFLECTION] == 0 && b->raw[GRIND_OUT_CELLS] == 0);
  }

  for (int it = 0; it < 5000; it++) {
    grindmsg_run_control_t c = {0, (int64_t)(int32_t)(uint32_t)next_u64(),
                                (int32_t)(next_u64() % 256) - 128, (int64_t)next_u64(),
                                (int64_t)next_u64()};
    CHECK_EQ_INT(gd_canmsg_encode_control(&c, f, NULL), 0);
    check_frames(f, 3, 0x130, c.step);
    CHECK_EQ_INT(feed(f, 3), GD_CANMSG_CONTROL);
    CHECK_EQ_INT(out.control.step, c.step);
    CHECK_EQ_INT(out.control.command, c.command);
    CHECK(out.control.config_hash == c.config_hash && out.control.session == c.session);
  }
  CHECK_EQ_INT(gd_canmsg_refused(&rx.k), 0);
}

/* ---- edges --------------------------------------------------------------------------- */

static int axis_ok(const grindmsg_axis_state_t* a, const char* want_field) {
  gd_can_frame f[GD_CANMSG_MAX_FRAMES];
  const char* field = "";
  int rc = gd_canmsg_encode_axis(a, f, &field);
  if (rc < 0 && want_field && strcmp(field, want_field) != 0) {
    fprintf(stderr, "    refused naming %s, expected %s\n", field, want_field);
    CHECK(!strcmp(field, want_field));
  }
  return rc;
}

static grindmsg_axis_state_t plain_axis(void) {
  grindmsg_axis_state_t a;
  memset(&a, 0, sizeof a);
  a.step = 1000;
  a.segment_start = 900;
  a.segment_end = 2000;
  a.omega_rad_per_s = 138.4;
  a.energy_scale = 1;
  return a;
}

static void test_edges(void) {
  gd_can_frame f[GD_CANMSG_MAX_FRAMES];
  for (int i = 0; i < AX_N; i++) {
    const spec* s = &axis_spec[i];
    grindmsg_axis_state_t a = plain_axis();
    double* v = axis_member(&a, i);
    double ok[] = {s->hi - s->res, s->lo, s->hi - 0.51 * s->res, s->lo - 0.49 * s->res};
    for (int j = 0; j < 4; j++) {
      *v = ok[j];
      CHECK_EQ_INT(axis_ok(&a, NULL), 0);
      rx_all();
      CHECK_EQ_INT(gd_canmsg_encode_axis(&a, f, NULL) == 0 ? feed(f, 7) : -1, GD_CANMSG_AXIS);
      check_field(s, ok[j], *axis_member(&out.axis, i));
    }
    /* ties to even: hi - res/2 rounds to hi (even), beyond the range */
    double bad[] = {s->hi, s->hi - 0.5 * s->res, s->lo - s->res, s->lo - 0.51 * s->res,
                    NAN, INFINITY, -INFINITY, s->hi * 4};
    for (int j = 0; j < 8; j++) {
      *v = bad[j];
      CHECK_EQ_INT(axis_ok(&a, s->name), GRIND_ERANGE);
    }
  }
  for (int i = 0; i < NFORCE; i++) {
    const spec* s = &force_spec[i].s;
    grindmsg_process_force_t m;
    memset(&m, 0, sizeof m);
    double* v = force_member(&m, i);
    *v = s->hi - s->res;
    CHECK_EQ_INT(gd_canmsg_encode_force(&m, f, NULL), 0);
    *v = s->lo;
    CHECK_EQ_INT(gd_canmsg_encode_force(&m, f, NULL), 0);
    double bad[] = {s->hi, s->lo - s->res, NAN, INFINITY};
    for (int j = 0; j < 4; j++) {
      *v = bad[j];
      const char* field = "";
      CHECK_EQ_INT(gd_canmsg_encode_force(&m, f, &field), GRIND_ERANGE);
      CHECK(strstr(field, force_spec[i].raw ? "raw" : "out") != NULL);
    }
  }
  /* the integers */
  grindmsg_axis_state_t a = plain_axis();
  a.step = 2147483647;
  a.segment_start = a.step;
  a.segment_end = -1;
  CHECK_EQ_INT(axis_ok(&a, NULL), 0);
  a.step = 2147483648LL;
  CHECK_EQ_INT(axis_ok(&a, "step"), GRIND_ERANGE);
  a = plain_axis();
  a.seq = -1;
  CHECK_EQ_INT(axis_ok(&a, "seq"), GRIND_ERANGE);
  a = plain_axis();
  a.flags = 4;
  CHECK_EQ_INT(axis_ok(&a, "flags"), GRIND_ERANGE);
  a = plain_axis();
  a.segment_start = a.step + 1;
  CHECK_EQ_INT(axis_ok(&a, "segment_start"), GRIND_ERANGE);
  a.step = 16777215 + 10;
  a.segment_start = 10;
  a.segment_end = -1;
  CHECK_EQ_INT(axis_ok(&a, NULL), 0);
  a.segment_start = 9;
  CHECK_EQ_INT(axis_ok(&a, "segment_start"), GRIND_ERANGE);
  a = plain_axis();
  a.segment_end = a.step;
  CHECK_EQ_INT(axis_ok(&a, "segment_end"), GRIND_ERANGE);
  a.segment_end = a.step + 16777215;
  CHECK_EQ_INT(axis_ok(&a, NULL), 0);
  a.segment_end = a.step + 16777216;
  CHECK_EQ_INT(axis_ok(&a, "segment_end"), GRIND_ERANGE);
  a.segment_end = -2;
  CHECK_EQ_INT(axis_ok(&a, "segment_end"), GRIND_ERANGE);
  grindmsg_process_force_t m;
  memset(&m, 0, sizeof m);
  m.status = -128;
  CHECK_EQ_INT(gd_canmsg_encode_force(&m, f, NULL), 0);
  m.status = -129;
  CHECK_EQ_INT(gd_canmsg_encode_force(&m, f, NULL), GRIND_ERANGE);
  m.status = 0;
  m.step = -1;   /* an int32: the receiver's checks refuse a negative step */
  CHECK_EQ_INT(gd_canmsg_encode_force(&m, f, NULL), 0);
  grindmsg_run_control_t c = {0, -1, GRINDMSG_RUN_CONTROL_T_CMD_STOP, 1, 2};
  CHECK_EQ_INT(gd_canmsg_encode_control(&c, f, NULL), 0);   /* a STOP before step 0 */
  rx_all();
  CHECK_EQ_INT(feed(f, 3), GD_CANMSG_CONTROL);
  CHECK_EQ_INT(out.control.step, -1);
  c.command = 200;
  CHECK_EQ_INT(gd_canmsg_encode_control(&c, f, NULL), GRIND_ERANGE);
}

/* ---- sets ---------------------------------------------------------------------------- */

static void test_sets(void) {
  gd_can_frame f[GD_CANMSG_MAX_FRAMES], g[GD_CANMSG_MAX_FRAMES], x;
  grindmsg_axis_state_t a = plain_axis();
  CHECK_EQ_INT(gd_canmsg_encode_axis(&a, f, NULL), 0);
  a.step++;
  CHECK_EQ_INT(gd_canmsg_encode_axis(&a, g, NULL), 0);   /* the next step's set */

  /* foreign and extended frames between the members: ignored, the set completes */
  rx_all();
  int kind = -1;
  for (int i = 0; i < 7; i++) {
    x = f[i];
    x.id = 0x080 + (uint32_t)i;
    CHECK_EQ_INT(gd_canmsg_rx_feed(&rx, &x, &out), -1);
    x = f[i];
    x.ext = 1;
    CHECK_EQ_INT(gd_canmsg_rx_feed(&rx, &x, &out), -1);
    kind = gd_canmsg_rx_feed(&rx, &f[i], &out);
  }
  CHECK_EQ_INT(kind, GD_CANMSG_AXIS);
  CHECK_EQ_INT(out.axis.step, 1000);
  CHECK_EQ_INT(rx.k.ignored, 14);
  CHECK_EQ_INT(gd_canmsg_refused(&rx.k), 0);

  /* wrong DLCs and unknown members in the block: refused, the set goes on */
  rx_all();
  for (int i = 0; i < 7; i++) {
    for (int dlc = 0; dlc < 8; dlc++) {
      x = f[i];
      x.dlc = (uint8_t)dlc;
      CHECK_EQ_INT(gd_canmsg_rx_feed(&rx, &x, &out), -1);
    }
    x = f[i];
    x.id = 0x117 + (uint32_t)i;   /* 0x117..0x11D: no such axis member */
    CHECK_EQ_INT(gd_canmsg_rx_feed(&rx, &x, &out), -1);
    kind = gd_canmsg_rx_feed(&rx, &f[i], &out);
  }
  CHECK_EQ_INT(kind, GD_CANMSG_AXIS);
  CHECK_EQ_INT(rx.k.bad_frame, 7 * 9);
  CHECK_EQ_INT(rx.k.messages[GD_CANMSG_AXIS], 1);

  /* a member missing: the set is dropped at the gap; its later members are orphans */
  for (int gap = 1; gap < 7; gap++) {
    rx_all();
    for (int i = 0; i < 7; i++)
      if (i != gap) CHECK_EQ_INT(gd_canmsg_rx_feed(&rx, &f[i], &out), -1);
    CHECK_EQ_INT(rx.k.sets_dropped, gap < 6 ? 1 : 0);   /* the last missing: left open */
    CHECK_EQ_INT(rx.k.bad_sequence, 6 - gap);
    CHECK_EQ_INT(feed(g, 7), GD_CANMSG_AXIS);            /* the next set still comes */
    CHECK_EQ_INT(out.axis.step, 1001);
    CHECK_EQ_INT(rx.k.sets_dropped, 1);                  /* ... and ends the open one */
  }
  /* the first member missing: every other member is an orphan */
  rx_all();
  CHECK_EQ_INT(feed(f + 1, 6), -1);
  CHECK_EQ_INT(rx.k.bad_sequence, 6);
  CHECK_EQ_INT(rx.k.messages[GD_CANMSG_AXIS], 0);

  /* a member repeated: dropped */
  for (int rep = 1; rep < 6; rep++) {
    rx_all();
    for (int i = 0; i <= rep; i++) gd_canmsg_rx_feed(&rx, &f[i], &out);
    CHECK_EQ_INT(gd_canmsg_rx_feed(&rx, &f[rep], &out), -1);
    for (int i = rep + 1; i < 7; i++) CHECK_EQ_INT(gd_canmsg_rx_feed(&rx, &f[i], &out), -1);
    CHECK_EQ_INT(rx.k.messages[GD_CANMSG_AXIS], 0);
    CHECK_EQ_INT(rx.k.sets_dropped, 1);
  }
  /* the first member repeated: the set starts again (one dropped) and completes */
  rx_all();
  gd_canmsg_rx_feed(&rx, &f[0], &out);
  CHECK_EQ_INT(feed(f, 7), GD_CANMSG_AXIS);
  CHECK_EQ_INT(rx.k.sets_dropped, 1);

  /* two steps' members mixed (the counter differs): never one message */
  rx_all();
  for (int i = 0; i < 7; i++)
    CHECK_EQ_INT(gd_canmsg_rx_feed(&rx, i < 4 ? &f[i] : &g[i], &out), -1);
  CHECK_EQ_INT(rx.k.bad_sequence, 3);
  CHECK_EQ_INT(rx.k.messages[GD_CANMSG_AXIS], 0);
  /* ... while a stray member of another step inside a set does not break it */
  rx_all();
  for (int i = 0; i < 7; i++) {
    if (i > 0) CHECK_EQ_INT(gd_canmsg_rx_feed(&rx, &g[i], &out), -1);
    kind = gd_canmsg_rx_feed(&rx, &f[i], &out);
  }
  CHECK_EQ_INT(kind, GD_CANMSG_AXIS);
  CHECK_EQ_INT(out.axis.step, 1000);

  /* a kind not listened to: ignored */
  int want[GD_CANMSG_KINDS] = {0, 1, 1};
  gd_canmsg_rx_init(&rx, want);
  CHECK_EQ_INT(feed(f, 7), -1);
  CHECK_EQ_INT(rx.k.ignored, 7);

  /* reserved bits: the axis flags' upper bits, the run control's last byte */
  rx_all();
  memcpy(g, f, sizeof f);
  g[0].data[6] |= 0x10;            /* payload byte 5: flags */
  CHECK_EQ_INT(feed(g, 7), -1);
  CHECK_EQ_INT(rx.k.bad_payload, 1);
  grindmsg_run_control_t c = {0, 5, GRINDMSG_RUN_CONTROL_T_CMD_STOP, 1, 2};
  CHECK_EQ_INT(gd_canmsg_encode_control(&c, g, NULL), 0);
  g[2].data[7] = 1;                /* payload byte 20 */
  CHECK_EQ_INT(feed(g, 3), -1);
  CHECK_EQ_INT(rx.k.bad_payload, 2);
  /* the three kinds' sets interleaved: each reassembled on its own */
  rx_all();
  gd_can_frame h[3];
  grindmsg_process_force_t m;
  memset(&m, 0, sizeof m);
  m.step = 1000;
  CHECK_EQ_INT(gd_canmsg_encode_force(&m, g, NULL), 0);
  CHECK_EQ_INT(gd_canmsg_encode_control(&c, h, NULL), 0);
  int got[3] = {0, 0, 0};
  for (int i = 0; i < 7; i++) {
    int k1 = gd_canmsg_rx_feed(&rx, &f[i], &out), k2 = gd_canmsg_rx_feed(&rx, &g[i], &out);
    int k3 = i < 3 ? gd_canmsg_rx_feed(&rx, &h[i], &out) : -1;
    if (k1 >= 0) got[k1]++;
    if (k2 >= 0) got[k2]++;
    if (k3 >= 0) got[k3]++;
  }
  CHECK(got[0] == 1 && got[1] == 1 && got[2] == 1);
}

/* ---- fuzz ---------------------------------------------------------------------------- */

static void test_fuzz(void) {
  rx_all();
  gd_can_frame f;
  int64_t members_taken = 0;
  for (int it = 0; it < 2000000; it++) {
    memset(&f, 0, sizeof f);
    uint64_t r = next_u64();
    f.id = 0x110 + 16 * (uint32_t)(r % 3) + (uint32_t)((r >> 4) % 8);   /* mostly members */
    if (r % 7 == 0) f.id = 0x110 + (uint32_t)((r >> 8) % 0x30);          /* the block */
    if (r % 11 == 0) f.id = (uint32_t)((r >> 8) % 0x800);                /* anywhere */
    f.ext = (r >> 20) % 50 == 0;
    f.dlc = (r >> 24) % 9 == 0 ? (uint8_t)((r >> 28) % 8) : 8;
    uint64_t d = next_u64();
    memcpy(f.data, &d, 8);
    if ((r >> 32) % 4) f.data[0] = (uint8_t)((r >> 40) % 3);   /* few counters: sets form */
    int64_t before = rx.k.ignored + rx.k.bad_frame + rx.k.bad_sequence;
    int kind = gd_canmsg_rx_feed(&rx, &f, &out);
    if (rx.k.ignored + rx.k.bad_frame + rx.k.bad_sequence == before) members_taken++;
    if (kind == GD_CANMSG_AXIS) {
      const grindmsg_axis_state_t* a = &out.axis;
      double v[] = {a->x_m, a->y_m, a->z_m, a->datum_z_m, a->omega_rad_per_s,
                    a->extra_compliance_m_per_N, a->energy_scale, a->wheel_angle_rad,
                    a->dref_y_m, a->dref_z_m, a->cmd_y_m, a->cmd_z_m, a->ref_y_m, a->ref_z_m};
      CHECK(gd_all_finite(v, 14));
      CHECK((a->flags & ~3) == 0);
    } else if (kind == GD_CANMSG_FORCE) {
      CHECK(gd_all_finite(out.force.out, 9) && gd_all_finite(out.force.raw, 9));
    }
  }
  /* every frame is ignored, refused or taken as a member */
  CHECK_EQ_INT(rx.k.frames, 2000000);
  CHECK_EQ_INT(rx.k.ignored + rx.k.bad_frame + rx.k.bad_sequence + members_taken, rx.k.frames);
  int64_t whole = rx.k.messages[0] + rx.k.messages[1] + rx.k.messages[2] + rx.k.bad_payload;
  CHECK(whole > 0 && rx.k.sets_dropped > 0 && rx.k.bad_sequence > 0 && rx.k.bad_frame > 0);
  printf("fuzz: %lld frames: %lld ignored, %lld bad, %lld out of sequence, %lld sets dropped, "
         "%lld whole (%lld bad payload)\n", (long long)rx.k.frames, (long long)rx.k.ignored,
         (long long)rx.k.bad_frame, (long long)rx.k.bad_sequence, (long long)rx.k.sets_dropped,
         (long long)whole, (long long)rx.k.bad_payload);

  /* whole sets of random bytes, in order: they decode (or a reserved bit refuses them),
   * never to a non-finite value */
  rx_all();
  int64_t decoded = 0;
  for (int it = 0; it < 300000; it++) {
    int kind = (int)(next_u64() % 3), n = gd_canmsg_frames(kind);
    gd_can_frame s[7];
    uint8_t ctr = (uint8_t)next_u64();
    for (int i = 0; i < n; i++) {
      uint64_t d = next_u64();
      s[i].id = 0x110 + 16 * (uint32_t)kind + (uint32_t)i;
      s[i].ext = 0;
      s[i].dlc = 8;
      memcpy(s[i].data, &d, 8);
      s[i].data[0] = ctr;
    }
    if (kind == 0 && (it & 1)) s[0].data[6] &= 3;   /* valid flags: the values decode */
    int k = feed(s, n);
    decoded += k >= 0;
    if (k == GD_CANMSG_AXIS) {
      const grindmsg_axis_state_t* a = &out.axis;
      double v[] = {a->x_m, a->y_m, a->z_m, a->datum_z_m, a->omega_rad_per_s,
                    a->extra_compliance_m_per_N, a->energy_scale, a->wheel_angle_rad,
                    a->dref_y_m, a->dref_z_m};
      CHECK(gd_all_finite(v, 10));
      (void)gd_axis_check(a);
    } else if (k == GD_CANMSG_FORCE) {
      CHECK(gd_all_finite(out.force.out, 9) && gd_all_finite(out.force.raw, 9));
      (void)gd_force_check(&out.force);
    }
  }
  CHECK(decoded > 150000);

  /* NaN-like patterns: all 0xFF, the IEEE quiet NaN 7FF8.., all 0x00 -- each a whole set
   * of every kind; what decodes is finite, and gd_wire refuses it */
  static const uint8_t nan_le[8] = {0, 0, 0, 0, 0, 0, 0xF8, 0x7F};
  for (int pat = 0; pat < 3; pat++) {
    rx_all();
    for (int kind = 0; kind < 2; kind++) {
      gd_can_frame s[7];
      for (int i = 0; i < 7; i++) {
        memset(&s[i], 0, sizeof s[i]);
        s[i].id = (kind ? 0x120u : 0x110u) + (uint32_t)i;
        s[i].dlc = 8;
        for (int b = 0; b < 8; b++)
          s[i].data[b] = pat == 0 ? 0xFF : pat == 1 ? nan_le[b] : 0;
        s[i].data[0] = pat == 0 ? 0xFF : 0;
      }
      int k = feed(s, 7);
      if (kind == 0) {
        if (k == GD_CANMSG_AXIS) CHECK(gd_axis_check(&out.axis) < 0);
        else CHECK(rx.k.bad_payload > 0);   /* flag bits set */
      } else {
        CHECK_EQ_INT(k, GD_CANMSG_FORCE);
        CHECK(gd_all_finite(out.force.out, 9) && gd_all_finite(out.force.raw, 9));
        if (pat == 0) CHECK(gd_force_check(&out.force) < 0);   /* step -1 */
      }
    }
  }
}

int main(int argc, char** argv) {
  const char* which = argc > 1 ? argv[1] : "all";
  int all = !strcmp(which, "all");
  if (all || !strcmp(which, "roundtrip")) test_roundtrip();
  if (all || !strcmp(which, "edges")) test_edges();
  if (all || !strcmp(which, "sets")) test_sets();
  if (all || !strcmp(which, "fuzz")) test_fuzz();
  return check_status();
}
