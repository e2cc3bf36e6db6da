/*
 * nmt.c -- NMT slave (CiA 301 7.2.8): Initialisation -> boot-up message -> Pre-operational;
 * Start (0x01), Stop (0x02), Enter pre-operational (0x80), Reset node (0x81: application
 * and communication objects to their defaults), Reset communication (0x82: 0x1000-0x1FFF).
 * An NMT frame is COB-ID 0x000, DLC 2: command, node id (0: all nodes).
 */
#include <string.h>

#include "co.h"

void co_nmt_boot(co_node* n, int reset_app) {
  n->nmt = CO_NMT_INIT;
  if (reset_app) {
    co_od_defaults(n, 0x2000, 0xFFFF);
    co_node_app_defaults(n);
    co402_init(n);
    n->retract = 0;
  }
  co_od_defaults(n, 0x1000, 0x1FFF);
  memset(&n->sdo, 0, sizeof n->sdo);
  memset(n->rpdo, 0, sizeof n->rpdo);
  memset(n->tpdo, 0, sizeof n->tpdo);
  memset(&n->hb, 0, sizeof n->hb);
  n->emcy_sent = 0;
  co_set(n, CO_STATUSWORD, co402_statusword(n));
  const uint8_t boot = 0x00;
  co_node_send(n, 0x700u + n->id, 1, &boot);     /* boot-up: the heartbeat's state 0 */
  n->nmt = CO_NMT_PREOP;
  co_hb_restart(n);
}

int co_nmt_rx(co_node* n, const co_frame* f) {
  if (f->dlc != 2) { n->k.rx_bad_dlc++; return 0; }
  uint8_t cmd = f->data[0], to = f->data[1];
  if (to != 0 && to != n->id) return 0;          /* for another node: not ours, not bad */
  switch (cmd) {
    case 0x01: n->nmt = CO_NMT_OPERATIONAL; break;
    case 0x02:
      if (n->nmt != CO_NMT_STOPPED) co402_abort_connection(n, CO_EC_COMM);
      n->nmt = CO_NMT_STOPPED;
      n->sdo.active = 0;
      break;
    case 0x80: n->nmt = CO_NMT_PREOP; break;
    case 0x81: co_nmt_boot(n, 1); break;
    case 0x82:
      co402_abort_connection(n, CO_EC_COMM);
      co_nmt_boot(n, 0);
      break;
    default: n->k.rx_unknown++; return 0;
  }
  n->k.nmt++;
  return 1;
}
