/*
 * gd_can_text.c -- the socketcand text protocol subset (see gd_can_text.h).
 */
#include <stdio.h>
#include <string.h>

#include "gd_can_text.h"

enum { R_OUT, R_IN, R_SKIP, R_GARBAGE };

static int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

/* A hex number of exactly n digits (n <= 8). */
static int parse_hex(const char* s, size_t n, uint32_t* v) {
  uint32_t x = 0;
  if (n == 0 || n > 8) return -1;
  for (size_t i = 0; i < n; i++) {
    int d = hexval(s[i]);
    if (d < 0) return -1;
    x = (x << 4) | (uint32_t)d;
  }
  *v = x;
  return 0;
}

static int parse_id(const char* s, size_t n, gd_can_frame* f) {
  uint32_t v;
  if (parse_hex(s, n, &v) != 0) return -1;
  if (n <= 3) {
    if (v > GD_CAN_SFF_MAX) return -1;
    f->ext = 0;
  } else if (n == 8) {
    if (v > GD_CAN_EFF_MAX) return -1;
    f->ext = 1;
  } else {
    return -1;
  }
  f->id = v;
  return 0;
}

static int is_digit(char c) { return c >= '0' && c <= '9'; }

static int parse_timestamp(const char* s, size_t n, int64_t* sec, int32_t* usec) {
  const char* dot = memchr(s, '.', n);
  if (!dot) return -1;
  size_t ns = (size_t)(dot - s), nu = n - ns - 1;
  if (ns < 1 || ns > 12 || nu != 6) return -1;
  int64_t a = 0;
  int32_t b = 0;
  for (size_t i = 0; i < ns; i++) {
    if (!is_digit(s[i])) return -1;
    a = a * 10 + (s[i] - '0');
  }
  for (size_t i = 0; i < nu; i++) {
    if (!is_digit(dot[1 + i])) return -1;
    b = b * 10 + (dot[1 + i] - '0');
  }
  *sec = a;
  *usec = b;
  return 0;
}

