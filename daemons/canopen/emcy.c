/*
 * emcy.c -- the EMCY producer (CiA 301 7.2.7): COB-ID 0x1014 (0x80 + id; bit 31 set:
 * no EMCY), 8 bytes: error code (little-endian), error register 0x1001, 5 bytes of
 * manufacturer-specific error field.  Every error raised is also pushed into the
 * pre-defined error field 0x1003 (newest in sub 1, 4 kept) and sets its error register
 * bits plus bit 0 (generic).  Clearing (a fault reset) zeroes the register and sends the
 * "error reset" EMCY, code 0x0000.  Sent in Pre-operational and Operational only.  The
 * inhibit time 0x1015 is stored but not applied (no queue): every EMCY goes out.
 */
#include <string.h>

#include "co.h"

static void send_emcy(co_node* n, uint16_t code, const uint8_t msef[5]) {
  uint32_t cob = co_u(n, CO_EMCY_COBID);
  if (cob & 0x80000000u) return;
  if (n->nmt != CO_NMT_PREOP && n->nmt != CO_NMT_OPERATIONAL) return;
  uint8_t b[8] = {(uint8_t)code, (uint8_t)(code >> 8), (uint8_t)co_u(n, CO_ERROR_REGISTER), 0, 0, 0, 0, 0};
  if (msef) memcpy(b + 3, msef, 5);
  co_node_send(n, cob & 0x7FFu, 8, b);
  n->k.emcy++;
}

void co_emcy_raise(co_node* n, uint16_t code, uint8_t reg_bits, const uint8_t msef[5]) {
  co_set(n, CO_ERROR_REGISTER, co_u(n, CO_ERROR_REGISTER) | reg_bits | CO_ERR_GENERIC);
  for (int i = 3; i > 0; i--) co_set(n, CO_ERRHIST1 + i, co_u(n, CO_ERRHIST1 + i - 1));
  uint32_t info = msef ? (uint32_t)(msef[0] | msef[1] << 8) : 0;
  co_set(n, CO_ERRHIST1, info << 16 | code);
  if (co_u(n, CO_ERRHIST_N) < 4) co_set(n, CO_ERRHIST_N, co_u(n, CO_ERRHIST_N) + 1);
  send_emcy(n, code, msef);
}

void co_emcy_clear(co_node* n) {
  co_set(n, CO_ERROR_REGISTER, 0);
  send_emcy(n, CO_EC_NONE, NULL);
}
