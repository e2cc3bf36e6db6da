/*
 * gd_transport.h -- how the daemons' messages travel: over LCM (gd_transport_lcm.c: LCM's
 * UDP multicast wire on the daemon's own sockets, gd_udpm.h), or with the per-step
 * exchange on a CAN bus (gd_transport_can.c, --transport can:URL).  A daemon opens a
 * transport with its handlers, sends with gd_send_*, and waits or drains; the transport
 * decodes, and refuses (and counts in rx_bad_decode, and by reason) every datagram or
 * frame that is not part of exactly one well-formed message of its channel's type, so
 * that a handler only ever sees a decoded message (whose values it still checks:
 * gd_wire.h), whichever way it came.  With gd_transport_log the daemon keeps its own
 * LCM event log of every message it sends on LCM (gd_log.h).
 *
 * Over CAN the axis states, the forces and the run controls (STOP, RESUME: they must stay
 * in order with the axis states) travel as the frames of gd_canmsg.h; the status
 * heartbeat and the surface snapshots stay on LCM, the supervisory channel
 * (docs/cantransport.md).
 */
#ifndef GD_TRANSPORT_H
#define GD_TRANSPORT_H

#include "gd_common.h"
#include "gd_udpm.h" /* GD_DEFAULT_URL */
#include "grindmsg_axis_state_t.h"
#include "grindmsg_daemon_status_t.h"
#include "grindmsg_process_force_t.h"
#include "grindmsg_run_control_t.h"
#include "grindmsg_surface_snapshot_t.h"

/* --transport: "lcm" (the default), "can:URL" with a gd_can URL, or "can:BUS", short for
 * can:socketcand:127.0.0.1:29536/BUS (grind-canbus's default port). */
#define GD_TRANSPORT_HELP "lcm (default), or can:BUS (grind-canbus on 127.0.0.1:29536) or can:URL (a gd_can URL)"
#define GD_CANBUS_DEFAULT "socketcand:127.0.0.1:29536/"

struct gd_cantransport;
struct gd_udpm;
struct gd_log;

/* What a daemon wants to hear; a NULL handler: the channel is not subscribed. */
typedef struct gd_handlers {
  void* user;
  void (*axis)(void* user, const grindmsg_axis_state_t* m);
  void (*force)(void* user, const grindmsg_process_force_t* m);
  void (*status)(void* user, const grindmsg_daemon_status_t* m);
  void (*control)(void* user, const grindmsg_run_control_t* m);
} gd_handlers;

typedef struct gd_transport {
  struct gd_udpm* udpm;         /* LCM's wire, the daemon's own sockets */
  struct gd_log* log;           /* the daemon's event log (NULL: none) */
  struct gd_cantransport* can;  /* the per-step messages on CAN (NULL: all on LCM) */
  int sigfd;                    /* the self-pipe of gd_signals_install */
  int interrupted;              /* a SIGINT or SIGTERM arrived */
  gd_counters* k;               /* rx_bad_decode is counted here */
  gd_handlers h;
  double spin_s;                /* gd_transport_wait polls this long before it blocks */
} gd_transport;

/* LCM at url, and the CAN bus of spec (a --transport value; NULL or "lcm": none); 0, or
 * GRIND_EIO (GRIND_EINVAL: a bad spec) with a message naming the URL. */
int gd_transport_open(gd_transport* t, const char* url, const char* spec, int sigfd,
                      gd_counters* k, const gd_handlers* h, char* err, size_t errsz);
/* A daemon's start: SIGINT/SIGTERM through the self-pipe (gd_signals_install), the
 * transport opened with handlers called with user; 0 or GRIND_EIO with a message. */
int gd_transport_start(gd_transport* t, const char* url, const char* spec, gd_counters* k,
                       const gd_handlers* h, void* user, char* err, size_t errsz);
/* From now on every message sent on LCM is also written to the LCM event log at path
 * (gd_log.h); 0 or GRIND_EIO with a message. */
int gd_transport_log(gd_transport* t, const char* path, char* err, size_t errsz);
/* Closes the log (what is left written and flushed; k->log_* final): 0, or GRIND_EIO when
 * an event was not written.  Sends after it are not logged.  No log: 0. */
int gd_transport_log_close(gd_transport* t);
void gd_transport_close(gd_transport* t);
/* Waits up to timeout_s for a datagram, a frame or a signal and handles what is waiting
 * (at most GD_TRANSPORT_BATCH datagrams: a flood cannot hold a daemon here): 1 something
 * came (a message, or a datagram refused or ignored), 0 nothing, -1 a signal
 * (t->interrupted is set). */
#define GD_TRANSPORT_BATCH 64
int gd_transport_wait(gd_transport* t, double timeout_s);
/* Handles what is already waiting, without blocking, but at most GD_TRANSPORT_DRAIN
 * datagrams (the rest waits for the next call): how many were read, or -1 on a signal. */
#define GD_TRANSPORT_DRAIN 1024
int gd_transport_drain(gd_transport* t);

/* One received datagram of n bytes through the whole receive path (gd_udpm_take, then the
 * channel, size and fingerprint checks and the lcm-gen decoder, then the handler): what
 * gd_transport_wait does with each datagram, without a socket (tests/fuzz). */
void gd_transport_datagram(gd_transport* t, const unsigned char* buf, size_t n);

/* Send; the utime fields are stamped here. */
void gd_send_axis(gd_transport* t, grindmsg_axis_state_t* m);
void gd_send_force(gd_transport* t, grindmsg_process_force_t* m);
void gd_send_control(gd_transport* t, grindmsg_run_control_t* m);
void gd_send_surface(gd_transport* t, grindmsg_surface_snapshot_t* m);
/* A daemon_status_t from the counters (the heartbeat). */
void gd_send_status(gd_transport* t, const char* name, int state, int64_t step,
                    const char* message);

/* ---- the CAN back end (gd_transport_can.c), for gd_transport_lcm.c ---------------- */

/* Connects to the bus of a can:... spec; 0 or a GRIND_E* code with a message. */
int gd_cantransport_open(gd_transport* t, const char* spec, char* err, size_t errsz);
void gd_cantransport_close(gd_transport* t);
/* The descriptor to select on, -1 once the bus is gone. */
int gd_cantransport_fd(const gd_transport* t);
/* Reads every frame already waiting, without blocking, and hands each message completed
 * to its handler; how many. */
int gd_cantransport_handle(gd_transport* t);
/* Encodes and sends (a value out of its field's range: not sent, counted, said once). */
void gd_cantransport_send(gd_transport* t, int kind, const void* msg);

#endif /* GD_TRANSPORT_H */
