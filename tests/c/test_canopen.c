/*
 * test_canopen.c -- the CANopen drive node (daemons/canopen) at frame level.  Expected
 * values are CiA 301 / CiA 402's (frame layouts, abort codes, statusword table, error
 * codes), written out here, never taken from the code under test.
 *
 *   nmt        boot-up message, NMT start/stop/pre-op/resets, broadcast, other nodes
 *   heartbeat  producer period (0x1017), consumer time-out (0x1016) -> EMCY 0x8130, quick stop
 *   sdo        expedited and segmented upload/download, toggle bits, time-out
 *   aborts     every abort case
 *   malformed  wrong DLC, unknown ids, bad command specifiers, a fuzz: refused, counted
 *   pdo_map    the CiA 301 mapping change procedure and its refusals
 *   pdo_sync   synchronous RPDOs applied at SYNC (before/after), TPDO types 1, 2, 0, 254
 *   states     every transition of the CiA 402 diagram, statusword per the table
 *   following  following error > window for > time-out -> fault, EMCY 0x8611
 *   sync_loss  SYNC lost (0x1006) -> EMCY 0x8100, quick stop, retract
 *   spindle    CSV: target velocity at SYNC, quick stop ramp at 0x6085, then disabled
 */
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include <string.h>

#include "check.h"
#include "co.h"

typedef struct cap {
  co_frame f[512];
  int n;
} cap;
static void cap_send(void* ctx, const co_frame* f) {
  cap* c = ctx;
  if (c->n < 512) c->f[c->n++] = *f;
}

static co_node N;
static cap C;
static uint64_t T;                  /* now, us */
enum { ID = 5 };

static void boot(co_axis a) {
  C.n = 0;
  T = 0;
  co_node_init(&N, ID, a, cap_send, &C, T);
}
static int rx(uint32_t id, int dlc, const uint8_t* d) {
  co_frame f = {.id = id, .dlc = (uint8_t)dlc};
  if (dlc > 0 && d) memcpy(f.data, d, (size_t)(dlc > 8 ? 8 : dlc));
  return co_node_rx(&N, &f, T);
}
static void nmt(uint8_t cmd, uint8_t node) { rx(0x000, 2, (uint8_t[]){cmd, node}); }
static void sync(void) { rx(0x080, 0, NULL); }
static void tick_to(uint64_t t) {   /* 1 ms ticks up to t */
  while (T + 1000 <= t) { T += 1000; co_node_tick(&N, T); }
  if (T < t) { T = t; co_node_tick(&N, T); }
}
static const co_frame* last(void) { return C.n ? &C.f[C.n - 1] : NULL; }
static int count_id(uint32_t id, int from) {
  int k = 0;
  for (int i = from; i < C.n; i++) k += C.f[i].id == id;
  return k;
}
static const co_frame* last_of(uint32_t id, int from) {
  const co_frame* e = NULL;
  for (int i = from; i < C.n; i++) if (C.f[i].id == id) e = &C.f[i];
  return e;
}
static uint32_t le32(const uint8_t* d) { return d[0] | d[1] << 8 | d[2] << 16 | (uint32_t)d[3] << 24; }

/* One SDO request; returns the response (NULL: none). */
static const co_frame* sdo(uint8_t b0, uint16_t idx, uint8_t sub, uint32_t v) {
  uint8_t d[8] = {b0, (uint8_t)idx, (uint8_t)(idx >> 8), sub, (uint8_t)v, (uint8_t)(v >> 8),
                  (uint8_t)(v >> 16), (uint8_t)(v >> 24)};
  int before = C.n;
  rx(0x600 + ID, 8, d);
  for (int i = C.n - 1; i >= before; i--)
    if (C.f[i].id == 0x580 + ID) return &C.f[i];
  return NULL;
}
/* Expedited download of `size` bytes (size indicated): 0 or the abort code. */
static uint32_t wr(uint16_t idx, uint8_t sub, uint32_t v, int size) {
  const co_frame* r = sdo((uint8_t)(0x23 | (4 - size) << 2), idx, sub, v);
  if (!r) return 0xFFFFFFFFu;
  if (r->data[0] == 0x80) return le32(r->data + 4);
  CHECK_EQ_INT(r->data[0], 0x60);
  CHECK_EQ_INT(r->data[1] | r->data[2] << 8, idx);
  CHECK_EQ_INT(r->data[3], sub);
  return 0;
}
/* Expedited upload: the value, *abort set to the abort code or 0. */
static uint32_t rd(uint16_t idx, uint8_t sub, uint32_t* abort) {
  const co_frame* r = sdo(0x40, idx, sub, 0);
  *abort = 0xFFFFFFFFu;
  if (!r) return 0;
  if (r->data[0] == 0x80) { *abort = le32(r->data + 4); return 0; }
  *abort = 0;
  int n = 4 - ((r->data[0] >> 2) & 3);
  CHECK((r->data[0] & 0xF3) == 0x43);       /* scs 2, expedited, size indicated */
  uint32_t v = 0;
  for (int i = 0; i < n; i++) v |= (uint32_t)r->data[4 + i] << (8 * i);
  return v;
}
static uint32_t rdv(uint16_t idx, uint8_t sub) {
  uint32_t ab;
  uint32_t v = rd(idx, sub, &ab);
  CHECK_EQ_INT(ab, 0);
  return v;
}

/* CiA 402 statusword table (mask, value). */
#define SW_NOT_READY 0x4F, 0x00
#define SW_SOD 0x4F, 0x40
#define SW_READY 0x6F, 0x21
#define SW_SWITCHED_ON 0x6F, 0x23
#define SW_OP_ENABLED 0x6F, 0x27
#define SW_QUICK_STOP 0x6F, 0x07
#define SW_FAULT_REACTION 0x4F, 0x0F
#define SW_FAULT 0x4F, 0x08
static int sw_is_(uint16_t mask, uint16_t val) { return (rdv(0x6041, 0) & mask) == val; }
#define SW_IS(state) sw_is_(state)
static void cw(uint16_t v) { CHECK_EQ_INT(wr(0x6040, 0, v, 2), 0); }

