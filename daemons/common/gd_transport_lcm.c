/*
 * gd_transport_lcm.c -- the daemons' transport over LCM (see gd_transport.h), and the
 * dispatch to the CAN back end (gd_transport_can.c) for the per-step messages when the
 * daemon runs with --transport can:URL: then the axis states, forces and run controls
 * are neither listened to nor published on LCM.
 *
 * LCM's wire is read and written on the daemon's own sockets (gd_udpm.h), not through
 * liblcm's receive thread: only small messages ("LC02") of the channels listened to, of
 * exactly their type's size and fingerprint, reach the lcm-gen decoders and then the
 * handlers; every other datagram is counted by reason and dropped.  liblcm's fragment
 * reassembly, which a single crafted datagram crashes, never sees one.
 */
#define _POSIX_C_SOURCE 200809L
#include <sched.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <unistd.h>

#include "gd_canmsg.h"
#include "gd_log.h"
#include "gd_transport.h"
#include "gd_udpm.h"

/* One deliverer per type: the payload is exactly the type's size (fixed-size types);
 * decode it (a wrong fingerprint is refused and counted), then hand it on. */
#define GD_DELIVER(type, field)                                                        \
  static void deliver_##field(gd_transport* t, const unsigned char* p, size_t n) {     \
    grindmsg_##type m;                                                                 \
    if (grindmsg_##type##_decode(p, 0, (int)n, &m) != (int)n) {                        \
      t->k->udpm_refused[GD_REFUSED_BAD_FINGERPRINT]++;                                \
      t->k->rx_bad_decode++;                                                           \
      return;                                                                          \
    }                                                                                  \
    t->k->udpm_delivered++;                                                            \
    t->h.field(t->h.user, &m);                                                         \
  }
GD_DELIVER(axis_state_t, axis)
GD_DELIVER(process_force_t, force)
GD_DELIVER(daemon_status_t, status)
GD_DELIVER(run_control_t, control)

/* The encoded size of each channel's type (all are fixed size). */
static int encoded_size(int ch) {
  static const grindmsg_axis_state_t a;
  static const grindmsg_process_force_t f;
  static const grindmsg_daemon_status_t s;
  static const grindmsg_run_control_t c;
  static const grindmsg_surface_snapshot_t z;
  switch (ch) {
    case GD_CH_AXIS: return grindmsg_axis_state_t_encoded_size(&a);
    case GD_CH_FORCE: return grindmsg_process_force_t_encoded_size(&f);
    case GD_CH_STATUS: return grindmsg_daemon_status_t_encoded_size(&s);
    case GD_CH_CONTROL: return grindmsg_run_control_t_encoded_size(&c);
    default: return grindmsg_surface_snapshot_t_encoded_size(&z);
  }
}

/* Whether the daemon listens to channel ch on LCM. */
static int listens(const gd_transport* t, int ch) {
  switch (ch) {
    case GD_CH_AXIS: return t->h.axis && !t->can;
    case GD_CH_FORCE: return t->h.force && !t->can;
    case GD_CH_STATUS: return t->h.status != NULL;
    case GD_CH_CONTROL: return t->h.control && !t->can;
    default: return 0;
  }
}

/* A well-formed small message: to its deliverer, or ignored (another channel). */
static void dispatch(gd_transport* t, const char* channel, const unsigned char* p, size_t n) {
  int ch = 0;
  while (ch < GD_CHANNELS && strcmp(channel, gd_channel_names[ch]) != 0) ch++;
  if (ch == GD_CHANNELS || !listens(t, ch)) {
    t->k->udpm_ignored++;
    return;
  }
  if (n != (size_t)encoded_size(ch)) {
    t->k->udpm_refused[GD_REFUSED_WRONG_SIZE]++;
    t->k->rx_bad_decode++;
    return;
  }
  switch (ch) {
    case GD_CH_AXIS: deliver_axis(t, p, n); break;
    case GD_CH_FORCE: deliver_force(t, p, n); break;
    case GD_CH_STATUS: deliver_status(t, p, n); break;
    default: deliver_control(t, p, n); break;
  }
}

