/*
 * gd_canmsg.h -- the co-simulation's per-step messages as classical CAN frames (the
 * layout: docs/cantransport.md).
 *
 * An axis_state_t, a process_force_t or a run_control_t becomes a fixed set of 8-byte
 * frames with 11-bit identifiers, one identifier a member (0x110+i axis, 0x120+i force,
 * 0x130+i run control).  Byte 0 of every frame is the set's counter, the low byte of the
 * message's step; bytes 1..7 of the members, in order, are the message's payload, whose
 * values are fixed point: an integer n little-endian, the value n * 2^-e for the field's
 * stated e (a power of two, so that encoding and decoding are exact scalings and any
 * implementation rounds the same way: to nearest, ties to even).  A value outside its
 * field's range (or not finite) refuses the whole message: nothing saturates.
 *
 * The receiver's reassembly hands on a message only when every member of one set arrived,
 * in order, with one counter; everything else is refused and counted (frames are
 * untrusted input).  What comes out is the same LCM struct the LCM transport decodes, for
 * the same handlers, whose value checks (gd_wire.h) still apply.  No I/O and no allocation
 * here (gd_transport_can.c sends and receives); tests/c/test_cantransport.c.
 */
#ifndef GD_CANMSG_H
#define GD_CANMSG_H

#include <stdint.h>

#include "gd_can.h"
#include "grindmsg_axis_state_t.h"
#include "grindmsg_process_force_t.h"
#include "grindmsg_run_control_t.h"

enum gd_canmsg_kind { GD_CANMSG_AXIS = 0, GD_CANMSG_FORCE = 1, GD_CANMSG_CONTROL = 2,
                      GD_CANMSG_KINDS = 3 };

/* Member i of a kind's set has identifier GD_CANMSG_ID_FIRST + 16 * kind + i; the block
 * 0x110..0x13F is the transport's (free in CiA 301's predefined connection set: other
 * users of the bus, e.g. CANopen drives, keep their frames). */
#define GD_CANMSG_ID_FIRST 0x110u
#define GD_CANMSG_ID_LAST 0x13Fu
#define GD_CANMSG_ID_AXIS 0x110u
#define GD_CANMSG_ID_FORCE 0x120u
#define GD_CANMSG_ID_CONTROL 0x130u
#define GD_CANMSG_MAX_FRAMES 7
#define GD_CANMSG_PAYLOAD (7 * GD_CANMSG_MAX_FRAMES)

/* Members of each kind's set: 7 axis, 7 force, 3 run control. */
int gd_canmsg_frames(int kind);

/* Encodes into f[0 .. gd_canmsg_frames(kind)); 0, or GRIND_ERANGE with the refused
 * field's name in *field (then nothing is to be sent).  The fields not carried (utime,
 * the axis state's commanded pose and path anchor, the force's segment, removed volume
 * and raw fx / deflection / cells) are not looked at. */
int gd_canmsg_encode_axis(const grindmsg_axis_state_t* a, gd_can_frame* f, const char** field);
int gd_canmsg_encode_force(const grindmsg_process_force_t* m, gd_can_frame* f,
                           const char** field);
int gd_canmsg_encode_control(const grindmsg_run_control_t* m, gd_can_frame* f,
                             const char** field);

/* What the receiver refused and accepted, frame by frame. */
typedef struct gd_canmsg_stats {
  int64_t frames;         /* offered */
  int64_t ignored;        /* outside 0x110..0x13F, extended, or of a kind not listened to */
  int64_t bad_frame;      /* in the block but an unknown member or a DLC other than 8 */
  int64_t bad_sequence;   /* a member that is not the next of the set in progress: none in
                           * progress, another counter (refused, the set goes on), or the
                           * set's own counter out of order (repeated, skipped: the set is
                           * dropped too) */
  int64_t sets_dropped;   /* sets given up incomplete: a member missing or repeated, or a
                           * new first member before the last */
  int64_t bad_payload;    /* complete sets whose payload is refused (reserved bits set) */
  int64_t messages[GD_CANMSG_KINDS]; /* complete messages handed on, by kind */
} gd_canmsg_stats;

/* The sum of the refusals above (what the transport counts in rx_bad_decode). */
int64_t gd_canmsg_refused(const gd_canmsg_stats* k);

typedef struct gd_canmsg_set {
  int active;             /* a set is in progress */
  uint8_t counter;
  int next;               /* the member expected next */
  uint8_t payload[GD_CANMSG_PAYLOAD];
} gd_canmsg_set;

typedef struct gd_canmsg_rx {
  int want[GD_CANMSG_KINDS];    /* the kinds listened to (set by the caller) */
  gd_canmsg_set set[GD_CANMSG_KINDS];
  int have_seq;                 /* the axis states' sequence, unwrapped from 16 bits */
  int64_t last_seq;
  gd_canmsg_stats k;
} gd_canmsg_rx;

/* The decoded message, one member per kind. */
typedef struct gd_canmsg_out {
  grindmsg_axis_state_t axis;
  grindmsg_process_force_t force;
  grindmsg_run_control_t control;
} gd_canmsg_out;

/* A receiver listening to the kinds with want[kind] != 0. */
void gd_canmsg_rx_init(gd_canmsg_rx* r, const int want[GD_CANMSG_KINDS]);
/* Feeds one received frame: the kind of the message it completed (decoded into the
 * matching member of *out; utime 0, for the caller to stamp), or -1 (none completed:
 * more members to come, or the frame was ignored or refused and counted). */
int gd_canmsg_rx_feed(gd_canmsg_rx* r, const gd_can_frame* f, gd_canmsg_out* out);

#endif /* GD_CANMSG_H */