static void test_nmt(void) {
  boot(CO_AXIS_X);
  CHECK_EQ_INT(C.n, 1);                               /* boot-up: 0x700+id, 1 byte, 0x00 */
  CHECK_EQ_INT(C.f[0].id, 0x705);
  CHECK_EQ_INT(C.f[0].dlc, 1);
  CHECK_EQ_INT(C.f[0].data[0], 0x00);
  CHECK_EQ_INT(N.nmt, 0x7F);
  nmt(0x01, ID);
  CHECK_EQ_INT(N.nmt, 0x05);
  nmt(0x02, 0);                                       /* broadcast stop */
  CHECK_EQ_INT(N.nmt, 0x04);
  CHECK(sdo(0x40, 0x1000, 0, 0) == NULL);             /* no SDO in Stopped */
  tick_to(100000);                                    /* heartbeat says Stopped */
  CHECK_EQ_INT(last()->id, 0x705);
  CHECK_EQ_INT(last()->data[0], 0x04);
  nmt(0x80, ID);
  CHECK_EQ_INT(N.nmt, 0x7F);
  nmt(0x01, 6);                                       /* another node's */
  CHECK_EQ_INT(N.nmt, 0x7F);
  nmt(0x01, 0);
  CHECK_EQ_INT(N.nmt, 0x05);
  CHECK_EQ_INT(wr(0x1017, 0, 250, 2), 0);
  CHECK_EQ_INT(wr(0x6065, 0, 777, 4), 0);
  int before = C.n;
  nmt(0x82, ID);                                      /* reset communication */
  CHECK_EQ_INT(C.f[before].id, 0x705);
  CHECK_EQ_INT(C.f[before].data[0], 0x00);
  CHECK_EQ_INT(N.nmt, 0x7F);
  CHECK_EQ_INT(rdv(0x1017, 0), 100);                  /* communication object: default */
  CHECK_EQ_INT(rdv(0x6065, 0), 777);                  /* application object: kept */
  nmt(0x81, ID);                                      /* reset node */
  CHECK_EQ_INT(rdv(0x6065, 0), 1000);
  CHECK_EQ_INT(last()->id, 0x585);
  uint32_t bad = N.k.rx_bad_dlc, unk = N.k.rx_unknown;
  rx(0x000, 1, (uint8_t[]){0x01});                    /* wrong DLC */
  rx(0x000, 2, (uint8_t[]){0x33, ID});                /* no such command */
  CHECK_EQ_INT(N.nmt, 0x7F);
  CHECK_EQ_INT(N.k.rx_bad_dlc, bad + 1);
  CHECK_EQ_INT(N.k.rx_unknown, unk + 1);
}

static void test_heartbeat(void) {
  boot(CO_AXIS_X);
  tick_to(1000000);
  CHECK_EQ_INT(count_id(0x705, 1), 10);               /* 100 ms default, 1 s */
  CHECK_EQ_INT(last()->data[0], 0x7F);
  int from = C.n;
  uint64_t t0 = T;
  CHECK_EQ_INT(wr(0x1017, 0, 40, 2), 0);
  tick_to(t0 + 39000);
  CHECK_EQ_INT(count_id(0x705, from), 0);
  tick_to(t0 + 40000);
  CHECK_EQ_INT(count_id(0x705, from), 1);
  tick_to(t0 + 400000);
  CHECK_EQ_INT(count_id(0x705, from), 10);
  CHECK_EQ_INT(wr(0x1017, 0, 0, 2), 0);
  from = C.n;
  tick_to(T + 500000);
  CHECK_EQ_INT(count_id(0x705, from), 0);

  /* consumer: master 0x7F every <= 200 ms; monitoring starts at its first heartbeat */
  CHECK_EQ_INT(wr(0x1016, 1, 0x007F00C8, 4), 0);
  nmt(0x01, ID);
  cw(0x06); cw(0x07); cw(0x0F);
  CHECK(SW_IS(SW_OP_ENABLED));
  N.drive.demand_vel = 1000000;                       /* moving: the quick stop ramps */
  from = C.n;
  tick_to(T + 1000000);
  CHECK_EQ_INT(count_id(0x85, from), 0);              /* never seen: not monitored */
  rx(0x77F, 1, (uint8_t[]){0x05});
  uint64_t hb = T;
  tick_to(hb + 150000);
  rx(0x77F, 1, (uint8_t[]){0x05});
  hb = T;
  tick_to(hb + 200000);
  CHECK_EQ_INT(count_id(0x85, from), 0);
  CHECK(!N.retract);
  tick_to(hb + 201000);
  CHECK_EQ_INT(count_id(0x85, from), 1);
  const co_frame* e = NULL;
  for (int i = from; i < C.n; i++) if (C.f[i].id == 0x85) e = &C.f[i];
  CHECK_EQ_INT(e->dlc, 8);
  CHECK_EQ_INT(e->data[0] | e->data[1] << 8, 0x8130);   /* heartbeat error */
  CHECK_EQ_INT(e->data[2] & 0x11, 0x11);                /* generic + communication */
  CHECK(N.retract);
  CHECK(SW_IS(SW_QUICK_STOP));                          /* 0x6007 = 3: quick stop */
  CHECK_EQ_INT(rdv(0x1001, 0) & 0x11, 0x11);
  CHECK_EQ_INT(rdv(0x1003, 0), 1);
  CHECK_EQ_INT(rdv(0x1003, 1) & 0xFFFF, 0x8130);
  rx(0x77F, 2, (uint8_t[]){0x05, 0});                   /* wrong DLC: refused */
  CHECK_EQ_INT(N.hb.cons_lost, 1);
  /* another node's heartbeat (or boot-up) is bus traffic, not an unknown frame */
  uint32_t unk = N.k.rx_unknown, other = N.k.hb_other, bad = N.k.rx_bad_dlc;
  rx(0x710, 1, (uint8_t[]){0x05});
  rx(0x702, 1, (uint8_t[]){0x00});
  rx(0x711, 3, (uint8_t[]){0x05, 1, 2});                /* malformed: bad DLC */
  CHECK_EQ_INT(N.k.rx_unknown, unk);
  CHECK_EQ_INT(N.k.hb_other, other + 2);
  CHECK_EQ_INT(N.k.rx_bad_dlc, bad + 1);
}