int gd_transport_open(gd_transport* t, const char* url, const char* spec, int sigfd,
                      gd_counters* k, const gd_handlers* h, char* err, size_t errsz) {
  memset(t, 0, sizeof *t);
  t->sigfd = sigfd;
  t->k = k;
  t->h = *h;
  int can = spec && strcmp(spec, "lcm") != 0;
  if (can) {
    int rc = gd_cantransport_open(t, spec, err, errsz);
    if (rc < 0) return rc;
  }
  if (!(t->udpm = calloc(1, sizeof *t->udpm))) {
    snprintf(err, errsz, "out of memory for the LCM transport");
    gd_cantransport_close(t);
    return GRIND_ENOMEM;
  }
  int rc = gd_udpm_open(t->udpm, url, k, err, errsz);
  if (rc < 0) {
    free(t->udpm);
    t->udpm = NULL;
    gd_cantransport_close(t);
    return rc;
  }
  return 0;
}

int gd_transport_start(gd_transport* t, const char* url, const char* spec, gd_counters* k,
                       const gd_handlers* h, void* user, char* err, size_t errsz) {
  int sigfd = gd_signals_install();
  if (sigfd < 0) {
    snprintf(err, errsz, "cannot install the signal handlers: %s", strerror(errno));
    return GRIND_EIO;
  }
  int rc = gd_transport_open(t, url, spec, sigfd, k, h, err, errsz);
  t->h.user = user;
  return rc;
}

int gd_transport_log(gd_transport* t, const char* path, char* err, size_t errsz) {
  if (t->log) gd_transport_log_close(t);
  t->log = gd_log_open(path, GD_LOG_RING_BYTES, t->k, err, errsz);
  return t->log ? 0 : GRIND_EIO;
}

int gd_transport_log_close(gd_transport* t) {
  int rc = gd_log_close(t->log);
  t->log = NULL;
  return rc;
}

void gd_transport_close(gd_transport* t) {
  gd_transport_log_close(t);
  if (t->udpm) {
    gd_udpm_close(t->udpm);
    free(t->udpm);
  }
  t->udpm = NULL;
  gd_cantransport_close(t);
}

void gd_transport_datagram(gd_transport* t, const unsigned char* buf, size_t n) {
  const char* channel;
  const unsigned char* p;
  size_t len;
  if (gd_udpm_take(t->k, buf, n, 0, &channel, &p, &len) == 1) dispatch(t, channel, p, len);
}

/* Reads up to max datagrams already waiting and hands each message on; how many. */
static int read_datagrams(gd_transport* t, int max) {
  int n = 0;
  const char* channel;
  const unsigned char* p;
  size_t len;
  while (n < max) {
    int r = gd_udpm_recv(t->udpm, t->k, &channel, &p, &len);
    if (r < 0) break;
    n++;
    if (r == 1) dispatch(t, channel, p, len);
  }
  return n;
}

/* Waits up to timeout_s and handles at most max datagrams: how many datagrams and
 * messages came, or -1 on a signal. */
static int poll_once(gd_transport* t, double timeout_s, int max) {
  /* frames the CAN layer has buffered do not make its descriptor readable */
  int canned = t->can ? gd_cantransport_handle(t) : 0;
  if (canned > 0) timeout_s = 0;
  int lfd = t->udpm->rx, cfd = gd_cantransport_fd(t);
  if (timeout_s < 0) timeout_s = 0;
  struct timeval tv = {(time_t)timeout_s,
                       (suseconds_t)((timeout_s - (double)(time_t)timeout_s) * 1e6)};
  fd_set fds;
  FD_ZERO(&fds);
  FD_SET(lfd, &fds);
  FD_SET(t->sigfd, &fds);
  int maxfd = lfd > t->sigfd ? lfd : t->sigfd;
  if (cfd >= 0) {
    FD_SET(cfd, &fds);
    if (cfd > maxfd) maxfd = cfd;
  }
  int r = select(maxfd + 1, &fds, NULL, NULL, &tv);
  if (r <= 0) return canned; /* timeout, or EINTR: the signal shows in the pipe next time */
  if (FD_ISSET(t->sigfd, &fds) && gd_signal_pending(t->sigfd)) {
    t->interrupted = 1;
    return -1;
  }
  int n = canned;
  if (FD_ISSET(lfd, &fds)) n += read_datagrams(t, max);
  if (cfd >= 0 && FD_ISSET(cfd, &fds)) n += gd_cantransport_handle(t);
  return n;
}