static int name_ok(const char* s, size_t n) {
  if (n < 1 || n > GD_CT_NAME_MAX) return 0;
  for (size_t i = 0; i < n; i++) {
    char c = s[i];
    if (!((c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || is_digit(c) || c == '_' ||
          c == '.' || c == '-'))
      return 0;
  }
  return 1;
}

#define MAX_TOK 12

int gd_ct_parse(const char* s, size_t n, gd_ct_msg* m) {
  memset(m, 0, sizeof *m);
  if (n < 4 || n > GD_CT_MAX || s[0] != '<' || s[1] != ' ' || s[n - 2] != ' ' ||
      s[n - 1] != '>')
    return -1;
  for (size_t i = 1; i + 1 < n; i++)
    if (s[i] < 0x20 || s[i] > 0x7E || s[i] == '<' || s[i] == '>') return -1;
  const char* tok[MAX_TOK];
  size_t len[MAX_TOK];
  int nt = 0;
  for (size_t i = 2; i < n - 2;) {
    if (s[i] == ' ') {
      i++;
      continue;
    }
    size_t j = i;
    while (j < n - 2 && s[j] != ' ') j++;
    if (nt == MAX_TOK) return -1;
    tok[nt] = s + i;
    len[nt] = j - i;
    nt++;
    i = j;
  }
  if (nt == 0) return -1;
#define IS(word) (len[0] == sizeof(word) - 1 && memcmp(tok[0], word, len[0]) == 0)
  if (IS("error")) {
    m->kind = GD_CT_ERROR;
    return 0;
  }
  if (IS("hi") || IS("ok") || IS("rawmode") || IS("echo") || IS("status")) {
    if (nt != 1) return -1;
    m->kind = IS("hi") ? GD_CT_HI : IS("ok") ? GD_CT_OK : IS("rawmode") ? GD_CT_RAWMODE
            : IS("echo") ? GD_CT_ECHO : GD_CT_STATUS;
    return 0;
  }
  if (IS("open")) {
    if (nt != 2 || !name_ok(tok[1], len[1])) return -1;
    memcpy(m->name, tok[1], len[1]);
    m->name[len[1]] = '\0';
    m->kind = GD_CT_OPEN;
    return 0;
  }
  if (IS("send")) {
    if (nt < 3 || parse_id(tok[1], len[1], &m->frame) != 0) return -1;
    if (len[2] != 1 || tok[2][0] < '0' || tok[2][0] > '8') return -1;
    int dlc = tok[2][0] - '0';
    if (nt != 3 + dlc) return -1;
    for (int i = 0; i < dlc; i++) {
      uint32_t b;
      if (len[3 + i] > 2 || parse_hex(tok[3 + i], len[3 + i], &b) != 0) return -1;
      m->frame.data[i] = (uint8_t)b;
    }
    m->frame.dlc = (uint8_t)dlc;
    m->kind = GD_CT_SEND;
    return 0;
  }
  if (IS("frame")) {
    if (nt < 3 || nt > 4 || parse_id(tok[1], len[1], &m->frame) != 0) return -1;
    if (parse_timestamp(tok[2], len[2], &m->sec, &m->usec) != 0) return -1;
    size_t hn = nt == 4 ? len[3] : 0;
    if (hn % 2 || hn > 16) return -1;
    for (size_t i = 0; i < hn / 2; i++) {
      uint32_t b;
      if (parse_hex(tok[3] + 2 * i, 2, &b) != 0) return -1;
      m->frame.data[i] = (uint8_t)b;
    }
    m->frame.dlc = (uint8_t)(hn / 2);
    m->kind = GD_CT_FRAME;
    return 0;
  }
#undef IS
  return -1;
}

static int frame_ok(const gd_can_frame* f) {
  return f->dlc <= 8 && f->ext <= 1 && f->id <= (f->ext ? GD_CAN_EFF_MAX : GD_CAN_SFF_MAX);
}

static int fits(int k, size_t outsz) { return k >= 0 && (size_t)k < outsz ? k : -1; }

int gd_ct_format_send(char* out, size_t outsz, const gd_can_frame* f) {
  if (!frame_ok(f)) return -1;
  int k = snprintf(out, outsz, f->ext ? "< send %08X %u" : "< send %03X %u", (unsigned)f->id,
                   (unsigned)f->dlc);
  for (unsigned i = 0; i < f->dlc && fits(k, outsz) >= 0; i++)
    k += snprintf(out + k, outsz - (size_t)k, " %02X", (unsigned)f->data[i]);
  if (fits(k, outsz) < 0) return -1;
  k += snprintf(out + k, outsz - (size_t)k, " >");
  return fits(k, outsz);
}

int gd_ct_format_frame(char* out, size_t outsz, const gd_can_frame* f, int64_t sec,
                       int32_t usec) {
  if (!frame_ok(f) || sec < 0 || usec < 0 || usec > 999999) return -1;
  char hex[17];
  for (unsigned i = 0; i < f->dlc; i++) snprintf(hex + 2 * i, 3, "%02X", (unsigned)f->data[i]);
  hex[2 * f->dlc] = '\0';
  /* an empty frame keeps both spaces around the missing data, as socketcand does */
  int k = snprintf(out, outsz, f->ext ? "< frame %08X %lld.%06ld %s >" : "< frame %03X %lld.%06ld %s >",
                   (unsigned)f->id, (long long)sec, (long)usec, hex);
  return fits(k, outsz);
}

void gd_ct_reader_init(gd_ct_reader* r) { memset(r, 0, sizeof *r); }

size_t gd_ct_feed(gd_ct_reader* r, const char* in, size_t n, size_t* pos) {
  while (*pos < n) {
    char c = in[(*pos)++];
    switch (r->state) {
      case R_OUT:
      case R_GARBAGE:
        if (c == '<') {
          r->buf[0] = c;
          r->len = 1;
          r->state = R_IN;
        } else if (c == ' ' || c == '\n' || c == '\r' || c == '\t') {
          /* whitespace between elements is allowed */
        } else if (r->state == R_OUT) {
          r->garbage++;
          r->state = R_GARBAGE;
        }
        break;
      case R_IN:
        if (c == '>') {
          r->buf[r->len++] = c;
          r->buf[r->len] = '\0';
          r->state = R_OUT;
          return r->len;
        }
        if (c == '<') { /* the element was cut short: count it, start the next */
          r->broken++;
          r->len = 1;
        } else if ((unsigned char)c < 0x20 || (unsigned char)c > 0x7E) {
          r->broken++;
          r->state = R_SKIP;
        } else if (r->len + 1 >= GD_CT_MAX) {
          r->oversize++;
          r->state = R_SKIP;
        } else {
          r->buf[r->len++] = c;
        }
        break;
      case R_SKIP:
        if (c == '>') r->state = R_OUT;
        break;
    }
  }
  return 0;
}

unsigned gd_can_frame_bits(const gd_can_frame* f, int worst) {
  unsigned d = 8u * f->dlc;
  unsigned g = f->ext ? 54u : 34u;
  unsigned bits = (f->ext ? 67u : 47u) + d;
  if (worst) bits += (g + d - 1u) / 4u;
  return bits;
}
