/*
 * test_can_text.c -- the socketcand text codec of the CAN layer (daemons/can/gd_can_text.h):
 * every element the protocol defines parsed, every malformed one refused, the formatters'
 * exact text (socketcand's own spelling, the empty frame's double space), the stream
 * reader's framing and counts, and the ISO 11898-1 bit counts against hand counts.
 */
#include <string.h>

#include "check.h"
#include "gd_can_text.h"

static int parse(const char* s, gd_ct_msg* m) { return gd_ct_parse(s, strlen(s), m); }

static int refused(const char* s) {
  gd_ct_msg m;
  return parse(s, &m) == -1;
}

#define CHECK_REFUSED(s)                                                     \
  do {                                                                       \
    if (!refused(s)) check_fail_(__FILE__, __LINE__, "refused: " s);         \
  } while (0)

static void test_parse_valid(void) {
  gd_ct_msg m;
  CHECK_EQ_INT(parse("< hi >", &m), 0);
  CHECK_EQ_INT(m.kind, GD_CT_HI);
  CHECK_EQ_INT(parse("< ok >", &m), 0);
  CHECK_EQ_INT(m.kind, GD_CT_OK);
  CHECK_EQ_INT(parse("< rawmode >", &m), 0);
  CHECK_EQ_INT(m.kind, GD_CT_RAWMODE);
  CHECK_EQ_INT(parse("< echo >", &m), 0);
  CHECK_EQ_INT(m.kind, GD_CT_ECHO);
  CHECK_EQ_INT(parse("< status >", &m), 0);
  CHECK_EQ_INT(m.kind, GD_CT_STATUS);
  CHECK_EQ_INT(parse("< error could not open bus >", &m), 0);
  CHECK_EQ_INT(m.kind, GD_CT_ERROR);
  CHECK_EQ_INT(parse("< open vcan0 >", &m), 0);
  CHECK_EQ_INT(m.kind, GD_CT_OPEN);
  CHECK(strcmp(m.name, "vcan0") == 0);
  CHECK_EQ_INT(parse("< open a_b.c-D9 >", &m), 0);
  CHECK(strcmp(m.name, "a_b.c-D9") == 0);
  CHECK_EQ_INT(parse("< open 12345678901234567890123456789012 >", &m), 0); /* 32 characters */

  /* python-can's spelling: lower-case unpadded bytes, the length in hex */
  CHECK_EQ_INT(parse("< send 123 3 1 2 3 >", &m), 0);
  CHECK_EQ_INT(m.kind, GD_CT_SEND);
  CHECK_EQ_INT(m.frame.id, 0x123);
  CHECK_EQ_INT(m.frame.ext, 0);
  CHECK_EQ_INT(m.frame.dlc, 3);
  CHECK_EQ_INT(m.frame.data[0], 1);
  CHECK_EQ_INT(m.frame.data[2], 3);
  CHECK_EQ_INT(parse("< send 080 0  >", &m), 0); /* python-can's empty frame: two spaces */
  CHECK_EQ_INT(m.frame.id, 0x80);
  CHECK_EQ_INT(m.frame.dlc, 0);
  CHECK_EQ_INT(parse("< send 1ABCDEF0 8 ff fe fd fc fb fa f9 f8 >", &m), 0);
  CHECK_EQ_INT(m.frame.id, 0x1ABCDEF0);
  CHECK_EQ_INT(m.frame.ext, 1);
  CHECK_EQ_INT(m.frame.dlc, 8);
  CHECK_EQ_INT(m.frame.data[0], 0xff);
  CHECK_EQ_INT(m.frame.data[7], 0xf8);
  CHECK_EQ_INT(parse("< send 7FF 1 A >", &m), 0); /* the largest standard id */
  CHECK_EQ_INT(m.frame.id, 0x7FF);
  CHECK_EQ_INT(m.frame.data[0], 0x0A);
  CHECK_EQ_INT(parse("< send 1FFFFFFF 0 >", &m), 0); /* the largest extended id */
  CHECK_EQ_INT(m.frame.id, 0x1FFFFFFF);
  CHECK_EQ_INT(m.frame.ext, 1);
  CHECK_EQ_INT(parse("< send 00000005 0 >", &m), 0); /* 8 digits: extended, however small */
  CHECK_EQ_INT(m.frame.ext, 1);
  CHECK_EQ_INT(m.frame.id, 5);

  CHECK_EQ_INT(parse("< frame 123 1700000000.012345 010203 >", &m), 0);
  CHECK_EQ_INT(m.kind, GD_CT_FRAME);
  CHECK_EQ_INT(m.frame.id, 0x123);
  CHECK_EQ_INT(m.frame.dlc, 3);
  CHECK_EQ_INT(m.frame.data[1], 2);
  CHECK_EQ_INT(m.sec, 1700000000);
  CHECK_EQ_INT(m.usec, 12345);
  CHECK_EQ_INT(parse("< frame 080 1.000000  >", &m), 0); /* socketcand's empty frame */
  CHECK_EQ_INT(m.frame.dlc, 0);
  CHECK_EQ_INT(m.frame.id, 0x80);
  CHECK_EQ_INT(parse("< frame 1ABCDEF0 12.000345 FF00 >", &m), 0);
  CHECK_EQ_INT(m.frame.ext, 1);
  CHECK_EQ_INT(m.frame.dlc, 2);
  CHECK_EQ_INT(m.frame.data[0], 0xFF);
}