static void test_sdo(void) {
  boot(CO_AXIS_X);
  const co_frame* r = sdo(0x40, 0x1000, 0, 0);         /* 4 bytes: 0x43 */
  CHECK_EQ_INT(r->dlc, 8);
  CHECK_EQ_INT(r->data[0], 0x43);
  CHECK_EQ_INT(le32(r->data + 4), 0x00020192);          /* CiA 402 servo drive */
  r = sdo(0x40, 0x6041, 0, 0);                          /* 2 bytes: 0x4B */
  CHECK_EQ_INT(r->data[0], 0x4B);
  r = sdo(0x40, 0x6061, 0, 0);                          /* 1 byte: 0x4F */
  CHECK_EQ_INT(r->data[0], 0x4F);
  CHECK_EQ_INT(r->data[4], 8);
  CHECK_EQ_INT(wr(0x1017, 0, 0x1234, 2), 0);            /* 0x2B */
  CHECK_EQ_INT(rdv(0x1017, 0), 0x1234);
  CHECK_EQ_INT(wr(0x607A, 0, (uint32_t)-123456, 4), 0);
  CHECK_EQ_INT((int32_t)rdv(0x607A, 0), -123456);
  r = sdo(0x22, 0x1017, 0, 50);                         /* expedited, size not indicated */
  CHECK_EQ_INT(r->data[0], 0x60);
  CHECK_EQ_INT(rdv(0x1017, 0), 50);

  /* segmented upload of 0x1008 "grind-drive" (11 bytes) */
  r = sdo(0x40, 0x1008, 0, 0);
  CHECK_EQ_INT(r->data[0], 0x41);                       /* segmented, size indicated */
  CHECK_EQ_INT(le32(r->data + 4), 11);
  r = sdo(0x60, 0, 0, 0);                               /* toggle 0 */
  CHECK_EQ_INT(r->data[0], 0x00);                       /* t 0, n 0, more */
  CHECK(!memcmp(r->data + 1, "grind-d", 7));
  r = sdo(0x70, 0, 0, 0);                               /* toggle 1 */
  CHECK_EQ_INT(r->data[0], 0x10 | (3 << 1) | 1);        /* t 1, 3 bytes unused, last */
  CHECK(!memcmp(r->data + 1, "rive", 4));

  /* segmented download of 14 bytes into 0x2001 */
  r = sdo(0x21, 0x2001, 0, 14);
  CHECK_EQ_INT(r->data[0], 0x60);
  uint8_t s1[8] = {0x00, 's', 'p', 'a', 'r', 'k', '-', 'o'};
  rx(0x605, 8, s1);
  CHECK_EQ_INT(last()->data[0], 0x20);                  /* scs 1, toggle 0 */
  uint8_t s2[8] = {0x10 | 0 << 1 | 1, 'u', 't', ' ', 'p', 'a', 's', 's'};
  rx(0x605, 8, s2);
  CHECK_EQ_INT(last()->data[0], 0x30);                  /* scs 1, toggle 1 */
  r = sdo(0x40, 0x2001, 0, 0);
  CHECK_EQ_INT(r->data[0], 0x41);
  CHECK_EQ_INT(le32(r->data + 4), 14);
  r = sdo(0x60, 0, 0, 0);
  CHECK(!memcmp(r->data + 1, "spark-o", 7));
  r = sdo(0x70, 0, 0, 0);
  CHECK_EQ_INT(r->data[0], 0x11);
  CHECK(!memcmp(r->data + 1, "ut pass", 7));
  /* a short string in segments with n: 3 bytes */
  r = sdo(0x21, 0x2001, 0, 3);
  uint8_t s3[8] = {0x00 | 4 << 1 | 1, 'a', 'b', 'c'};
  rx(0x605, 8, s3);
  CHECK_EQ_INT(last()->data[0], 0x20);
  CHECK_EQ_INT(rdv(0x2001, 0), 'a' | 'b' << 8 | 'c' << 16);  /* 3 bytes: expedited */

  /* toggle error */
  sdo(0x21, 0x2001, 0, 14);
  r = sdo(0x10, 'x', 'y', 0);                           /* toggle 1 first */
  CHECK_EQ_INT(r->data[0], 0x80);
  CHECK_EQ_INT(le32(r->data + 4), 0x05030000);
  CHECK_EQ_INT(r->data[1] | r->data[2] << 8, 0x2001);
  sdo(0x40, 0x1008, 0, 0);
  sdo(0x60, 0, 0, 0);
  r = sdo(0x60, 0, 0, 0);                               /* toggle not alternated */
  CHECK_EQ_INT(le32(r->data + 4), 0x05030000);
  /* time-out: a segmented download left open */
  sdo(0x21, 0x2001, 0, 14);
  int from = C.n;
  tick_to(T + 1000000);
  CHECK_EQ_INT(count_id(0x585, from), 0);
  tick_to(T + 2000);
  CHECK_EQ_INT(count_id(0x585, from), 1);
  CHECK_EQ_INT(last()->data[0], 0x80);
  CHECK_EQ_INT(le32(last()->data + 4), 0x05040000);
  /* the length announced does not match what came */
  sdo(0x21, 0x2001, 0, 10);
  uint8_t s4[8] = {0x00 | 4 << 1 | 1, 'a', 'b', 'c'};
  rx(0x605, 8, s4);
  CHECK_EQ_INT(le32(last()->data + 4), 0x06070010);
}

static void test_aborts(void) {
  boot(CO_AXIS_X);
  uint32_t ab;
  rd(0x5555, 0, &ab);
  CHECK_EQ_INT(ab, 0x06020000);                         /* object does not exist */
  CHECK_EQ_INT(wr(0x5555, 0, 1, 1), 0x06020000);
  rd(0x1018, 9, &ab);
  CHECK_EQ_INT(ab, 0x06090011);                         /* sub-index does not exist */
  CHECK_EQ_INT(wr(0x1800, 4, 0, 1), 0x06090011);        /* TPDO sub 4: reserved, absent */
  CHECK_EQ_INT(wr(0x1000, 0, 1, 4), 0x06010002);        /* read only */
  CHECK_EQ_INT(wr(0x1008, 0, 1, 4), 0x06010002);        /* const */
  CHECK_EQ_INT(wr(0x6041, 0, 1, 2), 0x06010002);
  rd(0x2003, 0, &ab);
  CHECK_EQ_INT(ab, 0x06010001);                         /* write only */
  CHECK_EQ_INT(wr(0x1017, 0, 1, 4), 0x06070010);        /* 4 bytes into a U16 */
  CHECK_EQ_INT(wr(0x1017, 0, 1, 1), 0x06070010);
  CHECK_EQ_INT(wr(0x6060, 0, 3, 1), 0x06090030);        /* mode 3 not supported */
  CHECK_EQ_INT(wr(0x605A, 0, 3, 2), 0x06090030);        /* quick stop option 3: no */
  CHECK_EQ_INT(wr(0x1003, 0, 1, 1), 0x06090030);        /* only 0 may be written */
  CHECK_EQ_INT(wr(0x6007, 0, 4, 2), 0x06090031);        /* value too high */
  CHECK_EQ_INT(wr(0x60C2, 2, (uint32_t)-7, 1), 0x06090032); /* too low */
  CHECK_EQ_INT(wr(0x1800, 2, 252, 1), 0x06090030);      /* RTR transmission: none */
  CHECK_EQ_INT(wr(0x1400, 2, 245, 1), 0x06090030);      /* reserved */
  CHECK_EQ_INT(wr(0x1800, 1, 0x00000185, 4), 0x06090030); /* RTR allowed: no */
  CHECK_EQ_INT(wr(0x1400, 1, 0x20000205, 4), 0x06090030); /* 29-bit */
  const co_frame* r = sdo(0xA0, 0x1000, 0, 0);          /* block upload */
  CHECK_EQ_INT(r->data[0], 0x80);
  CHECK_EQ_INT(le32(r->data + 4), 0x05040001);
  r = sdo(0xE0, 0x1000, 0, 0);                          /* ccs 7 */
  CHECK_EQ_INT(le32(r->data + 4), 0x05040001);
  r = sdo(0x60, 0, 0, 0);                               /* a segment, no transfer */
  CHECK_EQ_INT(le32(r->data + 4), 0x05040001);
  r = sdo(0x00, 0, 0, 0);
  CHECK_EQ_INT(le32(r->data + 4), 0x05040001);
  r = sdo(0x21, 0x1017, 0, 4);                          /* segmented, wrong size */
  CHECK_EQ_INT(le32(r->data + 4), 0x06070010);
  r = sdo(0x21, 0x2001, 0, 25);                         /* string too long */
  CHECK_EQ_INT(le32(r->data + 4), 0x06070012);
  r = sdo(0x80, 0x1000, 0, 0);                          /* client abort: no answer */
  CHECK(r == NULL);
  CHECK(N.k.sdo_aborts >= 20);
}