int gd_transport_wait(gd_transport* t, double timeout_s) {
  double t0 = gd_mono_s();
  int n = 0;
  t->k->waits++;
  if (t->spin_s > 0 && timeout_s > 0) {
    /* lockstep's answer usually comes within tens of microseconds: poll for it a short
     * while before sleeping (a sleep and its wake-up cost more than the wait), yielding
     * the core to the peer if it shares it */
    double spin = t->spin_s < timeout_s ? t->spin_s : timeout_s;
    while ((n = poll_once(t, 0, GD_TRANSPORT_BATCH)) == 0 && gd_mono_s() - t0 < spin)
      sched_yield();
    if (n > 0) t->k->spin_hits++;
    if (n == 0) n = poll_once(t, timeout_s - (gd_mono_s() - t0), GD_TRANSPORT_BATCH);
  } else {
    n = poll_once(t, timeout_s, GD_TRANSPORT_BATCH);
  }
  t->k->wait_s += gd_mono_s() - t0;
  return n < 0 ? -1 : n > 0;
}

int gd_transport_drain(gd_transport* t) {
  int n = 0, r;
  while (n < GD_TRANSPORT_DRAIN && (r = poll_once(t, 0, GD_TRANSPORT_DRAIN - n)) > 0) n += r;
  return r < 0 ? -1 : n;
}

/* One encoded message on LCM, and into the log. */
static void send_lcm(gd_transport* t, int ch, int64_t utime, const void* buf, int n) {
  if (n < 0) { /* cannot happen for these fixed-size types; counted if it does */
    t->k->udpm_tx_errors++;
    return;
  }
  gd_udpm_send(t->udpm, t->k, gd_channel_names[ch], buf, (size_t)n);
  if (t->log) gd_log_event(t->log, utime, ch, buf, (size_t)n);
}

#define GD_ENCODE_SEND(type, ch, m)                                                    \
  do {                                                                                 \
    unsigned char buf[GD_UDPM_MAX_PAYLOAD];                                            \
    send_lcm(t, ch, (m)->utime, buf, grindmsg_##type##_encode(buf, 0, sizeof buf, m));   \
  } while (0)

void gd_send_axis(gd_transport* t, grindmsg_axis_state_t* m) {
  m->utime = gd_utime();
  if (t->can) gd_cantransport_send(t, GD_CANMSG_AXIS, m);
  else GD_ENCODE_SEND(axis_state_t, GD_CH_AXIS, m);
}

void gd_send_force(gd_transport* t, grindmsg_process_force_t* m) {
  m->utime = gd_utime();
  if (t->can) gd_cantransport_send(t, GD_CANMSG_FORCE, m);
  else GD_ENCODE_SEND(process_force_t, GD_CH_FORCE, m);
}

void gd_send_control(gd_transport* t, grindmsg_run_control_t* m) {
  m->utime = gd_utime();
  if (t->can) gd_cantransport_send(t, GD_CANMSG_CONTROL, m);
  else GD_ENCODE_SEND(run_control_t, GD_CH_CONTROL, m);
}

void gd_send_surface(gd_transport* t, grindmsg_surface_snapshot_t* m) {
  m->utime = gd_utime();
  GD_ENCODE_SEND(surface_snapshot_t, GD_CH_SURFACE, m);
}

void gd_send_status(gd_transport* t, const char* name, int state, int64_t step,
                    const char* message) {
  const gd_counters* k = t->k;
  grindmsg_daemon_status_t st;
  memset(&st, 0, sizeof st);
  st.utime = gd_utime();
  st.step = step;
  strncpy((char*)st.name, name, sizeof st.name - 1);
  st.pid = (int32_t)getpid();
  st.state = state;
  st.rx_ok = k->rx_ok;
  st.rx_bad_decode = k->rx_bad_decode;
  st.rx_bad_value = k->rx_bad_value;
  st.rx_bad_step = k->rx_bad_step;
  st.rx_duplicate = k->rx_duplicate;
  st.tx_retransmit = k->tx_retransmit;
  st.deadline_misses = k->deadline_misses;
  st.late = k->late;
  st.lost = k->lost;
  st.process_warnings = k->process_warnings;
  strncpy((char*)st.message, message ? message : "", sizeof st.message - 1);
  GD_ENCODE_SEND(daemon_status_t, GD_CH_STATUS, &st);
}
