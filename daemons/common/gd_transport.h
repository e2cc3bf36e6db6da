/*
 * gd_transport.h -- how the daemons' messages travel: LCM today (gd_transport_lcm.c), a
 * CAN bus next.  A daemon opens a transport with its handlers, sends with gd_send_*, and
 * waits or drains; the transport decodes, and refuses (and counts in rx_bad_decode) every
 * datagram that is not exactly one well-formed message of its channel's type, so that a
 * handler only ever sees a decoded message (whose values it still checks: gd_wire.h).
 */
#ifndef GD_TRANSPORT_H
#define GD_TRANSPORT_H

#include "gd_common.h"
#include "grindmsg_axis_state_t.h"
#include "grindmsg_daemon_status_t.h"
#include "grindmsg_process_force_t.h"
#include "grindmsg_run_control_t.h"
#include "grindmsg_surface_snapshot_t.h"

#define GD_DEFAULT_URL "udpm://239.255.76.67:7667?ttl=0"

/* What a daemon wants to hear; a NULL handler: the channel is not subscribed. */
typedef struct gd_handlers {
  void* user;
  void (*axis)(void* user, const grindmsg_axis_state_t* m);
  void (*force)(void* user, const grindmsg_process_force_t* m);
  void (*status)(void* user, const grindmsg_daemon_status_t* m);
  void (*control)(void* user, const grindmsg_run_control_t* m);
} gd_handlers;

typedef struct gd_transport {
  void* lcm;                    /* lcm_t* */
  int sigfd;                    /* the self-pipe of gd_signals_install */
  int interrupted;              /* a SIGINT or SIGTERM arrived */
  gd_counters* k;               /* rx_bad_decode is counted here */
  gd_handlers h;
} gd_transport;

/* 0, or GRIND_EIO with a message naming the URL. */
int gd_transport_open(gd_transport* t, const char* url, int sigfd, gd_counters* k,
                      const gd_handlers* h, char* err, size_t errsz);
/* A daemon's start: SIGINT/SIGTERM through the self-pipe (gd_signals_install), the
 * transport opened with handlers called with user; 0 or GRIND_EIO with a message. */
int gd_transport_start(gd_transport* t, const char* url, gd_counters* k,
                       const gd_handlers* h, void* user, char* err, size_t errsz);
void gd_transport_close(gd_transport* t);
/* Waits up to timeout_s for a message or a signal and handles one message: 1 handled, 0
 * nothing came, -1 a signal (t->interrupted is set). */
int gd_transport_wait(gd_transport* t, double timeout_s);
/* Handles every message already waiting, without blocking: how many, or -1 on a signal. */
int gd_transport_drain(gd_transport* t);

/* Send; the utime fields are stamped here. */
void gd_send_axis(gd_transport* t, grindmsg_axis_state_t* m);
void gd_send_force(gd_transport* t, grindmsg_process_force_t* m);
void gd_send_control(gd_transport* t, grindmsg_run_control_t* m);
void gd_send_surface(gd_transport* t, grindmsg_surface_snapshot_t* m);
/* A daemon_status_t from the counters (the heartbeat). */
void gd_send_status(gd_transport* t, const char* name, int state, int64_t step,
                    const char* message);

#endif /* GD_TRANSPORT_H */
