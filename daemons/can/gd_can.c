/*
 * gd_can.c -- the CAN interface's URL dispatch and shared plumbing (see gd_can.h).
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "gd_can_impl.h"

static int64_t now_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (int64_t)ts.tv_sec * 1000000 + ts.tv_nsec / 1000;
}

int gd_can_poll(int fd, short events, int timeout_us) {
  int64_t end = timeout_us < 0 ? 0 : now_us() + timeout_us;
  for (;;) {
    struct pollfd p = {fd, events, 0};
    int ms = -1;
    if (timeout_us >= 0) {
      int64_t left = end - now_us();
      if (left < 0) left = 0;
      ms = (int)((left + 999) / 1000);
    }
    int r = poll(&p, 1, ms);
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) return -errno;
    if (r == 0) {
      if (timeout_us >= 0 && now_us() < end) continue; /* poll's millisecond rounding */
      return 0;
    }
    return 1;
  }
}

gd_can* gd_can_open(const char* url, char* err, size_t errsz) {
  if (!url) {
    snprintf(err, errsz, "no CAN URL (socketcan:IFNAME or socketcand:HOST:PORT/BUS)");
    return NULL;
  }
  gd_can* c = calloc(1, sizeof *c);
  if (!c) {
    snprintf(err, errsz, "%s: out of memory", url);
    return NULL;
  }
  c->fd = -1;
  gd_ct_reader_init(&c->rd);
  int rc;
  if (strncmp(url, "socketcan:", 10) == 0) {
    rc = gd_can_socketcan_open(c, url + 10, err, errsz);
  } else if (strncmp(url, "socketcand:", 11) == 0) {
    rc = gd_can_socketcand_open(c, url + 11, err, errsz);
  } else {
    snprintf(err, errsz, "%s: unknown CAN URL (socketcan:IFNAME or socketcand:HOST:PORT/BUS)", url);
    rc = -1;
  }
  if (rc != 0) {
    if (c->fd >= 0) close(c->fd);
    free(c);
    return NULL;
  }
  return c;
}

static int frame_ok(const gd_can_frame* f) {
  return f->dlc <= 8 && f->ext <= 1 && f->id <= (f->ext ? GD_CAN_EFF_MAX : GD_CAN_SFF_MAX);
}

int gd_can_send(gd_can* c, const gd_can_frame* f) {
  if (!frame_ok(f)) {
    c->k.errors++;
    return -EINVAL;
  }
  int r = c->ops->send(c, f);
  if (r == 0) c->k.tx++;
  else c->k.errors++;
  return r;
}

int gd_can_recv(gd_can* c, gd_can_frame* f, int timeout_us) {
  int r = c->ops->recv(c, f, timeout_us);
  if (r == 1) c->k.rx++;
  else if (r < 0) c->k.errors++;
  return r;
}

void gd_can_close(gd_can* c) {
  if (!c) return;
  if (c->fd >= 0) close(c->fd);
  free(c);
}

gd_can_counters gd_can_counters_get(const gd_can* c) {
  gd_can_counters k = c->k;
  k.dropped += c->rd.garbage + c->rd.oversize + c->rd.broken;
  return k;
}

int gd_can_fd(const gd_can* c) { return c->fd; }
