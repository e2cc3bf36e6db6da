/*
 * sdo.c -- the SDO server (CiA 301 7.2.4): one channel, request 0x600 + id, response
 * 0x580 + id, 8-byte frames.  Expedited and segmented upload and download with the toggle
 * bit; block transfer is not supported (abort 0x05040001, as for any unknown command
 * specifier).  A segmented transfer with no request for CO_SDO_TIMEOUT_US is aborted
 * with 0x05040000.  Aborts carry the CiA 301 codes (co.h).
 */
#include <string.h>

#include "co.h"

static void respond(co_node* n, uint8_t cmd, uint16_t index, uint8_t sub, const uint8_t* d4) {
  uint8_t b[8] = {cmd, (uint8_t)index, (uint8_t)(index >> 8), sub, 0, 0, 0, 0};
  if (d4) memcpy(b + 4, d4, 4);
  co_node_send(n, 0x580u + n->id, 8, b);
}

static void sdo_abort(co_node* n, uint16_t index, uint8_t sub, uint32_t code) {
  uint8_t d[4] = {(uint8_t)code, (uint8_t)(code >> 8), (uint8_t)(code >> 16),
                  (uint8_t)(code >> 24)};
  respond(n, 0x80, index, sub, d);
  n->sdo.active = 0;
  n->k.sdo_aborts++;
}

/* The row of index:sub, or -1 after sending the abort. */
static int lookup(co_node* n, uint16_t index, uint8_t sub) {
  int row = co_od_find(index, sub);
  if (row < 0)
    sdo_abort(n, index, sub, co_od_has_index(index) ? CO_ABORT_NO_SUB : CO_ABORT_NO_OBJECT);
  return row;
}

static void initiate_download(co_node* n, const uint8_t* d) {
  uint16_t index = (uint16_t)(d[1] | d[2] << 8);
  uint8_t sub = d[3];
  int row = lookup(n, index, sub);
  if (row < 0) return;
  const co_od_entry* e = &co_od[row];
  if (e->access == CO_A_RO || e->access == CO_A_CONST) {
    sdo_abort(n, index, sub, CO_ABORT_READONLY);
    return;
  }
  int expedited = d[0] & 0x02, sized = d[0] & 0x01;
  if (expedited) {
    int len = sized ? 4 - ((d[0] >> 2) & 3) : (e->type == CO_T_VSTR ? 4 : co_od_size(row, &n->od[row]));
    uint32_t ab = co_od_write(n, row, d + 4, len, 1);
    if (ab) sdo_abort(n, index, sub, ab);
    else respond(n, 0x60, index, sub, NULL);
    n->sdo.active = 0;
    return;
  }
  uint32_t size = sized ? (uint32_t)(d[4] | d[5] << 8 | d[6] << 16 | (uint32_t)d[7] << 24) : 0;
  if (sized) {
    if (e->type != CO_T_VSTR && size != (uint32_t)co_od_size(row, &n->od[row])) {
      sdo_abort(n, index, sub, CO_ABORT_LEN);
      return;
    }
    if (e->type == CO_T_VSTR && size > (uint32_t)e->high) {
      sdo_abort(n, index, sub, CO_ABORT_LEN_HIGH);
      return;
    }
  }
  co_sdo* s = &n->sdo;
  s->active = 1;
  s->row = row;
  s->index = index;
  s->sub = sub;
  s->toggle = 0;
  s->size = sized ? size : 0xFFFFFFFFu;
  s->pos = 0;
  s->t_last_us = n->now_us;
  respond(n, 0x60, index, sub, NULL);
}