static void test_malformed(void) {
  boot(CO_AXIS_X);
  nmt(0x01, ID);
  uint32_t bad = N.k.rx_bad_dlc, unk = N.k.rx_unknown;
  int from = C.n;
  rx(0x605, 7, (uint8_t[]){0x40, 0x00, 0x10, 0, 0, 0, 0});  /* SDO of 7 bytes */
  CHECK_EQ_INT(count_id(0x585, from), 0);
  CHECK_EQ_INT(N.k.rx_bad_dlc, bad + 1);
  rx(0x123, 8, (uint8_t[]){1, 2, 3, 4, 5, 6, 7, 8});
  rx(0x606, 8, (uint8_t[]){0x40, 0x00, 0x10, 0, 0, 0, 0, 0}); /* node 6's SDO */
  CHECK_EQ_INT(N.k.rx_unknown, unk + 2);
  CHECK_EQ_INT(count_id(0x585, from), 0);
  CHECK_EQ_INT(rx(0x800, 0, NULL), 0);                  /* not an 11-bit id */
  CHECK_EQ_INT(rx(0x605, 9, (uint8_t[]){0x40, 0, 0x10, 0, 0, 0, 0, 0}), 0);
  CHECK_EQ_INT(co_node_rx(&N, NULL, T), 0);
  rx(0x080, 2, (uint8_t[]){1, 2});                      /* SYNC of 2 bytes */
  CHECK_EQ_INT(last()->id, 0x85);
  CHECK_EQ_INT(last()->data[0] | last()->data[1] << 8, 0x8240);
  rx(0x205, 1, (uint8_t[]){0x06});                      /* RPDO1 maps 2 bytes */
  CHECK_EQ_INT(last()->data[0] | last()->data[1] << 8, 0x8210);
  rx(0x205, 3, (uint8_t[]){0x06, 0, 0});
  CHECK_EQ_INT(last()->data[0] | last()->data[1] << 8, 0x8220);
  CHECK(SW_IS(SW_SOD));                                 /* neither was used */
  CHECK_EQ_INT(N.k.rpdo_bad, 2);
  /* fuzz: random frames on the node's own ids and everywhere; never a crash */
  srand(402);
  for (int i = 0; i < 200000; i++) {
    static const uint32_t ids[] = {0x000, 0x080, 0x085, 0x185, 0x205, 0x305, 0x405, 0x505,
                                   0x605, 0x705, 0x77F};
    co_frame f = {.id = rand() % 4 ? ids[rand() % 11] : (uint32_t)(rand() % 0x1000),
                  .dlc = (uint8_t)(rand() % 10)};
    for (int j = 0; j < 8; j++) f.data[j] = (uint8_t)rand();
    if (f.id == 0x000 && f.data[0] == 0x81 && rand() % 8) f.data[0] = 0x01;
    T += 100;
    co_node_rx(&N, &f, T);
    if (i % 10 == 0) co_node_tick(&N, T);
    C.n = 0;
  }
  CHECK(N.nmt == 0x05 || N.nmt == 0x04 || N.nmt == 0x7F);
  CHECK(N.drive.state <= CO402_FAULT);
  CHECK(N.k.rx_bad_dlc > 0 && N.k.rx_unknown > 0);
}

