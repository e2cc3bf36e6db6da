/*
 * gd_canmsg.c -- the per-step messages as CAN frames and back (see gd_canmsg.h; the
 * layout, field by field: docs/cantransport.md).
 *
 * Each message is first packed into a payload of 7 bytes a member (table-driven for the
 * fixed-point doubles, by hand for the integers), then cut into frames behind the
 * counter byte; the receiver reassembles the payload and unpacks it.  The tables below
 * are the layout: offset in the payload, bytes, signedness and the exponent e of the
 * resolution 2^-e.
 */
#include "gd_canmsg.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "grind/grind.h"

/* ---- fixed-point fields -------------------------------------------------------------- */

typedef struct fx_field {
  const char* name;
  size_t member;          /* offsetof the double in the message struct */
  uint8_t off, bytes, is_signed;
  int8_t e;               /* the value is n * 2^-e */
} fx_field;

#define AX(f) offsetof(grindmsg_axis_state_t, f)
static const fx_field axis_fields[] = {
    {"x_m", AX(x_m), 12, 4, 1, 30},
    {"y_m", AX(y_m), 16, 4, 1, 30},
    {"z_m", AX(z_m), 20, 4, 1, 30},
    {"datum_z_m", AX(datum_z_m), 24, 4, 1, 30},
    {"omega_rad_per_s", AX(omega_rad_per_s), 28, 4, 0, 19},
    {"extra_compliance_m_per_N", AX(extra_compliance_m_per_N), 32, 4, 0, 50},
    {"energy_scale", AX(energy_scale), 36, 3, 0, 20},
    {"wheel_angle_rad", AX(wheel_angle_rad), 39, 2, 1, 12},
    {"dref_y_m", AX(dref_y_m), 41, 4, 1, 40},
    {"dref_z_m", AX(dref_z_m), 45, 4, 1, 40},
};
#undef AX

#define OUT(i) (offsetof(grindmsg_process_force_t, out) + (i) * sizeof(double))
#define RAW(i) (offsetof(grindmsg_process_force_t, raw) + (i) * sizeof(double))
static const fx_field force_fields[] = {
    {"out[FN]", OUT(GRIND_OUT_FN), 4, 3, 1, 10},
    {"out[FT]", OUT(GRIND_OUT_FT), 7, 3, 1, 10},
    {"out[FX]", OUT(GRIND_OUT_FX), 10, 3, 1, 10},
    {"out[FY]", OUT(GRIND_OUT_FY), 13, 3, 1, 10},
    {"out[FZ]", OUT(GRIND_OUT_FZ), 16, 3, 1, 10},
    {"out[TORQUE]", OUT(GRIND_OUT_TORQUE), 19, 3, 1, 12},
    {"out[MRR]", OUT(GRIND_OUT_MRR), 22, 3, 1, 40},
    {"out[DEFLECTION]", OUT(GRIND_OUT_DEFLECTION), 25, 3, 1, 34},
    {"out[CELLS]", OUT(GRIND_OUT_CELLS), 28, 3, 0, 0},
    {"raw[FN]", RAW(GRIND_OUT_FN), 31, 3, 1, 10},
    {"raw[FT]", RAW(GRIND_OUT_FT), 34, 3, 1, 10},
    {"raw[FY]", RAW(GRIND_OUT_FY), 37, 3, 1, 10},
    {"raw[FZ]", RAW(GRIND_OUT_FZ), 40, 3, 1, 10},
    {"raw[TORQUE]", RAW(GRIND_OUT_TORQUE), 43, 3, 1, 12},
    {"raw[MRR]", RAW(GRIND_OUT_MRR), 46, 3, 1, 40},
};
#undef OUT
#undef RAW

#define NFIELDS(t) ((int)(sizeof t / sizeof t[0]))

static void put_le(uint8_t* p, uint64_t v, int n) {
  for (int i = 0; i < n; i++) p[i] = (uint8_t)(v >> (8 * i));
}