static void download_segment(co_node* n, const uint8_t* d) {
  co_sdo* s = &n->sdo;
  if (s->active != 1) { sdo_abort(n, 0, 0, CO_ABORT_CMD); return; }
  if ((d[0] & 0x10) != s->toggle) { sdo_abort(n, s->index, s->sub, CO_ABORT_TOGGLE); return; }
  uint32_t k = 7u - ((d[0] >> 1) & 7u);
  if (s->pos + k > sizeof s->buf) { sdo_abort(n, s->index, s->sub, CO_ABORT_LEN_HIGH); return; }
  memcpy(s->buf + s->pos, d + 1, k);
  s->pos += k;
  s->t_last_us = n->now_us;
  uint8_t resp = (uint8_t)(0x20 | s->toggle);
  s->toggle ^= 0x10;
  if (d[0] & 0x01) {            /* the last segment */
    s->active = 0;
    uint32_t ab = 0;
    if (s->size != 0xFFFFFFFFu && s->size != s->pos) ab = CO_ABORT_LEN;
    if (!ab) ab = co_od_write(n, s->row, s->buf, (int)s->pos, 1);
    if (ab) { sdo_abort(n, s->index, s->sub, ab); return; }
  }
  respond(n, resp, 0, 0, NULL);
}

static void initiate_upload(co_node* n, const uint8_t* d) {
  uint16_t index = (uint16_t)(d[1] | d[2] << 8);
  uint8_t sub = d[3];
  int row = lookup(n, index, sub);
  if (row < 0) return;
  if (co_od[row].access == CO_A_WO) { sdo_abort(n, index, sub, CO_ABORT_WRITEONLY); return; }
  co_sdo* s = &n->sdo;
  int size = co_od_read(n, row, s->buf, (int)sizeof s->buf);
  if (size < 0) { sdo_abort(n, index, sub, CO_ABORT_GENERAL); return; }
  if (size >= 1 && size <= 4) {
    uint8_t d4[4] = {0, 0, 0, 0};
    memcpy(d4, s->buf, (size_t)size);
    respond(n, (uint8_t)(0x43 | (4 - size) << 2), index, sub, d4);
    s->active = 0;
    return;
  }
  uint8_t d4[4] = {(uint8_t)size, (uint8_t)(size >> 8), 0, 0};
  respond(n, 0x41, index, sub, d4);
  s->active = 2;
  s->row = row;
  s->index = index;
  s->sub = sub;
  s->toggle = 0;
  s->size = (uint32_t)size;
  s->pos = 0;
  s->t_last_us = n->now_us;
}

static void upload_segment(co_node* n, const uint8_t* d) {
  co_sdo* s = &n->sdo;
  if (s->active != 2) { sdo_abort(n, 0, 0, CO_ABORT_CMD); return; }
  if ((d[0] & 0x10) != s->toggle) { sdo_abort(n, s->index, s->sub, CO_ABORT_TOGGLE); return; }
  uint32_t k = s->size - s->pos;
  if (k > 7) k = 7;
  int last = s->pos + k >= s->size;
  uint8_t b[8] = {(uint8_t)(s->toggle | (7 - k) << 1 | (last ? 1 : 0)), 0, 0, 0, 0, 0, 0, 0};
  memcpy(b + 1, s->buf + s->pos, k);
  s->pos += k;
  s->toggle ^= 0x10;
  s->t_last_us = n->now_us;
  if (last) s->active = 0;
  co_node_send(n, 0x580u + n->id, 8, b);
}

int co_sdo_rx(co_node* n, const co_frame* f) {
  if (f->dlc != 8) { n->k.rx_bad_dlc++; return 0; }
  const uint8_t* d = f->data;
  switch (d[0] >> 5) {
    case 0: download_segment(n, d); break;
    case 1: initiate_download(n, d); break;
    case 2: initiate_upload(n, d); break;
    case 3: upload_segment(n, d); break;
    case 4: n->sdo.active = 0; break;             /* the client aborts: no answer */
    default:                                      /* block transfer (5, 6), 7 */
      n->k.rx_bad_sdo++;
      sdo_abort(n, (uint16_t)(d[1] | d[2] << 8), d[3], CO_ABORT_CMD);
      return 0;
  }
  return 1;
}

void co_sdo_tick(co_node* n) {
  co_sdo* s = &n->sdo;
  if (s->active && n->now_us - s->t_last_us > CO_SDO_TIMEOUT_US)
    sdo_abort(n, s->index, s->sub, CO_ABORT_TIMEOUT);
}