static void test_pdo_map(void) {
  boot(CO_AXIS_X);
  /* the defaults: RPDO1 = controlword, event-driven; TPDO1 = statusword + mode, SYNC */
  CHECK_EQ_INT(rdv(0x1400, 1), 0x205);
  CHECK_EQ_INT(rdv(0x1400, 2), 255);
  CHECK_EQ_INT(rdv(0x1600, 0), 1);
  CHECK_EQ_INT(rdv(0x1600, 1), 0x60400010);
  CHECK_EQ_INT(rdv(0x1800, 1), 0x40000185);
  CHECK_EQ_INT(rdv(0x1800, 2), 1);
  CHECK_EQ_INT(rdv(0x1A00, 1), 0x60410010);
  CHECK_EQ_INT(rdv(0x1A00, 2), 0x60610008);
  /* refused while valid */
  CHECK_EQ_INT(wr(0x1A00, 0, 0, 1), 0x06010000);
  CHECK_EQ_INT(wr(0x1A00, 1, 0x60640020, 4), 0x06010000);
  CHECK_EQ_INT(wr(0x1800, 1, 0x40000190, 4), 0x06090030); /* COB-ID change while valid */
  /* (1) invalid */
  CHECK_EQ_INT(wr(0x1800, 1, 0xC0000185, 4), 0);
  CHECK_EQ_INT(wr(0x1A00, 1, 0x60640020, 4), 0x06010000); /* sub 0 still 2 */
  CHECK_EQ_INT(wr(0x1A00, 0, 0, 1), 0);                   /* (2) */
  CHECK_EQ_INT(wr(0x1A00, 1, 0x10170010, 4), 0x06040041); /* 0x1017 not mappable */
  CHECK_EQ_INT(wr(0x1A00, 1, 0x60410020, 4), 0x06040041); /* wrong length */
  CHECK_EQ_INT(wr(0x1A00, 1, 0x55550008, 4), 0x06040041); /* no such object */
  CHECK_EQ_INT(wr(0x1A00, 1, 0x20030010, 4), 0x06040041); /* write-only in a TPDO */
  CHECK_EQ_INT(wr(0x1A00, 1, 0x60640020, 4), 0);          /* (3) position actual */
  CHECK_EQ_INT(wr(0x1A00, 2, 0x60410010, 4), 0);          /*     statusword */
  CHECK_EQ_INT(wr(0x1A00, 3, 0x606C0020, 4), 0);
  CHECK_EQ_INT(wr(0x1A00, 0, 9, 1), 0x06090031);          /* more than 8 entries */
  CHECK_EQ_INT(wr(0x1A00, 0, 3, 1), 0x06040042);          /* 80 bits > 64 */
  CHECK_EQ_INT(wr(0x1A00, 0, 4, 1), 0x06040041);          /* entry 4 is empty */
  CHECK_EQ_INT(wr(0x1A00, 0, 2, 1), 0);                   /* (4) */
  CHECK_EQ_INT(wr(0x1800, 1, 0x40000195, 4), 0);          /* (5) valid, a new COB-ID */
  CHECK_EQ_INT(rdv(0x1A00, 0), 2);
  nmt(0x01, ID);
  CHECK_EQ_INT(wr(0x6040, 0, 0x06, 2), 0);
  co402_set_actual(&N, -200, 0);
  int from = C.n;
  sync();
  CHECK_EQ_INT(count_id(0x185, from), 0);
  CHECK_EQ_INT(count_id(0x195, from), 1);
  const co_frame* t = &C.f[C.n - 1];
  for (int i = from; i < C.n; i++) if (C.f[i].id == 0x195) t = &C.f[i];
  CHECK_EQ_INT(t->dlc, 6);
  CHECK_EQ_INT((int32_t)le32(t->data), -200);
  CHECK_EQ_INT((t->data[4] | t->data[5] << 8) & 0x6F, 0x21);  /* Ready to switch on */
  /* RPDO: a read-only object cannot be received */
  CHECK_EQ_INT(wr(0x1401, 1, 0x80000305, 4), 0);
  CHECK_EQ_INT(wr(0x1601, 0, 0, 1), 0);
  CHECK_EQ_INT(wr(0x1601, 1, 0x60410010, 4), 0x06040041);
  CHECK_EQ_INT(wr(0x1601, 1, 0x607A0020, 4), 0);
  CHECK_EQ_INT(wr(0x1601, 2, 0x60600008, 4), 0);
  CHECK_EQ_INT(wr(0x1601, 0, 2, 1), 0);
  CHECK_EQ_INT(wr(0x1401, 1, 0x00000305, 4), 0);
  rx(0x305, 5, (uint8_t[]){0x10, 0x27, 0, 0, 9});        /* 10000 inc, CSV */
  CHECK_EQ_INT(rdv(0x607A, 0), 10000);
  CHECK_EQ_INT(rdv(0x6061, 0), 9);
  rx(0x305, 5, (uint8_t[]){0x20, 0x4E, 0, 0, 3});        /* mode 3: refused, counted */
  CHECK_EQ_INT(rdv(0x6061, 0), 9);
  CHECK_EQ_INT(N.k.rpdo_bad, 1);
}

static void test_pdo_sync(void) {
  boot(CO_AXIS_Z);
  nmt(0x01, ID);
  N.ideal_plant = 1;
  cw(0x06); cw(0x07); cw(0x0F);
  CHECK(SW_IS(SW_OP_ENABLED));
  uint8_t p1[4] = {0xE8, 0x03, 0, 0};                   /* 1000 inc */
  rx(0x405, 4, p1);                                     /* just before its SYNC */
  CHECK_EQ_INT(N.act_pos, 0);                           /* not yet applied */
  int from = C.n;
  T += 10000;
  sync();
  CHECK_EQ_INT(N.act_pos, 1000);
  CHECK_EQ_INT(count_id(0x185, from), 1);               /* TPDO1 every SYNC */
  CHECK_EQ_INT(count_id(0x285, from), 1);
  const co_frame* t2 = NULL;
  for (int i = from; i < C.n; i++) if (C.f[i].id == 0x285) t2 = &C.f[i];
  CHECK_EQ_INT((int32_t)le32(t2->data), 1000);          /* position actual at the SYNC */
  T += 10000;
  sync();                                               /* no new setpoint: held */
  CHECK_EQ_INT(N.act_pos, 1000);
  T += 200;
  rx(0x405, 4, (uint8_t[]){0xD0, 0x07, 0, 0});          /* just after a SYNC: 2000 */
  CHECK_EQ_INT(N.act_pos, 1000);
  T += 9800;
  sync();
  CHECK_EQ_INT(N.act_pos, 2000);
  rx(0x405, 4, (uint8_t[]){0xB8, 0x0B, 0, 0});          /* two before one SYNC */
  rx(0x405, 4, (uint8_t[]){0xA0, 0x0F, 0, 0});
  T += 10000;
  sync();
  CHECK_EQ_INT(N.act_pos, 4000);
  CHECK_EQ_INT(N.k.rpdo_overrun, 1);
  /* TPDO2 every 2nd SYNC */
  CHECK_EQ_INT(wr(0x1801, 2, 2, 1), 0);
  from = C.n;
  for (int i = 0; i < 6; i++) { T += 10000; sync(); }
  CHECK_EQ_INT(count_id(0x285, from), 3);
  CHECK_EQ_INT(count_id(0x185, from), 6);
  /* TPDO1 type 0: at SYNC only when changed */
  CHECK_EQ_INT(wr(0x1800, 2, 0, 1), 0);
  from = C.n;
  for (int i = 0; i < 3; i++) { T += 10000; sync(); }
  CHECK_EQ_INT(count_id(0x185, from), 0);               /* nothing changed: no event */
  cw(0x07);
  CHECK_EQ_INT(count_id(0x185, from), 0);               /* the change waits for SYNC */
  T += 10000;
  sync();
  CHECK_EQ_INT(count_id(0x185, from), 1);
  /* TPDO3 (error code, following error) event-driven once enabled */
  CHECK_EQ_INT(wr(0x1802, 1, 0x40000385, 4), 0);
  from = C.n;
  tick_to(T + 5000);
  CHECK_EQ_INT(count_id(0x385, from), 1);               /* first: sent */
  tick_to(T + 50000);
  CHECK_EQ_INT(count_id(0x385, from), 1);               /* unchanged: not again */
  CHECK_EQ_INT(wr(0x2003, 0, 0x5000, 2), 0);            /* a fault: error code changes */
  tick_to(T + 1000);
  CHECK_EQ_INT(count_id(0x385, from), 2);
  /* Pre-operational: no PDO */
  nmt(0x80, ID);
  from = C.n;
  T += 10000;
  sync();
  CHECK_EQ_INT(count_id(0x185, from) + count_id(0x285, from), 0);
  uint32_t ws = N.k.rx_wrong_state;
  rx(0x405, 4, p1);
  CHECK_EQ_INT(N.k.rx_wrong_state, ws + 1);
}