static void test_parse_malformed(void) {
  /* ids */
  CHECK_REFUSED("< send 800 0 >");        /* > 0x7FF in 3 digits */
  CHECK_REFUSED("< send 20000000 0 >");   /* > 0x1FFFFFFF */
  CHECK_REFUSED("< send 1234 0 >");       /* 4..7 digits: neither form */
  CHECK_REFUSED("< send 1234567 0 >");
  CHECK_REFUSED("< send 123456789 0 >");  /* 9 digits */
  CHECK_REFUSED("< send 12G 0 >");
  CHECK_REFUSED("< send -12 0 >");
  CHECK_REFUSED("< send 0x12 0 >");
  /* lengths and bytes */
  CHECK_REFUSED("< send 123 9 1 2 3 4 5 6 7 8 9 >");
  CHECK_REFUSED("< send 123 10 1 2 3 4 5 6 7 8 9 a >");
  CHECK_REFUSED("< send 123 A 1 2 3 4 5 6 7 8 9 a >");
  CHECK_REFUSED("< send 123 -1 >");
  CHECK_REFUSED("< send 123 3 1 2 >");    /* too few bytes */
  CHECK_REFUSED("< send 123 1 1 2 >");    /* too many */
  CHECK_REFUSED("< send 123 0 1 >");
  CHECK_REFUSED("< send 123 1 100 >");    /* three digits */
  CHECK_REFUSED("< send 123 1 zz >");
  CHECK_REFUSED("< send 123 1 -1 >");
  CHECK_REFUSED("< send 123 >");
  CHECK_REFUSED("< send >");
  /* frames */
  CHECK_REFUSED("< frame 123 1.00000 01 >");   /* 5 microsecond digits */
  CHECK_REFUSED("< frame 123 1.0000000 01 >"); /* 7 */
  CHECK_REFUSED("< frame 123 1 01 >");
  CHECK_REFUSED("< frame 123 .000000 01 >");
  CHECK_REFUSED("< frame 123 1.00000a 01 >");
  CHECK_REFUSED("< frame 123 1.000000 012 >");  /* odd hex */
  CHECK_REFUSED("< frame 123 1.000000 001122334455667788 >"); /* 9 bytes */
  CHECK_REFUSED("< frame 123 1.000000 0g >");
  CHECK_REFUSED("< frame 123 1.000000 01 02 >");
  CHECK_REFUSED("< frame 123 >");
  CHECK_REFUSED("< frame 800 1.000000 01 >");
  /* the element's shape and the words */
  CHECK_REFUSED("<hi>");
  CHECK_REFUSED("< hi>");
  CHECK_REFUSED("<hi >");
  CHECK_REFUSED("< >");
  CHECK_REFUSED("<  >");
  CHECK_REFUSED("<>");
  CHECK_REFUSED("");
  CHECK_REFUSED("hi");
  CHECK_REFUSED("< hi");
  CHECK_REFUSED("< HI >");
  CHECK_REFUSED("< hi there >");
  CHECK_REFUSED("< ok 1 >");
  CHECK_REFUSED("< rawmode now >");
  CHECK_REFUSED("< bcmmode >");   /* socketcand's, not supported */
  CHECK_REFUSED("< bogus >");
  CHECK_REFUSED("< open >");
  CHECK_REFUSED("< open a b >");
  CHECK_REFUSED("< open bad/name >");
  CHECK_REFUSED("< open 123456789012345678901234567890123 >"); /* 33 characters */
  CHECK_REFUSED("< hi\t>");
  CHECK_REFUSED("< send 123 1 \x80 >");
  CHECK_REFUSED("< open a<b >");
  /* an element longer than GD_CT_MAX */
  char big[200];
  memset(big, 'a', sizeof big);
  memcpy(big, "< error ", 8);
  memcpy(big + sizeof big - 2, " >", 2);
  gd_ct_msg m;
  CHECK_EQ_INT(gd_ct_parse(big, sizeof big, &m), -1);
  CHECK_EQ_INT(gd_ct_parse(big, GD_CT_MAX + 1, &m), -1);
}

