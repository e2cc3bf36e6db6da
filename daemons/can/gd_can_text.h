/*
 * gd_can_text.h -- the subset of the socketcand TCP text protocol (rawmode) that the
 * socketcand backend and grind-canbus speak: a stream reader that cuts the byte stream
 * into `< ... >` elements, a parser that refuses every malformed element, the two
 * formatters (send, frame), and the bit count of a frame on a real bus.  docs/can.md.
 *
 *   server: < hi >   < ok >   < frame ID SEC.USEC HEX >   < echo >   < error ... >
 *   client: < open BUS >   < rawmode >   < send ID LEN B0 .. B(LEN-1) >   < echo >   < status >
 *
 * ID: 1..3 hex digits, a standard id (<= 0x7FF), or exactly 8, an extended id
 * (<= 0x1FFFFFFF).  LEN: one digit 0..8.  Bi: 1 or 2 hex digits, exactly LEN of them.
 * SEC.USEC: 1..12 digits, '.', exactly 6 digits.  HEX: 2*DLC hex digits (0..16), none
 * for an empty frame (`< frame 080 1.000000  >`, socketcand's double space).
 */
#ifndef GD_CAN_TEXT_H
#define GD_CAN_TEXT_H

#include <stddef.h>
#include <stdint.h>

#include "gd_can.h"

#define GD_CT_MAX 96       /* the longest element accepted, '<' to '>' inclusive */
#define GD_CT_NAME_MAX 32  /* a bus name: 1..32 of [A-Za-z0-9_.-] */

typedef enum gd_ct_kind {
  GD_CT_HI = 1, GD_CT_OK, GD_CT_OPEN, GD_CT_RAWMODE, GD_CT_SEND, GD_CT_FRAME, GD_CT_ECHO,
  GD_CT_STATUS, GD_CT_ERROR
} gd_ct_kind;

typedef struct gd_ct_msg {
  gd_ct_kind kind;
  gd_can_frame frame;               /* SEND, FRAME */
  int64_t sec;                      /* FRAME */
  int32_t usec;                     /* FRAME */
  char name[GD_CT_NAME_MAX + 1];    /* OPEN */
} gd_ct_msg;

/* Parses one element, the n bytes from '<' to '>' inclusive: 0 with *m, or -1 (malformed:
 * unknown command, wrong arity, bad id, length, hex or timestamp, bytes out of 0x20..0x7E). */
int gd_ct_parse(const char* s, size_t n, gd_ct_msg* m);

/* Format into out (NUL-terminated): the length, or -1 if f is out of range or out is short. */
int gd_ct_format_send(char* out, size_t outsz, const gd_can_frame* f);
int gd_ct_format_frame(char* out, size_t outsz, const gd_can_frame* f, int64_t sec, int32_t usec);

/* The stream reader: bytes outside elements other than whitespace are garbage (one count
 * per run), an element longer than GD_CT_MAX is oversize (discarded up to its '>'), an
 * element holding a byte outside 0x20..0x7E is broken (discarded up to its '>'), and one
 * cut short by a new '<' is broken (discarded; the new element is read). */
typedef struct gd_ct_reader {
  char buf[GD_CT_MAX + 1];
  size_t len;
  int state;
  uint64_t garbage, oversize, broken;
} gd_ct_reader;

void gd_ct_reader_init(gd_ct_reader* r);
/* Reads in[*pos..n) until one element is complete: its length (the element is r->buf,
 * NUL-terminated) with *pos past it, or 0 with *pos == n (need more bytes). */
size_t gd_ct_feed(gd_ct_reader* r, const char* in, size_t n, size_t* pos);

/* Bits a classical data frame occupies on the bus per ISO 11898-1, from SOF to the end of
 * the 3-bit intermission: 47 + 8*DLC (standard) or 67 + 8*DLC (extended) without stuff
 * bits; with worst != 0 plus the upper bound of stuff bits, floor((g + 8*DLC - 1) / 4)
 * with g = 34 (standard) or 54 (extended) stuffable bits besides the data (SOF to CRC). */
unsigned gd_can_frame_bits(const gd_can_frame* f, int worst);

#endif /* GD_CAN_TEXT_H */