static void test_states(void) {
  boot(CO_AXIS_X);
  N.ideal_plant = 1;
  /* 0, 1: Not ready -> Switch on disabled by itself */
  CHECK(SW_IS(SW_SOD));
  CHECK_EQ_INT(rdv(0x6041, 0) & 0x0200, 0x0200);       /* remote */
  cw(0x07); CHECK(SW_IS(SW_SOD));                       /* switch on: not from here */
  cw(0x0F); CHECK(SW_IS(SW_SOD));
  cw(0x06); CHECK(SW_IS(SW_READY));                     /* 2 shutdown */
  cw(0x07); CHECK(SW_IS(SW_SWITCHED_ON));               /* 3 switch on */
  cw(0x0F); CHECK(SW_IS(SW_OP_ENABLED));                /* 4 enable operation */
  CHECK_EQ_INT(rdv(0x6041, 0) & 0x1000, 0x1000);       /* CSP: follows the command */
  cw(0x07); CHECK(SW_IS(SW_SWITCHED_ON));               /* 5 disable operation */
  cw(0x06); CHECK(SW_IS(SW_READY));                     /* 6 shutdown */
  cw(0x00); CHECK(SW_IS(SW_SOD));                       /* 7 disable voltage */
  cw(0x06); cw(0x02); CHECK(SW_IS(SW_SOD));             /* 7 quick stop */
  cw(0x06); cw(0x0F); CHECK(SW_IS(SW_OP_ENABLED));      /* 3 + 4 from Ready */
  cw(0x06); CHECK(SW_IS(SW_READY));                     /* 8 shutdown */
  cw(0x07); cw(0x0F); cw(0x00); CHECK(SW_IS(SW_SOD));   /* 9 disable voltage */
  cw(0x06); cw(0x07); cw(0x00); CHECK(SW_IS(SW_SOD));   /* 10 disable voltage */
  cw(0x06); cw(0x07); cw(0x02); CHECK(SW_IS(SW_SOD));   /* 10 quick stop */
  /* 11 quick stop, 12 disable voltage */
  cw(0x06); cw(0x07); cw(0x0F);
  N.drive.demand_vel = 1000000;                         /* moving at 0.1 m/s */
  cw(0x0B);                                             /* quick stop: 0b1011 */
  CHECK(SW_IS(SW_QUICK_STOP));
  CHECK_EQ_INT(rdv(0x6041, 0) & 0x20, 0);               /* bit 5 low: quick stop */
  cw(0x0F); CHECK(SW_IS(SW_QUICK_STOP));                /* option 2: no way back */
  cw(0x00); CHECK(SW_IS(SW_SOD));                       /* 12 */
  /* 12 by itself when the ramp ends (option 2): 1e6 inc/s at 5e7 inc/s^2 = 20 ms */
  cw(0x06); cw(0x07); cw(0x0F);
  N.drive.demand_vel = 1000000;
  cw(0x02);
  uint64_t t0 = T;
  tick_to(t0 + 19000);
  CHECK(SW_IS(SW_QUICK_STOP));
  tick_to(t0 + 21000);
  CHECK(SW_IS(SW_SOD));
  CHECK_NEAR(N.drive.demand_pos, 10000, 1);             /* v^2 / 2a = 1e12 / 1e8 */
  /* 16: option 6 stays in Quick stop active; enable operation returns */
  CHECK_EQ_INT(wr(0x605A, 0, 6, 2), 0);
  cw(0x06); cw(0x07); cw(0x0F);
  N.drive.demand_vel = 1000000;
  cw(0x02);
  tick_to(T + 30000);
  CHECK(SW_IS(SW_QUICK_STOP));
  CHECK_EQ_INT(rdv(0x6041, 0) & 0x0400, 0x0400);       /* target reached: stopped */
  cw(0x0F); CHECK(SW_IS(SW_OP_ENABLED));                /* 16 */
  /* 13, 14: a fault in Operation enabled ramps (0x605E = 2), then Fault */
  N.drive.demand_vel = 1000000;
  int from = C.n;
  CHECK_EQ_INT(wr(0x2003, 0, 0x5530, 2), 0);
  CHECK(SW_IS(SW_FAULT_REACTION));
  CHECK_EQ_INT(rdv(0x603F, 0), 0x5530);
  CHECK_EQ_INT(count_id(0x85, from), 1);
  cw(0x0F); cw(0x06); CHECK(SW_IS(SW_FAULT_REACTION)); /* no command in reaction */
  tick_to(T + 25000);
  CHECK(SW_IS(SW_FAULT));                               /* 14 */
  cw(0x06); CHECK(SW_IS(SW_FAULT));
  /* 15: fault reset on the rising edge of bit 7 only */
  from = C.n;
  cw(0x80); CHECK(SW_IS(SW_SOD));
  const co_frame* e = last_of(0x85, from);              /* EMCY error reset: 0x0000 */
  CHECK(e != NULL);
  if (e) CHECK_EQ_INT(e->data[0] | e->data[1] << 8, 0x0000);
  CHECK_EQ_INT(rdv(0x1001, 0), 0);
  CHECK_EQ_INT(rdv(0x603F, 0), 0);
  cw(0x00);
  CHECK_EQ_INT(wr(0x2003, 0, 0x5530, 2), 0);            /* a fault in Switch on disabled */
  CHECK(SW_IS(SW_FAULT));                               /* 13 + 14 at once: nothing moves */
  cw(0x86); CHECK(SW_IS(SW_SOD));                       /* edge: reset, the rest ignored */
  CHECK_EQ_INT(wr(0x2003, 0, 0x5530, 2), 0);
  cw(0x86); CHECK(SW_IS(SW_FAULT));                     /* bit 7 held: no new edge */
  cw(0x06); cw(0x80); CHECK(SW_IS(SW_SOD));
  /* 0x6060 / 0x6061 */
  CHECK_EQ_INT(wr(0x6060, 0, 9, 1), 0);
  CHECK_EQ_INT(rdv(0x6061, 0), 9);
  CHECK_EQ_INT(rdv(0x6502, 0), 0x180);                  /* CSP bit 7, CSV bit 8 */
}