static void test_format(void) {
  char s[GD_CT_MAX + 1];
  gd_can_frame f = {0x123, 0, 3, {1, 2, 0xAB}};
  CHECK_EQ_INT(gd_ct_format_send(s, sizeof s, &f), (int)strlen("< send 123 3 01 02 AB >"));
  CHECK(strcmp(s, "< send 123 3 01 02 AB >") == 0);
  gd_can_frame e = {0x1ABCDEF0, 1, 0, {0}};
  gd_ct_format_send(s, sizeof s, &e);
  CHECK(strcmp(s, "< send 1ABCDEF0 0 >") == 0);
  gd_can_frame z = {0x80, 0, 0, {0}};
  CHECK_EQ_INT(gd_ct_format_frame(s, sizeof s, &z, 1, 0), 23);
  CHECK(strcmp(s, "< frame 080 1.000000  >") == 0);
  gd_can_frame x = {0x1ABCDEF0, 1, 2, {0xFF, 0x00}};
  gd_ct_format_frame(s, sizeof s, &x, 12, 345);
  CHECK(strcmp(s, "< frame 1ABCDEF0 12.000345 FF00 >") == 0);
  gd_can_frame s5 = {0x5, 0, 8, {0, 1, 2, 3, 4, 5, 6, 7}};
  gd_ct_format_frame(s, sizeof s, &s5, 1700000000, 999999);
  CHECK(strcmp(s, "< frame 005 1700000000.999999 0001020304050607 >") == 0);
  /* out of range, or too short a buffer */
  gd_can_frame bad_id = {0x800, 0, 0, {0}}, bad_eid = {0x20000000, 1, 0, {0}},
               bad_dlc = {0x1, 0, 9, {0}};
  CHECK_EQ_INT(gd_ct_format_send(s, sizeof s, &bad_id), -1);
  CHECK_EQ_INT(gd_ct_format_send(s, sizeof s, &bad_eid), -1);
  CHECK_EQ_INT(gd_ct_format_send(s, sizeof s, &bad_dlc), -1);
  CHECK_EQ_INT(gd_ct_format_frame(s, sizeof s, &bad_dlc, 1, 0), -1);
  CHECK_EQ_INT(gd_ct_format_frame(s, sizeof s, &z, 1, 1000000), -1);
  CHECK_EQ_INT(gd_ct_format_send(s, 10, &f), -1);
  CHECK_EQ_INT(gd_ct_format_frame(s, 10, &f, 1, 0), -1);
  /* round trips: every DLC, both id forms, through send and through frame */
  for (int ext = 0; ext <= 1; ext++)
    for (int dlc = 0; dlc <= 8; dlc++) {
      /* zeroed whole, padding too: the frames are compared with memcmp */
      gd_can_frame a;
      memset(&a, 0, sizeof a);
      a.id = ext ? 0x1F00AA55u : 0x7A5u;
      a.ext = (uint8_t)ext;
      a.dlc = (uint8_t)dlc;
      for (int i = 0; i < dlc && i < 8; i++) a.data[i] = (uint8_t)(0x11 * i + 0x0F);
      gd_ct_msg m;
      memset(&m, 0, sizeof m);
      int n = gd_ct_format_send(s, sizeof s, &a);
      CHECK_EQ_INT(gd_ct_parse(s, (size_t)n, &m), 0);
      CHECK_EQ_INT(m.kind, GD_CT_SEND);
      CHECK(memcmp(&m.frame, &a, sizeof a) == 0);
      n = gd_ct_format_frame(s, sizeof s, &a, 42, 7);
      memset(&m, 0, sizeof m);
      CHECK_EQ_INT(gd_ct_parse(s, (size_t)n, &m), 0);
      CHECK_EQ_INT(m.kind, GD_CT_FRAME);
      CHECK(memcmp(&m.frame, &a, sizeof a) == 0);
      CHECK_EQ_INT(m.sec, 42);
      CHECK_EQ_INT(m.usec, 7);
    }
}

