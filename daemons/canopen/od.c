/*
 * od.c -- the object dictionary made from od_table.h: lookup, defaults, reads, and the
 * checked write every SDO download and every RPDO goes through (access, size, range,
 * then the node's hook for the objects that mean something: PDO parameters, the
 * controlword, the mode, ...).
 */
#include <string.h>

#include "co.h"

#define U8 CO_T_U8
#define U16 CO_T_U16
#define U32 CO_T_U32
#define I8 CO_T_I8
#define I16 CO_T_I16
#define I32 CO_T_I32
#define VSTR CO_T_VSTR
#define RO CO_A_RO
#define WO CO_A_WO
#define RW CO_A_RW
#define CONST CO_A_CONST
#define ARR CO_OT_ARR
#define REC CO_OT_REC

#define CO_ROW_(...) CO_ROW2_(__VA_ARGS__) /* expands CO_LIM_NONE into two arguments */
#define CO_ROW2_(sym, idx, sub, type, acc, pdo, def, lo, hi, nid, sdef, name) \
  {(idx), (sub), (type), (acc), (pdo), (nid), (lo) <= (hi), (int64_t)(def), (lo), (hi), (sdef), (name)},
#define CO_HDR_(...)
const co_od_entry co_od[CO_OD_N] = {CO_OD_TABLE(CO_ROW_, CO_HDR_)};
#undef CO_ROW_
#undef CO_ROW2_
#undef CO_HDR_
#define CO_ROW_(...)
#define CO_HDR_(idx, type, name) {(idx), (type), (name)},
const co_od_object co_od_objects[] = {CO_OD_TABLE(CO_ROW_, CO_HDR_)};
const int co_od_nobjects = sizeof co_od_objects / sizeof co_od_objects[0];

static int type_size(int type) {
  switch (type) {
    case CO_T_I8: case CO_T_U8: return 1;
    case CO_T_I16: case CO_T_U16: return 2;
    case CO_T_I32: case CO_T_U32: return 4;
    default: return 0;
  }
}

int co_od_find(uint16_t index, uint8_t sub) {
  int lo = 0, hi = CO_OD_N - 1;
  uint32_t key = (uint32_t)index << 8 | sub;
  while (lo <= hi) {
    int mid = (lo + hi) / 2;
    uint32_t k = (uint32_t)co_od[mid].index << 8 | co_od[mid].sub;
    if (k == key) return mid;
    if (k < key) lo = mid + 1; else hi = mid - 1;
  }
  return -1;
}

int co_od_has_index(uint16_t index) {
  for (int i = 0; i < CO_OD_N; i++)
    if (co_od[i].index == index) return 1;
  return 0;
}

int co_od_size(int row, const co_slot* s) {
  return co_od[row].type == CO_T_VSTR ? s->len : type_size(co_od[row].type);
}

void co_set(co_node* n, int row, uint32_t v) { n->od[row].u = v; }

void co_od_defaults(co_node* n, uint16_t lo, uint16_t hi) {
  for (int i = 0; i < CO_OD_N; i++) {
    const co_od_entry* e = &co_od[i];
    if (e->index < lo || e->index > hi) continue;
    co_slot* s = &n->od[i];
    memset(s, 0, sizeof *s);
    if (e->type == CO_T_VSTR) {
      size_t l = e->sdef ? strlen(e->sdef) : 0;
      if (l > CO_STR_MAX) l = CO_STR_MAX;
      memcpy(s->s, e->sdef, l);
      s->len = (uint8_t)l;
    } else {
      s->u = (uint32_t)(e->def + (e->nodeid ? n->id : 0));
    }
  }
}

int co_od_read(const co_node* n, int row, uint8_t* out, int cap) {
  const co_slot* s = &n->od[row];
  int size = co_od_size(row, s);
  if (size > cap) return -1;
  if (co_od[row].type == CO_T_VSTR) {
    memcpy(out, s->s, (size_t)size);
  } else {
    for (int i = 0; i < size; i++) out[i] = (uint8_t)(s->u >> (8 * i));
  }
  return size;
}

uint32_t co_od_write(co_node* n, int row, const uint8_t* data, int len, int from_sdo) {
  const co_od_entry* e = &co_od[row];
  if (from_sdo && (e->access == CO_A_RO || e->access == CO_A_CONST)) return CO_ABORT_READONLY;
  if (e->type == CO_T_VSTR) {
    if (len > e->high || len > CO_STR_MAX) return CO_ABORT_LEN_HIGH;
    co_slot* s = &n->od[row];
    memcpy(s->s, data, (size_t)len);
    s->len = (uint8_t)len;
    co_node_after_write(n, row);
    return 0;
  }
  int size = type_size(e->type);
  if (len != size) return CO_ABORT_LEN;
  uint32_t v = 0;
  for (int i = 0; i < size; i++) v |= (uint32_t)data[i] << (8 * i);
  int64_t x;                    /* the value as a number, for the range */
  switch (e->type) {
    case CO_T_I8: x = (int8_t)v; v = (uint32_t)(int32_t)(int8_t)v; break;
    case CO_T_I16: x = (int16_t)v; v = (uint32_t)(int32_t)(int16_t)v; break;
    case CO_T_I32: x = (int32_t)v; break;
    default: x = v; break;
  }
  if (e->has_limits) {
    if (x > e->high) return CO_ABORT_VALUE_HIGH;
    if (x < e->low) return CO_ABORT_VALUE_LOW;
  }
  uint32_t ab = co_node_check_write(n, row, v, from_sdo);  /* what the value means */
  if (ab) return ab;
  n->od[row].u = v;
  co_node_after_write(n, row);
  return 0;
}
