/*
 * gd_transport_can.c -- the daemons' per-step messages on a CAN bus (gd_transport.h's
 * back end for --transport can:URL; the frames: gd_canmsg.h, docs/cantransport.md).
 *
 * The axis states, the forces and the run controls go out as their fixed sets of frames
 * through gd_can (socketcan:IFNAME or socketcand:HOST:PORT/BUS, e.g. grind-canbus); what
 * comes in is reassembled by gd_canmsg_rx and each whole message handed to the same
 * handler the LCM transport would call.  The daemon's status and surface snapshots stay
 * on LCM.  Everything is allocated at open; the step allocates nothing.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gd_canmsg.h"
#include "gd_transport.h"

struct gd_cantransport {
  gd_can* bus;
  char url[256];
  gd_canmsg_rx rx;
  gd_canmsg_out out;
  int64_t refused_seen;         /* gd_canmsg_refused already added to rx_bad_decode */
  int said_refused, said_error; /* one stderr line each, not one a step */
};

int gd_cantransport_open(gd_transport* t, const char* spec, char* err, size_t errsz) {
  if (strncmp(spec, "can:", 4) != 0 || !spec[4]) {
    snprintf(err, errsz, "--transport %s: expected lcm, can:BUS or can:URL", spec);
    return GRIND_EINVAL;
  }
  struct gd_cantransport* c = calloc(1, sizeof *c);
  if (!c) {
    snprintf(err, errsz, "out of memory for the CAN transport");
    return GRIND_ENOMEM;
  }
  const char* rest = spec + 4;
  /* can:BUS (no colon): grind-canbus's default address */
  if (strchr(rest, ':')) snprintf(c->url, sizeof c->url, "%s", rest);
  else snprintf(c->url, sizeof c->url, GD_CANBUS_DEFAULT "%s", rest);
  c->bus = gd_can_open(c->url, err, errsz);
  if (!c->bus) {
    free(c);
    return GRIND_EIO;
  }
  int want[GD_CANMSG_KINDS] = {t->h.axis != NULL, t->h.force != NULL, t->h.control != NULL};
  gd_canmsg_rx_init(&c->rx, want);
  t->can = c;
  t->k->can = 1;
  return 0;
}

void gd_cantransport_close(gd_transport* t) {
  if (!t->can) return;
  gd_can_close(t->can->bus);
  free(t->can);
  t->can = NULL;
}

int gd_cantransport_fd(const gd_transport* t) {
  return t->can && t->can->bus && !t->k->can_broken ? gd_can_fd(t->can->bus) : -1;
}

/* The receiver's counts into the daemon's counters (the refusals also in rx_bad_decode). */
static void sync_counters(gd_transport* t) {
  struct gd_cantransport* c = t->can;
  const gd_canmsg_stats* s = &c->rx.k;
  gd_counters* k = t->k;
  int64_t refused = gd_canmsg_refused(s);
  k->rx_bad_decode += refused - c->refused_seen;
  c->refused_seen = refused;
  k->can_rx_frames = s->frames;
  k->can_ignored = s->ignored;
  k->can_bad_frame = s->bad_frame;
  k->can_bad_sequence = s->bad_sequence;
  k->can_sets_dropped = s->sets_dropped;
  k->can_bad_payload = s->bad_payload;
  k->can_rx_messages = s->messages[0] + s->messages[1] + s->messages[2];
}

static void broken(gd_transport* t, int r) {
  if (t->k->can_broken) return;
  t->k->can_broken = 1;
  fprintf(stderr, "gd_transport: the CAN bus %s is gone (%s): no more frames from it\n",
          t->can->url, strerror(-r));
}

int gd_cantransport_handle(gd_transport* t) {
  struct gd_cantransport* c = t->can;
  if (!c || t->k->can_broken) return 0;
  int n = 0;
  gd_can_frame f;
  int r;
  while ((r = gd_can_recv(c->bus, &f, 0)) == 1) {
    int kind = gd_canmsg_rx_feed(&c->rx, &f, &c->out);
    if (kind < 0) continue;
    n++;
    if (kind == GD_CANMSG_AXIS) {
      c->out.axis.utime = gd_utime();
      t->h.axis(t->h.user, &c->out.axis);
    } else if (kind == GD_CANMSG_FORCE) {
      c->out.force.utime = gd_utime();
      t->h.force(t->h.user, &c->out.force);
    } else {
      c->out.control.utime = gd_utime();
      t->h.control(t->h.user, &c->out.control);
    }
  }
  if (r < 0 && r != -EAGAIN && r != -EINTR) broken(t, r);
  sync_counters(t);
  return n;
}

void gd_cantransport_send(gd_transport* t, int kind, const void* msg) {
  struct gd_cantransport* c = t->can;
  gd_counters* k = t->k;
  gd_can_frame f[GD_CANMSG_MAX_FRAMES];
  const char* field = "?";
  int rc = kind == GD_CANMSG_AXIS    ? gd_canmsg_encode_axis(msg, f, &field)
           : kind == GD_CANMSG_FORCE ? gd_canmsg_encode_force(msg, f, &field)
                                     : gd_canmsg_encode_control(msg, f, &field);
  if (rc < 0) {
    k->can_tx_refused++;
    if (!c->said_refused++)
      fprintf(stderr, "gd_transport: a %s message was not sent on CAN: %s is outside the range "
              "of its field (docs/cantransport.md); counted in can.tx_refused\n",
              kind == GD_CANMSG_AXIS ? "axis state" : kind == GD_CANMSG_FORCE ? "force" : "run control",
              field);
    return;
  }
  if (k->can_broken) {
    k->can_tx_errors++;
    return;
  }
  for (int i = 0; i < gd_canmsg_frames(kind); i++) {
    int r = gd_can_send(c->bus, &f[i]);
    if (r == 0) {
      k->can_tx_frames++;
      continue;
    }
    /* a set cut short: the receiver drops it (lockstep sends it again) */
    k->can_tx_errors++;
    if (r != -EAGAIN && !c->said_error++)
      fprintf(stderr, "gd_transport: sending on %s failed: %s\n", c->url, strerror(-r));
    if (r == -EPIPE || r == -ECONNRESET || r == -ETIMEDOUT) broken(t, r);
    return;
  }
}
