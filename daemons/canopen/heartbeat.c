/*
 * heartbeat.c -- error control without RTR (CiA 301 7.2.8.3.2; node guarding needs RTR,
 * which socketcand does not relay, so there is none):
 *   producer  0x1017 (ms, 0 off): 0x700 + id, one byte, the NMT state (0x04 stopped,
 *             0x05 operational, 0x7F pre-operational; the boot-up message is 0x00);
 *   consumer  0x1016 sub 1 = node id << 16 | time ms (0 off): monitoring starts with the
 *             first heartbeat received from that node; none for longer than the time
 *             -> EMCY 0x8130, the abort connection reaction (0x6007), retract;
 *   SYNC      0x1006 (us, 0 off): once a SYNC has been received in Operational, none for
 *             longer than 3 periods -> EMCY 0x8100 (msef[0] = 1), 0x6007's reaction,
 *             retract.  (3 periods: the master's SYNC thread may jitter by a period.)
 * The loss is reported once; it re-arms when the heartbeat (SYNC) comes back.
 */
#include "co.h"

void co_hb_restart(co_node* n) {
  uint32_t ms = co_u(n, CO_HB_PROD);
  n->hb.next_tx_us = n->now_us + (uint64_t)ms * 1000u;
}

static uint8_t cons_node(const co_node* n) { return (uint8_t)((co_u(n, CO_HB_CONS1) >> 16) & 0x7F); }
static uint32_t cons_ms(const co_node* n) { return co_u(n, CO_HB_CONS1) & 0xFFFFu; }

int co_hb_rx(co_node* n, const co_frame* f) {
  uint8_t from = (uint8_t)(f->id - 0x700u);
  if (from == 0 || from != cons_node(n) || cons_ms(n) == 0) return 0;
  if (f->dlc != 1) { n->k.rx_bad_dlc++; return 0; }
  n->hb.cons_seen = 1;
  n->hb.cons_lost = 0;
  n->hb.cons_last_us = n->now_us;
  n->hb.cons_state = f->data[0];
  n->k.hb_rx++;
  return 1;
}

void co_hb_sync_seen(co_node* n) {
  if (n->nmt != CO_NMT_OPERATIONAL) return;
  n->hb.sync_seen = 1;
  n->hb.sync_lost = 0;
  n->hb.sync_last_us = n->now_us;
}

void co_hb_tick(co_node* n) {
  uint32_t ms = co_u(n, CO_HB_PROD);
  if (ms && n->now_us >= n->hb.next_tx_us) {
    uint8_t st = (uint8_t)n->nmt;
    co_node_send(n, 0x700u + n->id, 1, &st);
    n->hb.next_tx_us += (uint64_t)ms * 1000u;
    if (n->hb.next_tx_us <= n->now_us) n->hb.next_tx_us = n->now_us + (uint64_t)ms * 1000u;
  }
  if (cons_ms(n) && n->hb.cons_seen && !n->hb.cons_lost &&
      n->now_us - n->hb.cons_last_us > (uint64_t)cons_ms(n) * 1000u) {
    n->hb.cons_lost = 1;
    uint8_t msef[5] = {cons_node(n), 0, 0, 0, 0};
    co_emcy_raise(n, CO_EC_HEARTBEAT, CO_ERR_COMM, msef);
    co402_abort_connection(n, CO_EC_HEARTBEAT);
  }
  uint32_t period = co_u(n, CO_COMM_CYCLE);
  if (period && n->hb.sync_seen && !n->hb.sync_lost && n->nmt == CO_NMT_OPERATIONAL &&
      n->now_us - n->hb.sync_last_us > 3ull * period) {
    n->hb.sync_lost = 1;
    uint8_t msef[5] = {1, 0, 0, 0, 0};
    co_emcy_raise(n, CO_EC_COMM, CO_ERR_COMM, msef);
    co402_abort_connection(n, CO_EC_COMM);
  }
}