static void test_following(void) {
  boot(CO_AXIS_Y);
  nmt(0x01, ID);
  cw(0x06); cw(0x07); cw(0x0F);
  CHECK_EQ_INT(rdv(0x6065, 0), 1000);                   /* 0.1 mm */
  CHECK_EQ_INT(rdv(0x6066, 0), 10);                     /* 10 ms */
  CHECK_EQ_INT(wr(0x607A, 0, 5000, 4), 0);
  sync();
  co402_set_actual(&N, 4000, 0);                        /* exactly the window: fine */
  tick_to(T + 50000);
  CHECK(SW_IS(SW_OP_ENABLED));
  int from = C.n;
  co402_set_actual(&N, 3999, 0);                        /* beyond it */
  uint64_t t0 = T;
  tick_to(t0 + 1000);
  tick_to(t0 + 10000);
  CHECK(SW_IS(SW_OP_ENABLED));                          /* not longer than 10 ms yet */
  co402_set_actual(&N, 4500, 0);                        /* back inside: timer restarts */
  tick_to(T + 1000);
  co402_set_actual(&N, 3000, 0);
  t0 = T;
  tick_to(t0 + 10000);
  CHECK(SW_IS(SW_OP_ENABLED));
  tick_to(t0 + 12000);
  CHECK(!SW_IS(SW_OP_ENABLED));
  CHECK(SW_IS(SW_FAULT_REACTION) || SW_IS(SW_FAULT));
  CHECK_EQ_INT(rdv(0x6041, 0) & 0x2000, 0x2000);       /* CSP bit 13: following error */
  CHECK_EQ_INT(count_id(0x85, from), 1);
  const co_frame* e = NULL;
  for (int i = from; i < C.n; i++) if (C.f[i].id == 0x85) e = &C.f[i];
  CHECK_EQ_INT(e->data[0] | e->data[1] << 8, 0x8611);
  CHECK_EQ_INT(e->data[2] & 0x21, 0x21);                /* generic + device profile */
  CHECK_EQ_INT(rdv(0x603F, 0), 0x8611);
  CHECK_EQ_INT((int32_t)rdv(0x60F4, 0), 2000);
  tick_to(T + 100000);
  CHECK(SW_IS(SW_FAULT));
  cw(0x00); cw(0x80);
  CHECK(SW_IS(SW_SOD));
  CHECK_EQ_INT(rdv(0x6041, 0) & 0x2000, 0);
  /* 0xFFFFFFFF: no following error monitoring */
  CHECK_EQ_INT(wr(0x6065, 0, 0xFFFFFFFFu, 4), 0);
  cw(0x06); cw(0x07); cw(0x0F);
  co402_set_actual(&N, -9000000, 0);
  tick_to(T + 100000);
  CHECK(SW_IS(SW_OP_ENABLED));
}

static void test_sync_loss(void) {
  boot(CO_AXIS_X);
  N.ideal_plant = 1;
  CHECK_EQ_INT(wr(0x1006, 0, 10000, 4), 0);             /* 10 ms */
  nmt(0x01, ID);
  cw(0x06); cw(0x07); cw(0x0F);
  tick_to(T + 200000);                                  /* no SYNC yet: not monitored */
  CHECK(SW_IS(SW_OP_ENABLED));
  for (int i = 1; i <= 10; i++) {                      /* 1e6 inc/s */
    tick_to(T + 10000);
    CHECK_EQ_INT(wr(0x607A, 0, (uint32_t)(i * 10000), 4), 0);
    sync();
  }
  CHECK_EQ_INT((int32_t)rdv(0x606C, 0), 1000000);
  int from = C.n;
  uint64_t t0 = T;
  tick_to(t0 + 30000);
  CHECK_EQ_INT(count_id(0x85, from), 0);                /* 3 periods: tolerated */
  CHECK(SW_IS(SW_OP_ENABLED));
  tick_to(t0 + 31000);
  CHECK_EQ_INT(count_id(0x85, from), 1);
  const co_frame* e = NULL;
  for (int i = from; i < C.n; i++) if (C.f[i].id == 0x85) e = &C.f[i];
  CHECK_EQ_INT(e->data[0] | e->data[1] << 8, 0x8100);
  CHECK_EQ_INT(e->data[3], 1);
  CHECK(SW_IS(SW_QUICK_STOP));
  CHECK(N.retract);
  CHECK_EQ_INT(rdv(0x6041, 0) & 0x80, 0x80);            /* warning */
  tick_to(T + 100000);
  CHECK(SW_IS(SW_SOD));                                 /* ramp done: option 2 */
  cw(0x06);                                             /* the master takes over */
  CHECK(!N.retract);
  /* 0x6007 = 1: fault instead */
  CHECK_EQ_INT(wr(0x6007, 0, 1, 2), 0);
  cw(0x07); cw(0x0F);
  for (int i = 0; i < 3; i++) { tick_to(T + 10000); sync(); }
  tick_to(T + 40000);
  CHECK(SW_IS(SW_FAULT));
  CHECK_EQ_INT(rdv(0x603F, 0), 0x8100);
}

static void test_spindle(void) {
  boot(CO_AXIS_SPINDLE);
  N.ideal_plant = 1;
  CHECK_EQ_INT(rdv(0x6061, 0), 9);                      /* CSV */
  CHECK_EQ_INT(rdv(0x2002, 0), 65536);                  /* inc/rev */
  CHECK_EQ_INT(rdv(0x2000, 0), 3);
  nmt(0x01, ID);
  cw(0x06); cw(0x07); cw(0x0F);
  /* 3000 rpm = 50 rev/s = 3 276 800 inc/s through RPDO4 (SYNC) */
  rx(0x505, 4, (uint8_t[]){0x00, 0x00, 0x32, 0x00});
  CHECK_EQ_INT(N.act_vel, 0);
  sync();
  CHECK_EQ_INT((int32_t)rdv(0x606C, 0), 3276800);
  int32_t p0 = N.act_pos;
  sync();                                               /* 10 ms at 50 rev/s = 0.5 rev */
  CHECK_EQ_INT(N.act_pos - p0, 32768);
  CHECK_EQ_INT(wr(0x6085, 0, 32768000, 4), 0);          /* 500 rev/s^2: 100 ms to stop */
  cw(0x02);
  CHECK(SW_IS(SW_QUICK_STOP));
  uint64_t t0 = T;
  tick_to(t0 + 50000);
  CHECK_NEAR((int32_t)rdv(0x606C, 0), 1638400, 2);      /* half speed at half time */
  tick_to(t0 + 101000);
  CHECK(SW_IS(SW_SOD));
  CHECK_EQ_INT((int32_t)rdv(0x606C, 0), 0);
}