static uint64_t get_le(const uint8_t* p, int n) {
  uint64_t v = 0;
  for (int i = 0; i < n; i++) v |= (uint64_t)p[i] << (8 * i);
  return v;
}

/* The n-byte two's complement value v, sign-extended. */
static int64_t sext(uint64_t v, int n) {
  uint64_t sign = (uint64_t)1 << (8 * n - 1);
  return (int64_t)((v ^ sign) - sign);
}

/* An integer into [lo, hi) of an n-byte field, or -1. */
static int put_int(uint8_t* pl, int off, int n, int is_signed, int64_t v) {
  int64_t lo = is_signed ? -((int64_t)1 << (8 * n - 1)) : 0;
  int64_t hi = is_signed ? ((int64_t)1 << (8 * n - 1)) : ((int64_t)1 << (8 * n));
  if (v < lo || v >= hi) return -1;
  put_le(pl + off, (uint64_t)v, n);
  return 0;
}

/* x as n * 2^-e, n the nearest integer (ties to even: the default rounding mode), or -1
 * when x is not finite or n does not fit the field. */
static int fx_put(uint8_t* pl, const fx_field* f, const void* msg) {
  double x;
  memcpy(&x, (const char*)msg + f->member, sizeof x);
  if (!isfinite(x)) return -1;
  double v = nearbyint(ldexp(x, f->e));   /* exact scaling, then one rounding */
  double lim = ldexp(1.0, 8 * f->bytes - (f->is_signed ? 1 : 0));
  if (!(v >= (f->is_signed ? -lim : 0.0) && v < lim)) return -1;
  put_le(pl + f->off, (uint64_t)(int64_t)v, f->bytes);
  return 0;
}

static void fx_get(const uint8_t* pl, const fx_field* f, void* msg) {
  uint64_t u = get_le(pl + f->off, f->bytes);
  int64_t n = f->is_signed ? sext(u, f->bytes) : (int64_t)u;
  double x = ldexp((double)n, -f->e);     /* exact */
  memcpy((char*)msg + f->member, &x, sizeof x);
}

static int fx_put_all(uint8_t* pl, const fx_field* t, int n, const void* msg,
                      const char** field) {
  for (int i = 0; i < n; i++)
    if (fx_put(pl, &t[i], msg) < 0) {
      if (field) *field = t[i].name;
      return GRIND_ERANGE;
    }
  return 0;
}

/* ---- sets of frames ------------------------------------------------------------------ */

static const int nframes[GD_CANMSG_KINDS] = {7, 7, 3};
static const uint32_t first_id[GD_CANMSG_KINDS] = {GD_CANMSG_ID_AXIS, GD_CANMSG_ID_FORCE,
                                                   GD_CANMSG_ID_CONTROL};

int gd_canmsg_frames(int kind) {
  return kind >= 0 && kind < GD_CANMSG_KINDS ? nframes[kind] : 0;
}

/* The step: its low byte is every member's counter, bits 8..31 the payload's first three
 * bytes (an int32: GRIND_ERANGE beyond). */
static int put_step(uint8_t* pl, int64_t step, uint8_t* counter, const char** field) {
  if (step < INT32_MIN || step > INT32_MAX) {
    if (field) *field = "step";
    return GRIND_ERANGE;
  }
  uint32_t u = (uint32_t)(int32_t)step;
  *counter = (uint8_t)(u & 0xFF);
  put_le(pl, u >> 8, 3);
  return 0;
}

static int64_t get_step(const uint8_t* pl, uint8_t counter) {
  uint32_t u = (uint32_t)(get_le(pl, 3) << 8) | counter;
  return (int64_t)(int32_t)u;
}

static void cut(int kind, const uint8_t* pl, uint8_t counter, gd_can_frame* f) {
  for (int i = 0; i < nframes[kind]; i++) {
    memset(&f[i], 0, sizeof f[i]);
    f[i].id = first_id[kind] + (uint32_t)i;
    f[i].dlc = 8;
    f[i].data[0] = counter;
    memcpy(f[i].data + 1, pl + 7 * i, 7);
  }
}