/* Feeds s whole; the elements found, joined with '|', into out. */
static int feed_all(gd_ct_reader* r, const char* s, size_t n, char* out) {
  size_t pos = 0, len;
  int count = 0;
  while ((len = gd_ct_feed(r, s, n, &pos)) > 0) {
    if (count++) strcat(out, "|");
    strcat(out, r->buf);
  }
  CHECK_EQ_INT(pos, n);
  return count;
}

static void test_reader(void) {
  gd_ct_reader r;
  char out[1024];
  gd_ct_reader_init(&r);
  out[0] = 0;
  CHECK_EQ_INT(feed_all(&r, "  < hi >< ok >\n", 15, out), 2);
  CHECK(strcmp(out, "< hi >|< ok >") == 0);
  CHECK_EQ_INT(r.garbage + r.oversize + r.broken, 0);

  gd_ct_reader_init(&r);
  out[0] = 0;
  CHECK_EQ_INT(feed_all(&r, "xyz< hi >abc\r\n< ok >de", 22, out), 2);
  CHECK(strcmp(out, "< hi >|< ok >") == 0);
  CHECK_EQ_INT(r.garbage, 3); /* three runs: xyz, abc, de */

  gd_ct_reader_init(&r);
  out[0] = 0;
  char big[300];
  memset(big, 'a', sizeof big);
  big[0] = '<';
  memcpy(big + 200, "> < ok >", 8);
  CHECK_EQ_INT(feed_all(&r, big, 208, out), 1);
  CHECK(strcmp(out, "< ok >") == 0);
  CHECK_EQ_INT(r.oversize, 1);

  gd_ct_reader_init(&r);
  out[0] = 0;
  CHECK_EQ_INT(feed_all(&r, "< se\x01nd >< ok >", 15, out), 1);
  CHECK(strcmp(out, "< ok >") == 0);
  CHECK_EQ_INT(r.broken, 1);

  gd_ct_reader_init(&r);
  out[0] = 0;
  CHECK_EQ_INT(feed_all(&r, "< send 12< ok >", 15, out), 1); /* cut short by a new '<' */
  CHECK(strcmp(out, "< ok >") == 0);
  CHECK_EQ_INT(r.broken, 1);

  /* one element across three reads */
  gd_ct_reader_init(&r);
  out[0] = 0;
  CHECK_EQ_INT(feed_all(&r, "< fr", 4, out), 0);
  CHECK_EQ_INT(feed_all(&r, "ame 123 1.0000", 14, out), 0);
  CHECK_EQ_INT(feed_all(&r, "00 01 >", 7, out), 1);
  CHECK(strcmp(out, "< frame 123 1.000000 01 >") == 0);

  /* exactly GD_CT_MAX characters is an element; one more is oversize */
  char e[GD_CT_MAX + 2];
  for (int extra = 0; extra <= 1; extra++) {
    size_t n = GD_CT_MAX + (size_t)extra;
    memset(e, 'x', n);
    memcpy(e, "< error ", 8);
    memcpy(e + n - 2, " >", 2);
    gd_ct_reader_init(&r);
    out[0] = 0;
    CHECK_EQ_INT(feed_all(&r, e, n, out), extra ? 0 : 1);
    CHECK_EQ_INT(r.oversize, extra);
    if (!extra) {
      gd_ct_msg m;
      CHECK_EQ_INT(gd_ct_parse(r.buf, n, &m), 0);
    }
  }
}

