/*
 * node.c -- one drive node: the frame dispatcher (by COB-ID), the tick, and the hooks the
 * object dictionary calls around a write (what the objects mean to the other modules).
 * Malformed or unknown frames are refused and counted (co_counters), never trusted.
 */
#include <math.h>
#include <string.h>

#include "co.h"

void co_node_send(co_node* n, uint32_t id, uint8_t dlc, const uint8_t* data) {
  co_frame f = {.id = id, .dlc = dlc};
  if (dlc) memcpy(f.data, data, dlc);
  n->k.tx++;
  if (n->send) n->send(n->send_ctx, &f);
}

void co_node_app_defaults(co_node* n) {
  co_set(n, CO_AXIS_ROLE, (uint32_t)n->axis);
  if (n->axis == CO_AXIS_SPINDLE) {
    co_set(n, CO_INC_PER_UNIT, 65536);          /* increments per revolution */
    co_set(n, CO_MODES, (uint32_t)(int32_t)CO402_MODE_CSV);
    co_set(n, CO_SWLIM_MIN, 0);                 /* no limits on a spindle */
    co_set(n, CO_SWLIM_MAX, 0);
  }
}

int co_node_init(co_node* n, uint8_t id, co_axis axis, co_send_fn send, void* ctx,
                 uint64_t now_us) {
  if (id < 1 || id > 127 || axis > CO_AXIS_SPINDLE) return -1;
  memset(n, 0, sizeof *n);
  n->id = id;
  n->axis = axis;
  n->send = send;
  n->send_ctx = ctx;
  n->now_us = now_us;
  co_nmt_boot(n, 1);
  return 0;
}

static int sync_rx(co_node* n, const co_frame* f) {
  if (f->dlc > 1) {
    n->k.rx_bad_dlc++;
    co_emcy_raise(n, CO_EC_SYNC_LEN, CO_ERR_COMM, NULL);
    return 0;
  }
  if (n->nmt != CO_NMT_OPERATIONAL && n->nmt != CO_NMT_PREOP) { n->k.rx_wrong_state++; return 0; }
  n->k.sync++;
  co_hb_sync_seen(n);
  co_pdo_apply_sync_rpdos(n);
  co402_sync(n);
  co_pdo_send_sync_tpdos(n);
  return 1;
}

int co_node_rx(co_node* n, const co_frame* f, uint64_t now_us) {
  n->now_us = now_us;
  n->k.rx++;
  if (!f || f->id > 0x7FF || f->dlc > 8) { n->k.rx_bad_dlc++; return 0; }
  if (f->id == 0x000) return co_nmt_rx(n, f);
  if (n->nmt == CO_NMT_INIT) { n->k.rx_wrong_state++; return 0; }
  if (f->id == (co_u(n, CO_SYNC_COBID) & 0x7FF)) return sync_rx(n, f);
  if (f->id == 0x600u + n->id) {
    if (n->nmt == CO_NMT_STOPPED) { n->k.rx_wrong_state++; return 0; }
    return co_sdo_rx(n, f);
  }
  if (f->id >= 0x701 && f->id <= 0x77F) {  /* NMT error control: heartbeats, boot-ups */
    if (co_hb_rx(n, f)) return 1;
    if (f->dlc != 1) { n->k.rx_bad_dlc++; return 0; }
    n->k.hb_other++;                         /* another node's (or one not watched): traffic */
    return 0;
  }
  int r = co_pdo_rx(n, f);
  if (r >= 0) return r;
  n->k.rx_unknown++;
  return 0;
}

void co_node_tick(co_node* n, uint64_t now_us) {
  n->now_us = now_us;
  if (n->nmt == CO_NMT_INIT) return;
  co_sdo_tick(n);
  co_hb_tick(n);
  co402_tick(n);
  co_pdo_tick(n);
}

void co_node_set_drive_time(co_node* n, uint64_t drive_us) {
  n->drive_clock = 1;
  n->drive_us = drive_us;
}

/* With a period quantum (the simulator's step), 0x60C2 must stay a whole, non-zero
 * multiple of it: the value or index written, combined with the other's current one. */
static uint32_t check_period(const co_node* n, int row, uint32_t v) {
  if (!(n->period_quantum_s > 0)) return 0;
  double value = row == CO_IP_VALUE ? (double)(uint8_t)v : (double)co_u(n, CO_IP_VALUE);
  int index = row == CO_IP_INDEX ? (int)(int8_t)(uint8_t)v : (int)co_i(n, CO_IP_INDEX);
  double T = value * pow(10.0, index), r = T / n->period_quantum_s;
  return (T > 0 && r >= 1 - 1e-9 && fabs(r - floor(r + 0.5)) <= 1e-6 * r) ? 0 : CO_ABORT_VALUE;
}

uint32_t co_node_check_write(co_node* n, int row, uint32_t v, int from_sdo) {
  uint16_t index = co_od[row].index;
  if (index >= 0x1400 && index <= 0x1BFF) return co_pdo_check_write(n, row, v);
  switch (row) {
    case CO_ERRHIST_N: return v ? CO_ABORT_VALUE : 0;
    case CO_SYNC_COBID: return (v & 0x7FFFF800u) ? CO_ABORT_VALUE : 0; /* no producer, 11 bit */
    case CO_EMCY_COBID: {
      uint32_t cur = co_u(n, row);
      if (v & 0x7FFFF800u) return CO_ABORT_VALUE;
      if (!(cur & 0x80000000u) && !(v & 0x80000000u) && (v & 0x7FF) != (cur & 0x7FF))
        return CO_ABORT_VALUE;
      return 0;
    }
    case CO_MODES: {
      int32_t m = (int32_t)v;
      return (m == CO402_MODE_CSP || m == CO402_MODE_CSV) ? 0 : CO_ABORT_VALUE;
    }
    case CO_QUICKSTOP_OPT: return (v == 3 || v == 4) ? CO_ABORT_VALUE : 0;
    case CO_IP_VALUE:
    case CO_IP_INDEX: return check_period(n, row, v);
    default: return 0;
  }
}

void co_node_after_write(co_node* n, int row) {
  switch (row) {
    case CO_ERRHIST_N:
      for (int i = 0; i < 4; i++) co_set(n, CO_ERRHIST1 + i, 0);
      break;
    case CO_HB_PROD: co_hb_restart(n); break;
    case CO_HB_CONS1: n->hb.cons_seen = 0; n->hb.cons_lost = 0; break;
    case CO_COMM_CYCLE: n->hb.sync_seen = 0; n->hb.sync_lost = 0; break;
    case CO_CONTROLWORD: co402_controlword(n, (uint16_t)co_u(n, row)); break;
    case CO_MODES: co402_mode_changed(n); break;
    case CO_INJECT_FAULT: co402_fault(n, (uint16_t)co_u(n, row), CO_ERR_MANUF); break;
    default: break;
  }
}
