/*
 * gd_transport_lcm.c -- the daemons' transport over LCM (see gd_transport.h), and the
 * dispatch to the CAN back end (gd_transport_can.c) for the per-step messages when the
 * daemon runs with --transport can:URL: then the axis states, forces and run controls
 * are neither subscribed to nor published on LCM.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <sys/select.h>
#include <unistd.h>

#include <lcm/lcm.h>

#include "gd_canmsg.h"
#include "gd_transport.h"

#define CH_AXIS "GRIND_AXIS_STATE"
#define CH_FORCE "GRIND_PROCESS_FORCE"
#define CH_STATUS "GRIND_STATUS"
#define CH_CONTROL "GRIND_RUN_CONTROL"
#define CH_SURFACE "GRIND_SURFACE"

/* One handler per type: decode exactly one whole message (untrusted input: a short, long
 * or malformed payload is refused and counted), then hand it on. */
#define GD_HANDLER(type, field)                                                        \
  static void on_##field(const lcm_recv_buf_t* rb, const char* ch, void* user) {       \
    gd_transport* t = user;                                                            \
    grindmsg_##type m;                                                                 \
    if (grindmsg_##type##_decode(rb->data, 0, (int)rb->data_size, &m) != (int)rb->data_size) { \
      t->k->rx_bad_decode++;                                                           \
      return;                                                                          \
    }                                                                                  \
    t->h.field(t->h.user, &m);                                                         \
  }
GD_HANDLER(axis_state_t, axis)
GD_HANDLER(process_force_t, force)
GD_HANDLER(daemon_status_t, status)
GD_HANDLER(run_control_t, control)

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
  lcm_t* lcm = lcm_create(url);
  if (!lcm) {
    snprintf(err, errsz, "cannot open LCM at %s", url);
    gd_cantransport_close(t);
    return GRIND_EIO;
  }
  t->lcm = lcm;
  if (h->axis && !can) lcm_subscribe(lcm, CH_AXIS, on_axis, t);
  if (h->force && !can) lcm_subscribe(lcm, CH_FORCE, on_force, t);
  if (h->status) lcm_subscribe(lcm, CH_STATUS, on_status, t);
  if (h->control && !can) lcm_subscribe(lcm, CH_CONTROL, on_control, t);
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

void gd_transport_close(gd_transport* t) {
  if (t->lcm) lcm_destroy(t->lcm);
  t->lcm = NULL;
  gd_cantransport_close(t);
}

int gd_transport_wait(gd_transport* t, double timeout_s) {
  /* frames the CAN layer has buffered do not make its descriptor readable */
  if (t->can && gd_cantransport_handle(t) > 0) return 1;
  int lfd = lcm_get_fileno(t->lcm), cfd = gd_cantransport_fd(t);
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
  if (r <= 0) return 0; /* timeout, or EINTR: the signal shows in the pipe next time */
  if (FD_ISSET(t->sigfd, &fds) && gd_signal_pending(t->sigfd)) {
    t->interrupted = 1;
    return -1;
  }
  int handled = 0;
  if (FD_ISSET(lfd, &fds)) {
    lcm_handle(t->lcm);
    handled = 1;
  }
  if (cfd >= 0 && FD_ISSET(cfd, &fds) && gd_cantransport_handle(t) > 0) handled = 1;
  return handled;
}

int gd_transport_drain(gd_transport* t) {
  int n = 0, r;
  while ((r = gd_transport_wait(t, 0)) > 0) n++;
  return r < 0 ? -1 : n;
}

void gd_send_axis(gd_transport* t, grindmsg_axis_state_t* m) {
  m->utime = gd_utime();
  if (t->can) gd_cantransport_send(t, GD_CANMSG_AXIS, m);
  else grindmsg_axis_state_t_publish(t->lcm, CH_AXIS, m);
}

void gd_send_force(gd_transport* t, grindmsg_process_force_t* m) {
  m->utime = gd_utime();
  if (t->can) gd_cantransport_send(t, GD_CANMSG_FORCE, m);
  else grindmsg_process_force_t_publish(t->lcm, CH_FORCE, m);
}

void gd_send_control(gd_transport* t, grindmsg_run_control_t* m) {
  m->utime = gd_utime();
  if (t->can) gd_cantransport_send(t, GD_CANMSG_CONTROL, m);
  else grindmsg_run_control_t_publish(t->lcm, CH_CONTROL, m);
}

void gd_send_surface(gd_transport* t, grindmsg_surface_snapshot_t* m) {
  m->utime = gd_utime();
  grindmsg_surface_snapshot_t_publish(t->lcm, CH_SURFACE, m);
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
  grindmsg_daemon_status_t_publish(t->lcm, CH_STATUS, &st);
}