static void test_table(void) {  /* the one table is sorted and unique (binary search) */
  for (int i = 1; i < CO_OD_N; i++)
    CHECK(((uint32_t)co_od[i].index << 8 | co_od[i].sub) > ((uint32_t)co_od[i - 1].index << 8 | co_od[i - 1].sub));
  for (int i = 0; i < CO_OD_N; i++) CHECK_EQ_INT(co_od_find(co_od[i].index, co_od[i].sub), i);
  co_node n;
  CHECK_EQ_INT(co_node_init(&n, 0, CO_AXIS_X, NULL, NULL, 0), -1);
  CHECK_EQ_INT(co_node_init(&n, 128, CO_AXIS_X, NULL, NULL, 0), -1);
}

/* The drive clock (co_node_set_drive_time): the following-error time-out and the stop
 * ramps run on the servo's time, not on the bus's. */
static void test_drive_clock(void) {
  boot(CO_AXIS_Y);
  co_node_set_drive_time(&N, 0);
  nmt(0x01, ID);
  cw(0x06); cw(0x07); cw(0x0F);
  CHECK_EQ_INT(wr(0x607A, 0, 5000, 4), 0);
  sync();
  co402_set_actual(&N, 0, 0);                           /* 5000 inc behind: beyond 1000 */
  tick_to(T + 1000);                                    /* starts the time-out */
  tick_to(T + 1000000);                                 /* 1 s of bus time, drive time 0 */
  CHECK(SW_IS(SW_OP_ENABLED));
  co_node_set_drive_time(&N, 9000);
  tick_to(T + 1000);
  CHECK(SW_IS(SW_OP_ENABLED));                          /* 9 ms of drive time: not yet */
  co_node_set_drive_time(&N, 11000);
  tick_to(T + 1000);
  CHECK(SW_IS(SW_FAULT_REACTION) || SW_IS(SW_FAULT));   /* > 10 ms: fault */
  /* a quick stop ramp on the drive clock: p(t) = p0 + v0 t - a t^2 / 2 */
  boot(CO_AXIS_Y);
  N.ideal_plant = 1;
  co_node_set_drive_time(&N, 0);
  nmt(0x01, ID);
  CHECK_EQ_INT(wr(0x60C2, 1, 10, 1), 0);                /* 10 ms period */
  cw(0x06); cw(0x07); cw(0x0F);
  CHECK_EQ_INT(wr(0x607A, 0, 10000, 4), 0);
  sync();                                               /* demand 10000, v = 1e6 inc/s */
  CHECK_EQ_INT(N.drive.demand_vel, 1000000);
  CHECK_EQ_INT(wr(0x6085, 0, 100000000, 4), 0);        /* a = 1e8 inc/s^2: 10 ms to stop */
  co_node_set_drive_time(&N, 100000);
  cw(0x0B);                                             /* quick stop at drive time 0.1 s */
  co_node_set_drive_time(&N, 104000);                   /* t = 4 ms */
  tick_to(T + 500000);                                  /* bus time does not move it */
  double t = 4e-3, expect = 10000 + 1e6 * t - 1e8 * t * t / 2;
  CHECK_EQ_INT(N.drive.demand_pos, (int32_t)lrint(expect));
  co_node_set_drive_time(&N, 120000);                   /* past the stop: 5000 inc on */
  tick_to(T + 1000);
  CHECK_EQ_INT(N.drive.demand_pos, 10000 + 5000);
  CHECK_EQ_INT(N.drive.demand_vel, 0);
}

/* With a period quantum (the simulator's step, 100 us here) 0x60C2 takes only whole
 * non-zero multiples of it. */
static void test_period_quantum(void) {
  boot(CO_AXIS_X);
  N.period_quantum_s = 100e-6;
  CHECK_EQ_INT(wr(0x60C2, 1, 2, 1), 0);                 /* 2 ms */
  CHECK_EQ_INT(wr(0x60C2, 2, (uint8_t)-4, 1), 0);       /* 200 us */
  CHECK_EQ_INT(wr(0x60C2, 1, 15, 1), 0);                /* 1.5 ms */
  CHECK_EQ_INT(wr(0x60C2, 2, (uint8_t)-5, 1), CO_ABORT_VALUE); /* 150 us */
  CHECK_EQ_INT(wr(0x60C2, 1, 0, 1), CO_ABORT_VALUE);    /* none */
  CHECK_EQ_INT(wr(0x60C2, 1, 1, 1), 0);                 /* 100 us: the quantum itself */
  CHECK_EQ_INT(wr(0x60C2, 2, (uint8_t)-5, 1), CO_ABORT_VALUE); /* 10 us */
  CHECK_EQ_INT(rdv(0x60C2, 2), (uint8_t)-4);           /* the refused writes left it */
  CHECK(fabs(co402_period_s(&N) - 100e-6) < 1e-12);
  N.period_quantum_s = 0;                               /* no quantum: anything */
  CHECK_EQ_INT(wr(0x60C2, 2, (uint8_t)-6, 1), 0);
}

int main(int argc, char** argv) {
  static const struct { const char* name; void (*fn)(void); } cases[] = {
      {"nmt", test_nmt},           {"heartbeat", test_heartbeat}, {"sdo", test_sdo},
      {"aborts", test_aborts},     {"malformed", test_malformed}, {"pdo_map", test_pdo_map},
      {"pdo_sync", test_pdo_sync}, {"states", test_states},       {"following", test_following},
      {"sync_loss", test_sync_loss}, {"spindle", test_spindle},   {"table", test_table},
      {"drive_clock", test_drive_clock}, {"period_quantum", test_period_quantum},
  };
  int ran = 0;
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
    if (argc < 2 || !strcmp(argv[1], cases[i].name)) { cases[i].fn(); ran++; }
  if (!ran) { fprintf(stderr, "no such case\n"); return 2; }
  return check_status();
}