static int refuse(const char** field, const char* name) {
  if (field) *field = name;
  return GRIND_ERANGE;
}

int gd_canmsg_encode_axis(const grindmsg_axis_state_t* a, gd_can_frame* f, const char** field) {
  uint8_t pl[GD_CANMSG_PAYLOAD] = {0}, ctr;
  int rc = put_step(pl, a->step, &ctr, field);
  if (rc < 0) return rc;
  if (a->seq < 0) return refuse(field, "seq");
  put_le(pl + 3, (uint64_t)a->seq & 0xFFFF, 2);                     /* modulo 2^16 */
  if (a->flags & ~(GRINDMSG_AXIS_STATE_T_FLAG_HOLD | GRINDMSG_AXIS_STATE_T_FLAG_RETRACT))
    return refuse(field, "flags");
  pl[5] = (uint8_t)a->flags;
  if (put_int(pl, 6, 3, 0, a->step - a->segment_start) < 0) return refuse(field, "segment_start");
  int64_t to_end = a->segment_end < 0 ? 0 : a->segment_end - a->step;  /* 0: not known */
  if (a->segment_end < -1 || (a->segment_end >= 0 && to_end < 1) || put_int(pl, 9, 3, 0, to_end) < 0)
    return refuse(field, "segment_end");
  if ((rc = fx_put_all(pl, axis_fields, NFIELDS(axis_fields), a, field)) < 0) return rc;
  cut(GD_CANMSG_AXIS, pl, ctr, f);
  return 0;
}

int gd_canmsg_encode_force(const grindmsg_process_force_t* m, gd_can_frame* f,
                           const char** field) {
  uint8_t pl[GD_CANMSG_PAYLOAD] = {0}, ctr;
  int rc = put_step(pl, m->step, &ctr, field);
  if (rc < 0) return rc;
  if (put_int(pl, 3, 1, 1, m->status) < 0) return refuse(field, "status");
  if ((rc = fx_put_all(pl, force_fields, NFIELDS(force_fields), m, field)) < 0) return rc;
  cut(GD_CANMSG_FORCE, pl, ctr, f);
  return 0;
}

int gd_canmsg_encode_control(const grindmsg_run_control_t* m, gd_can_frame* f,
                             const char** field) {
  uint8_t pl[GD_CANMSG_PAYLOAD] = {0}, ctr;
  int rc = put_step(pl, m->step, &ctr, field);
  if (rc < 0) return rc;
  if (put_int(pl, 3, 1, 1, m->command) < 0) return refuse(field, "command");
  put_le(pl + 4, (uint64_t)m->config_hash, 8);
  put_le(pl + 12, (uint64_t)m->session, 8);
  cut(GD_CANMSG_CONTROL, pl, ctr, f);
  return 0;
}

/* ---- the receiver -------------------------------------------------------------------- */

int64_t gd_canmsg_refused(const gd_canmsg_stats* k) {
  return k->bad_frame + k->bad_sequence + k->sets_dropped + k->bad_payload;
}

void gd_canmsg_rx_init(gd_canmsg_rx* r, const int want[GD_CANMSG_KINDS]) {
  memset(r, 0, sizeof *r);
  for (int i = 0; i < GD_CANMSG_KINDS; i++) r->want[i] = want[i] != 0;
}

/* The axis state of a whole payload; -1 when a reserved bit is set.  The commanded pose
 * and the path's anchor are not carried: the path is anchored at the step's own pose
 * (ref_step = step, ref = cmd = the pose), which moves gd_axis_pose_at's pose along the
 * path exactly as the sender's anchor did, every source's path passing through its
 * commanded pose at the step (docs/cantransport.md). */
