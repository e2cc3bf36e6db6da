/*
 * pdo.c -- 4 RPDOs and 4 TPDOs (CiA 301 7.2.2): communication parameters 0x1400-0x1403 /
 * 0x1800-0x1803, mapping parameters 0x1600-0x1603 / 0x1A00-0x1A03.
 *
 * Transmission types: RPDO 0-240 synchronous (the last one received before a SYNC is
 * applied at that SYNC; a second one before the same SYNC overwrites it, counted), 254/255
 * applied on reception.  TPDO 0 (at SYNC when its data changed), 1-240 (every n-th SYNC),
 * 254/255 (on change, no sooner than the inhibit time 0x18xx:3 (100 us), and every event
 * timer 0x18xx:5 (ms) when non-zero).  252/253 (RTR) and 241-251 are refused (0x06090030):
 * no RTR.  The SYNC start value (sub 6) is stored but the SYNC has no counter.
 *
 * Changing a mapping, the CiA 301 procedure: (1) make the PDO invalid (COB-ID bit 31),
 * (2) write 0 to the mapping's sub 0, (3) write the entries, (4) write the number of
 * entries to sub 0, (5) make the PDO valid again.  Refused: a COB-ID change while valid,
 * 29-bit ids, a TPDO with RTR allowed (bit 30 = 0): 0x06090030; an entry or sub 0 written
 * while the PDO is valid, or an entry while sub 0 != 0: 0x06010000; an object that cannot
 * be mapped (missing, not mappable, wrong length, not writable for an RPDO): 0x06040041;
 * more than 64 bits: 0x06040042.  Only whole objects are mapped (no dummy entries).
 * PDOs are received and sent in Operational only.  An RPDO shorter or longer than its
 * mapping is not used, counted, and answered by EMCY 0x8210 / 0x8220.
 */
#include <string.h>

#include "co.h"

#define RCOM(k) (CO_RPDO1_COBID + 3 * (k))
#define RTT(k) (CO_RPDO1_TT + 3 * (k))
#define TCOM(k) (CO_TPDO1_COBID + 6 * (k))
#define TTT(k) (CO_TPDO1_TT + 6 * (k))
#define TINH(k) (CO_TPDO1_INHIBIT + 6 * (k))
#define TEVT(k) (CO_TPDO1_EVENT + 6 * (k))
#define RMAP(k) (CO_RPDO1_MAPN + 9 * (k))
#define TMAP(k) (CO_TPDO1_MAPN + 9 * (k))
_Static_assert(CO_RPDO4_TT == CO_RPDO1_TT + 9, "RPDO rows");
_Static_assert(CO_TPDO4_EVENT == CO_TPDO1_EVENT + 18, "TPDO rows");
_Static_assert(CO_RPDO4_MAP8 == CO_RPDO1_MAPN + 35, "RPDO map rows");
_Static_assert(CO_TPDO4_MAP8 == CO_TPDO1_MAPN + 35, "TPDO map rows");

/* The row an entry maps, -1 when it cannot be mapped in an RPDO (rx) / a TPDO. */
static int map_row(uint32_t entry, int rx) {
  int row = co_od_find((uint16_t)(entry >> 16), (uint8_t)(entry >> 8));
  if (row < 0) return -1;
  const co_od_entry* e = &co_od[row];
  int size = e->type == CO_T_VSTR ? 0 : co_od_size(row, NULL);
  if (!e->pdo || size == 0 || (entry & 0xFF) != (uint32_t)size * 8) return -1;
  if (rx && !(e->access == CO_A_RW || e->access == CO_A_WO)) return -1;
  if (!rx && e->access == CO_A_WO) return -1;
  return row;
}

/* The mapped length in bytes of the mapping at row `mapn`, -1 if invalid. */
static int map_len(const co_node* n, int mapn, int rx) {
  int len = 0;
  for (uint32_t i = 1; i <= co_u(n, mapn); i++) {
    uint32_t e = co_u(n, mapn + (int)i);
    if (map_row(e, rx) < 0) return -1;
    len += (int)(e & 0xFF) / 8;
  }
  return len;
}

static int valid(const co_node* n, int com) { return !(co_u(n, com) & 0x80000000u); }

uint32_t co_pdo_check_write(co_node* n, int row, uint32_t v) {
  for (int k = 0; k < 4; k++) {
    for (int rx = 1; rx >= 0; rx--) {
      int com = rx ? RCOM(k) : TCOM(k), tt = rx ? RTT(k) : TTT(k), mapn = rx ? RMAP(k) : TMAP(k);
      if (row == com) {
        uint32_t cur = co_u(n, com);
        if (v & 0x20000000u) return CO_ABORT_VALUE;           /* 29-bit */
        if (v & 0x1FFFF800u) return CO_ABORT_VALUE;
        if (!rx && !(v & 0x40000000u)) return CO_ABORT_VALUE; /* RTR: none */
        int now = !(cur & 0x80000000u), next = !(v & 0x80000000u);
        if (now && next && (v & 0x7FF) != (cur & 0x7FF)) return CO_ABORT_VALUE;
        if (next && (v & 0x7FF) == 0) return CO_ABORT_VALUE;
        if (next && map_len(n, mapn, rx) < 0) return CO_ABORT_VALUE;
        return 0;
      }
      if (row == tt) return (v <= 240 || v == 254 || v == 255) ? 0 : CO_ABORT_VALUE;
      if (!rx && row == TINH(k)) return valid(n, com) ? CO_ABORT_VALUE : 0;
      if (row == mapn) {
        if (valid(n, com)) return CO_ABORT_UNSUPPORTED;
        int bits = 0;
        for (uint32_t i = 1; i <= v; i++) {
          uint32_t e = co_u(n, mapn + (int)i);
          if (map_row(e, rx) < 0) return CO_ABORT_NO_MAP;
          bits += (int)(e & 0xFF);
        }
        return bits > 64 ? CO_ABORT_MAP_LEN : 0;
      }
      if (row > mapn && row <= mapn + 8) {
        if (valid(n, com) || co_u(n, mapn) != 0) return CO_ABORT_UNSUPPORTED;
        if (v != 0 && map_row(v, rx) < 0) return CO_ABORT_NO_MAP;
        return 0;
      }
    }
  }
  return 0;
}