static void test_bits(void) {
  /* Hand counts, ISO 11898-1 classical data frame.  Standard: SOF 1, id 11, RTR 1, IDE 1,
   * r0 1, DLC 4, data 8n, CRC 15, CRC delimiter 1, ACK slot 1, ACK delimiter 1, EOF 7,
   * intermission 3 = 47 + 8n.  Extended: SOF 1, id 11, SRR 1, IDE 1, id 18, RTR 1, r1 1,
   * r0 1, DLC 4, data, CRC 15 + 1, ACK 2, EOF 7, IFS 3 = 67 + 8n.  Worst-case stuff bits
   * over SOF..CRC (34 + 8n or 54 + 8n bits): one per 4 after the first 5: floor((g-1)/4). */
  gd_can_frame f = {0x123, 0, 0, {0}};
  CHECK_EQ_INT(gd_can_frame_bits(&f, 0), 47);
  CHECK_EQ_INT(gd_can_frame_bits(&f, 1), 47 + 8);   /* floor(33/4) */
  f.dlc = 8;
  CHECK_EQ_INT(gd_can_frame_bits(&f, 0), 111);
  CHECK_EQ_INT(gd_can_frame_bits(&f, 1), 135);      /* the classic worst case, 8 bytes */
  f.dlc = 3;
  CHECK_EQ_INT(gd_can_frame_bits(&f, 0), 71);
  CHECK_EQ_INT(gd_can_frame_bits(&f, 1), 71 + 14);  /* floor(57/4) */
  gd_can_frame x = {0x1ABCDEF0, 1, 0, {0}};
  CHECK_EQ_INT(gd_can_frame_bits(&x, 0), 67);
  CHECK_EQ_INT(gd_can_frame_bits(&x, 1), 67 + 13);  /* floor(53/4) */
  x.dlc = 8;
  CHECK_EQ_INT(gd_can_frame_bits(&x, 0), 131);
  CHECK_EQ_INT(gd_can_frame_bits(&x, 1), 160);
}

int main(int argc, char** argv) {
  const char* which = argc > 1 ? argv[1] : "all";
  int all = strcmp(which, "all") == 0;
  if (all || !strcmp(which, "parse_valid")) test_parse_valid();
  if (all || !strcmp(which, "parse_malformed")) test_parse_malformed();
  if (all || !strcmp(which, "format")) test_format();
  if (all || !strcmp(which, "reader")) test_reader();
  if (all || !strcmp(which, "bits")) test_bits();
  return check_status();
}