static int decode_axis(gd_canmsg_rx* r, const uint8_t* pl, uint8_t ctr, grindmsg_axis_state_t* a) {
  if (pl[5] & ~(GRINDMSG_AXIS_STATE_T_FLAG_HOLD | GRINDMSG_AXIS_STATE_T_FLAG_RETRACT))
    return -1;
  memset(a, 0, sizeof *a);
  a->step = get_step(pl, ctr);
  /* the sequence modulo 2^16, unwrapped against the last one (gaps under 2^15) */
  int64_t s16 = (int64_t)get_le(pl + 3, 2);
  a->seq = r->have_seq ? r->last_seq + (int16_t)(uint16_t)(s16 - (r->last_seq & 0xFFFF)) : s16;
  r->have_seq = 1;
  r->last_seq = a->seq;
  a->flags = pl[5];
  a->segment_start = a->step - (int64_t)get_le(pl + 6, 3);
  int64_t to_end = (int64_t)get_le(pl + 9, 3);
  a->segment_end = to_end ? a->step + to_end : -1;
  for (int i = 0; i < NFIELDS(axis_fields); i++) fx_get(pl, &axis_fields[i], a);
  a->cmd_y_m = a->ref_y_m = a->y_m;
  a->cmd_z_m = a->ref_z_m = a->z_m;
  a->ref_step = a->step;
  return 0;
}

static int decode_force(const uint8_t* pl, uint8_t ctr, grindmsg_process_force_t* m) {
  memset(m, 0, sizeof *m);   /* segment_start, removed_m3, raw FX/DEFLECTION/CELLS: 0 */
  m->step = get_step(pl, ctr);
  m->status = (int32_t)sext(pl[3], 1);
  for (int i = 0; i < NFIELDS(force_fields); i++) fx_get(pl, &force_fields[i], m);
  return 0;
}

static int decode_control(const uint8_t* pl, uint8_t ctr, grindmsg_run_control_t* m) {
  if (pl[20]) return -1;
  memset(m, 0, sizeof *m);
  m->step = get_step(pl, ctr);
  m->command = (int32_t)sext(pl[3], 1);
  m->config_hash = (int64_t)get_le(pl + 4, 8);
  m->session = (int64_t)get_le(pl + 12, 8);
  return 0;
}

int gd_canmsg_rx_feed(gd_canmsg_rx* r, const gd_can_frame* f, gd_canmsg_out* out) {
  gd_canmsg_stats* k = &r->k;
  k->frames++;
  if (f->ext || f->id < GD_CANMSG_ID_FIRST || f->id > GD_CANMSG_ID_LAST) {
    k->ignored++;
    return -1;
  }
  int kind = (int)((f->id - GD_CANMSG_ID_FIRST) >> 4), idx = (int)((f->id - GD_CANMSG_ID_FIRST) & 0xF);
  if (!r->want[kind]) {
    k->ignored++;
    return -1;
  }
  if (idx >= nframes[kind] || f->dlc != 8) {
    k->bad_frame++;        /* the set in progress is not disturbed */
    return -1;
  }
  gd_canmsg_set* s = &r->set[kind];
  uint8_t ctr = f->data[0];
  if (idx == 0) {
    if (s->active) k->sets_dropped++;
    s->active = 1;
    s->counter = ctr;
    s->next = 0;
  } else if (!s->active || ctr != s->counter) {
    k->bad_sequence++;     /* an orphan, or a member of another set: refused alone */
    return -1;
  } else if (idx != s->next) {
    k->bad_sequence++;     /* this set's member repeated or one skipped: the set is lost */
    k->sets_dropped++;
    s->active = 0;
    return -1;
  }
  memcpy(s->payload + 7 * idx, f->data + 1, 7);
  if (++s->next < nframes[kind]) return -1;
  s->active = 0;
  int rc = kind == GD_CANMSG_AXIS    ? decode_axis(r, s->payload, ctr, &out->axis)
           : kind == GD_CANMSG_FORCE ? decode_force(s->payload, ctr, &out->force)
                                     : decode_control(s->payload, ctr, &out->control);
  if (rc < 0) {
    k->bad_payload++;
    return -1;
  }
  k->messages[kind]++;
  return kind;
}