static void apply(co_node* n, int k, const uint8_t* data) {
  int mapn = RMAP(k), off = 0;
  for (uint32_t i = 1; i <= co_u(n, mapn); i++) {
    uint32_t e = co_u(n, mapn + (int)i);
    int row = map_row(e, 1), size = (int)(e & 0xFF) / 8;
    if (row >= 0 && co_od_write(n, row, data + off, size, 0)) n->k.rpdo_bad++;
    off += size;
  }
  n->k.rpdo++;
}

int co_pdo_rx(co_node* n, const co_frame* f) {
  for (int k = 0; k < 4; k++) {
    uint32_t cob = co_u(n, RCOM(k));
    if ((cob & 0x80000000u) || (cob & 0x7FF) != f->id) continue;
    if (n->nmt != CO_NMT_OPERATIONAL) { n->k.rx_wrong_state++; return 0; }
    int len = map_len(n, RMAP(k), 1);
    if (len < 0 || f->dlc != len) {
      n->k.rpdo_bad++;
      n->k.rx_bad_dlc++;
      co_emcy_raise(n, f->dlc < len ? CO_EC_PDO_LEN : CO_EC_PDO_LEN_HIGH, CO_ERR_COMM, NULL);
      return 0;
    }
    uint32_t tt = co_u(n, RTT(k));
    if (tt <= 240) {
      if (n->rpdo[k].pending) n->k.rpdo_overrun++;
      memcpy(n->rpdo[k].buf, f->data, (size_t)len);
      n->rpdo[k].len = (uint8_t)len;
      n->rpdo[k].pending = 1;
    } else {
      apply(n, k, f->data);
    }
    return 1;
  }
  return -1;                    /* not an RPDO of ours */
}

void co_pdo_apply_sync_rpdos(co_node* n) {
  if (n->nmt != CO_NMT_OPERATIONAL) return;
  for (int k = 0; k < 4; k++) {
    if (!n->rpdo[k].pending) continue;
    n->rpdo[k].pending = 0;
    if (valid(n, RCOM(k)) && co_u(n, RTT(k)) <= 240 && map_len(n, RMAP(k), 1) == n->rpdo[k].len)
      apply(n, k, n->rpdo[k].buf);
  }
}

static int build(const co_node* n, int k, uint8_t* out) {
  int mapn = TMAP(k), off = 0;
  for (uint32_t i = 1; i <= co_u(n, mapn); i++) {
    uint32_t e = co_u(n, mapn + (int)i);
    int row = map_row(e, 0);
    if (row < 0 || off + (int)(e & 0xFF) / 8 > 8) return -1;
    off += co_od_read(n, row, out + off, 8 - off);
  }
  return off;
}

static void send_tpdo(co_node* n, int k, const uint8_t* data, int len) {
  co_node_send(n, co_u(n, TCOM(k)) & 0x7FF, (uint8_t)len, data);
  co_pdo_rt* t = &n->tpdo[k];
  memcpy(t->last, data, (size_t)len);
  t->last_len = (uint8_t)len;
  t->t_last_us = n->now_us;
  t->sent = 1;
}

void co_pdo_send_sync_tpdos(co_node* n) {
  if (n->nmt != CO_NMT_OPERATIONAL) return;
  for (int k = 0; k < 4; k++) {
    uint32_t tt = co_u(n, TTT(k));
    if (!valid(n, TCOM(k)) || tt > 240) continue;
    uint8_t d[8];
    int len = build(n, k, d);
    if (len < 0) continue;
    co_pdo_rt* t = &n->tpdo[k];
    if (tt == 0) {
      if (!t->sent || len != t->last_len || memcmp(d, t->last, (size_t)len)) send_tpdo(n, k, d, len);
    } else if (++t->syncs >= tt) {
      t->syncs = 0;
      send_tpdo(n, k, d, len);
    }
  }
}

void co_pdo_tick(co_node* n) {
  if (n->nmt != CO_NMT_OPERATIONAL) return;
  for (int k = 0; k < 4; k++) {
    uint32_t tt = co_u(n, TTT(k));
    if (!valid(n, TCOM(k)) || tt < 254) continue;
    uint8_t d[8];
    int len = build(n, k, d);
    if (len < 0) continue;
    co_pdo_rt* t = &n->tpdo[k];
    uint64_t since = n->now_us - t->t_last_us;
    int changed = !t->sent || len != t->last_len || memcmp(d, t->last, (size_t)len);
    uint32_t evt = co_u(n, TEVT(k));
    if ((changed && (!t->sent || since >= co_u(n, TINH(k)) * 100ull)) ||
        (evt && since >= evt * 1000ull))
      send_tpdo(n, k, d, len);
  }
}
