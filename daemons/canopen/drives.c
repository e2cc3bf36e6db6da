/*
 * drives.c -- the four drive nodes on one gd_can bus (drives.h).
 */
#define _POSIX_C_SOURCE 200809L
#include "drives.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

const uint8_t co_drives_default_ids[CO_DRIVES_N] = {1, 2, 3, 4};

static uint64_t wall_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static void send_frame(void* ctx, const co_frame* f) {
  co_drives* D = ctx;
  gd_can_frame g = {f->id, 0, f->dlc, {0}};
  memcpy(g.data, f->data, f->dlc);
  if (gd_can_send(D->bus, &g) == 0) D->k.frames_tx++;
  else D->k.tx_failed++;
}

uint64_t co_drives_comm_us(const co_drives* D) {
  uint64_t now = wall_us(), busy = D->busy_us;
  if (!D->inside) busy += now - D->left_us;
  return now - D->wall0_us - busy;
}

int co_drives_open(co_drives* D, const char* url, const uint8_t ids[CO_DRIVES_N],
                   const int32_t home[CO_DRIVES_N], double quantum_s, char* err,
                   size_t errsz) {
  memset(D, 0, sizeof *D);
  if (!ids) ids = co_drives_default_ids;
  for (int i = 0; i < CO_DRIVES_N; i++)
    for (int j = 0; j < i; j++)
      if (ids[i] == ids[j] || ids[i] < 1 || ids[i] > 127) {
        snprintf(err, errsz, "drive node ids must be distinct, 1..127 (got %u and %u)",
                 ids[j], ids[i]);
        return -1;
      }
  D->bus = gd_can_open(url, err, errsz);
  if (!D->bus) return -1;
  D->wall0_us = D->left_us = wall_us();
  D->inside = 1;
  for (int i = 0; i < CO_DRIVES_N; i++) {
    co_node* n = &D->node[i];
    /* the node exists before it boots: the actual value it reports is home's */
    co_node_init(n, ids[i], (co_axis)i, send_frame, D, 0);
    n->period_quantum_s = quantum_s;
    co_node_set_drive_time(n, 0);
    if (i == CO_AXIS_SPINDLE) co402_set_actual(n, 0, home[i]);
    else co402_set_actual(n, home[i], 0);
    n->drive.demand_pos = n->act_pos;
  }
  D->inside = 0;
  return 0;
}

void co_drives_set_drive_time(co_drives* D, uint64_t drive_us) {
  for (int i = 0; i < CO_DRIVES_N; i++) co_node_set_drive_time(&D->node[i], drive_us);
}

/* One frame to every node (a node ignores, and counts, what is not its own). */
static int dispatch(co_drives* D, const gd_can_frame* g, uint64_t now) {
  if (g->ext) { D->k.refused_ext++; return 0; } /* CANopen here is 11-bit only */
  co_frame f = {g->id, g->dlc, {0}};
  memcpy(f.data, g->data, g->dlc);
  int sync = g->id == (co_u(&D->node[0], CO_SYNC_COBID) & 0x7FF);
  /* a frame for one node is not "unknown" to the other three */
  uint32_t unknown[CO_DRIVES_N];
  int used = 0;
  for (int i = 0; i < CO_DRIVES_N; i++) {
    unknown[i] = D->node[i].k.rx_unknown;
    used |= co_node_rx(&D->node[i], &f, now) == 1;
  }
  int nobody = 1;
  for (int i = 0; i < CO_DRIVES_N; i++) nobody &= D->node[i].k.rx_unknown != unknown[i];
  if (used || !nobody)
    for (int i = 0; i < CO_DRIVES_N; i++) D->node[i].k.rx_unknown = unknown[i];
  else
    D->k.unknown++;
  return sync && g->dlc <= 1;
}

int co_drives_wait(co_drives* D, int64_t timeout_us) {
  uint64_t t_in = wall_us();
  D->busy_us += t_in - D->left_us;
  D->inside = 1;
  int rc = 0, waited = 0;
  for (;;) {
    uint64_t now = co_drives_comm_us(D);
    gd_can_frame g;
    int r = gd_can_recv(D->bus, &g, 0);
    if (r < 0) { rc = -1; break; }
    if (r == 1) {
      D->k.frames_rx++;
      if (dispatch(D, &g, now)) {
        D->k.syncs++;
        if (!waited) D->k.syncs_queued++; /* it was there when the period ended */
        rc = 1;
        break;
      }
      continue;
    }
    /* nothing waiting: the nodes' timers, then a short wait */
    for (int i = 0; i < CO_DRIVES_N; i++) co_node_tick(&D->node[i], now);
    int64_t left = timeout_us < 0 ? 1000 : timeout_us - (int64_t)(wall_us() - t_in);
    if (left <= 0) break;
    waited = 1;
    r = gd_can_recv(D->bus, &g, (int)(left < 1000 ? left : 1000));
    if (r < 0) { rc = -1; break; }
    if (r == 1) {
      D->k.frames_rx++;
      if (dispatch(D, &g, co_drives_comm_us(D))) { D->k.syncs++; rc = 1; break; }
    }
  }
  D->left_us = wall_us();
  D->inside = 0;
  return rc;
}

gd_can_counters co_drives_bus_counters(const co_drives* D) {
  return gd_can_counters_get(D->bus);
}

void co_drives_close(co_drives* D) {
  if (D->bus) gd_can_close(D->bus);
  D->bus = NULL;
}
