/*
 * gd_common.c -- the daemons' shared plumbing (see gd_common.h).
 */
#define _POSIX_C_SOURCE 200809L
#include "gd_common.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#ifdef GD_HAVE_SYSTEMD
#include <systemd/sd-daemon.h>
#endif


#ifdef SCHED_RESET_ON_FORK
#define GD_SCHED_RESET_ON_FORK SCHED_RESET_ON_FORK
#else
#define GD_SCHED_RESET_ON_FORK 0x40000000 /* Linux's value (sched.h hides it without _GNU_SOURCE) */
#endif


/* ---- configuration ---------------------------------------------------------------- */

int gd_all_finite(const double* v, int n) {
  for (int i = 0; i < n; i++)
    if (!isfinite(v[i])) return 0;
  return 1;
}

/* ---- signals ----------------------------------------------------------------------- */

static int sig_pipe[2] = {-1, -1};

static void on_signal(int sig) {
  int saved = errno;
  unsigned char b = (unsigned char)sig;
  if (write(sig_pipe[1], &b, 1) < 0) { /* pipe full: a signal is pending anyway */ }
  errno = saved;
}

int gd_signals_install(void) {
  if (pipe(sig_pipe) < 0) return -1;
  for (int i = 0; i < 2; i++) {
    fcntl(sig_pipe[i], F_SETFL, fcntl(sig_pipe[i], F_GETFL) | O_NONBLOCK);
    fcntl(sig_pipe[i], F_SETFD, FD_CLOEXEC);
  }
  struct sigaction sa;
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, NULL);
  sigaction(SIGTERM, &sa, NULL);
  signal(SIGPIPE, SIG_IGN);
  return sig_pipe[0];
}

int gd_signal_pending(int fd) {
  unsigned char b[16];
  int got = 0;
  while (read(fd, b, sizeof b) > 0) got = 1;
  return got;
}

int64_t gd_utime(void) {
  struct timespec ts;
  clock_gettime(CLOCK_REALTIME, &ts);
  return (int64_t)ts.tv_sec * 1000000 + ts.tv_nsec / 1000;
}

double gd_mono_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

void gd_notify(const char* state) {
#ifdef GD_HAVE_SYSTEMD
  if (getenv("NOTIFY_SOCKET")) sd_notify(0, state);
#else
  (void)state;
#endif
}

double gd_watchdog_s(void) {
#ifdef GD_HAVE_SYSTEMD
  uint64_t usec = 0;
  if (sd_watchdog_enabled(0, &usec) > 0) return 1e-6 * (double)usec;
#endif
  return 0;
}

void gd_watchdog_tick(void) {
  static double interval = -1, next = 0;
  if (interval < 0) interval = 0.5 * gd_watchdog_s();
  if (interval <= 0) return;
  double now = gd_mono_s();
  if (now < next) return;
  gd_notify("WATCHDOG=1");
  next = now + interval;
}

/* ---- status ------------------------------------------------------------------------ */

const char* const gd_channel_names[GD_CHANNELS] = {
    "GRIND_AXIS_STATE", "GRIND_PROCESS_FORCE", "GRIND_STATUS", "GRIND_RUN_CONTROL",
    "GRIND_SURFACE"};
const char* const gd_refused_names[GD_REFUSED_N] = {
    "oversize", "truncated", "fragment", "bad_magic", "no_terminator", "bad_channel",
    "wrong_size", "bad_fingerprint"};

static void json_string(FILE* f, const char* s) {
  fputc('"', f);
  for (; s && *s; s++) {
    unsigned char ch = (unsigned char)*s;
    if (ch == '"' || ch == '\\') fprintf(f, "\\%c", ch);
    else if (ch < 0x20) fprintf(f, "\\u%04x", ch);
    else fputc(ch, f);
  }
  fputc('"', f);
}

static const char* state_name(int state) {
  static const char* names[] = {"starting", "ready", "running", "done", "safe_stop", "error"};
  return state >= 0 && state <= 5 ? names[state] : "unknown";
}

int gd_write_status_json(const char* path, const char* name, int state, int64_t step,
                         const gd_counters* k, const char* message, const char* extra) {
  char tmp[600];
  snprintf(tmp, sizeof tmp, "%s.tmp", path);
  FILE* f = fopen(tmp, "w");
  if (!f) return GRIND_EIO;
  fprintf(f, "{\n  \"name\": ");
  json_string(f, name);
  fprintf(f, ",\n  \"pid\": %d,\n  \"state\": \"%s\",\n  \"step\": %lld,\n", (int)getpid(),
          state_name(state), (long long)step);
  fprintf(f, "  \"rx_ok\": %lld,\n  \"rx_bad_decode\": %lld,\n  \"rx_bad_value\": %lld,\n"
             "  \"rx_bad_step\": %lld,\n  \"rx_duplicate\": %lld,\n  \"tx_retransmit\": %lld,\n"
             "  \"deadline_misses\": %lld,\n  \"late\": %lld,\n  \"lost\": %lld,\n"
             "  \"process_warnings\": %lld,\n  \"message\": ",
          (long long)k->rx_ok, (long long)k->rx_bad_decode, (long long)k->rx_bad_value,
          (long long)k->rx_bad_step, (long long)k->rx_duplicate, (long long)k->tx_retransmit,
          (long long)k->deadline_misses, (long long)k->late, (long long)k->lost,
          (long long)k->process_warnings);
  json_string(f, message);
  fprintf(f, ",\n  \"wait_s\": %.6f,\n  \"waits\": %lld,\n  \"spin_hits\": %lld", k->wait_s,
          (long long)k->waits, (long long)k->spin_hits);
  if (k->can)
    fprintf(f, ",\n  \"can\": {\"rx_frames\": %lld, \"ignored\": %lld, \"bad_frame\": %lld, "
               "\"bad_sequence\": %lld, \"sets_dropped\": %lld, \"bad_payload\": %lld, "
               "\"rx_messages\": %lld, \"tx_frames\": %lld, \"tx_refused\": %lld, "
               "\"tx_errors\": %lld, \"broken\": %s}",
            (long long)k->can_rx_frames, (long long)k->can_ignored, (long long)k->can_bad_frame,
            (long long)k->can_bad_sequence, (long long)k->can_sets_dropped,
            (long long)k->can_bad_payload, (long long)k->can_rx_messages,
            (long long)k->can_tx_frames, (long long)k->can_tx_refused,
            (long long)k->can_tx_errors, k->can_broken ? "true" : "false");
  if (k->udpm) {
    fprintf(f, ",\n  \"udpm\": {\"datagrams\": %lld, \"delivered\": %lld, \"ignored\": %lld, "
               "\"refused\": {", (long long)k->udpm_datagrams, (long long)k->udpm_delivered,
            (long long)k->udpm_ignored);
    for (int i = 0; i < GD_REFUSED_N; i++)
      fprintf(f, "%s\"%s\": %lld", i ? ", " : "", gd_refused_names[i],
              (long long)k->udpm_refused[i]);
    fprintf(f, "}, \"kernel_dropped\": %lld, \"recv_errors\": %lld, \"tx_errors\": %lld, "
               "\"rcvbuf\": %d}",
            (long long)k->udpm_kernel_dropped, (long long)k->udpm_recv_errors,
            (long long)k->udpm_tx_errors, k->udpm_rcvbuf);
  }
  if (k->log) {
    fprintf(f, ",\n  \"log\": {\"events\": %lld, \"written\": %lld, \"failed\": %lld, "
               "\"waits\": %lld, \"wait_max_us\": %.1f, \"error\": ",
            (long long)k->log_events, (long long)k->log_written, (long long)k->log_failed,
            (long long)k->log_waits, 1e-3 * (double)k->log_wait_max_ns);
    json_string(f, k->log_error);
    fprintf(f, ", \"channels\": {");
    for (int i = 0; i < GD_CHANNELS; i++)
      fprintf(f, "%s\"%s\": %lld", i ? ", " : "", gd_channel_names[i],
              (long long)k->log_channel[i]);
    fprintf(f, "}}");
  }
  fprintf(f, "%s%s\n}\n", extra && *extra ? ",\n" : "", extra ? extra : "");
  int bad = ferror(f);
  if (fclose(f) != 0 || bad) return GRIND_EIO;
  return rename(tmp, path) == 0 ? GRIND_OK : GRIND_EIO;
}

/* ---- soft real-time mode ----------------------------------------------------------- */

#include <sched.h>
#include <sys/mman.h>

int gd_rt_setup(const char* name, int prio) {
  int got = 0;
  if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) got |= 1;
  else fprintf(stderr, "%s: warning: mlockall not permitted (%s): memory not locked\n", name,
               strerror(errno));
  struct sched_param sp;
  memset(&sp, 0, sizeof sp);
  sp.sched_priority = prio;
  /* SCHED_RESET_ON_FORK: a child (grind-processd's checkpoint writer) runs SCHED_OTHER and
   * cannot starve the loop that forked it. */
  if (sched_setscheduler(0, SCHED_FIFO | GD_SCHED_RESET_ON_FORK, &sp) == 0) got |= 2;
  else fprintf(stderr, "%s: warning: SCHED_FIFO not permitted (%s): running SCHED_OTHER\n",
               name, strerror(errno));
  return got;
}

int64_t gd_mono_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

int gd_rt_init(gd_rt* r, int64_t period_ns, int64_t cap) {
  memset(r, 0, sizeof *r);
  r->period_ns = period_ns;
  r->cap = cap > 0 ? cap : 1;
  r->lat_ns = calloc((size_t)r->cap, sizeof *r->lat_ns);
  if (!r->lat_ns) return GRIND_ENOMEM;
  memset(r->lat_ns, 0, (size_t)r->cap * sizeof *r->lat_ns); /* touch: resident when locked */
  gd_rt_start(r, 0);
  return 0;
}

void gd_rt_start(gd_rt* r, int64_t phase_ns) {
  int64_t now = gd_mono_ns();
  int64_t d = (now / r->period_ns) * r->period_ns + phase_ns; /* the first wait: d + period */
  while (d + r->period_ns <= now) d += r->period_ns;
  r->deadline_ns = d;
}

void gd_rt_free(gd_rt* r) {
  free(r->lat_ns);
  r->lat_ns = NULL;
}

int64_t gd_rt_wait(gd_rt* r) {
  r->deadline_ns += r->period_ns;
  struct timespec ts = {(time_t)(r->deadline_ns / 1000000000),
                        (long)(r->deadline_ns % 1000000000)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
  }
  int64_t lat = gd_mono_ns() - r->deadline_ns;
  if (lat < 0) lat = 0;
  r->periods++;
  if (lat > r->period_ns) { /* missed: skip to the next future deadline, no catch-up burst */
    r->misses++;
    r->skipped += lat / r->period_ns;
    r->deadline_ns += (lat / r->period_ns) * r->period_ns;
  }
  if (lat > r->max_lat_ns) r->max_lat_ns = lat;
  gd_hist_add(&r->lat_hist, 1e-9 * (double)lat);
  if (r->n < r->cap) r->lat_ns[r->n++] = lat > INT32_MAX ? INT32_MAX : (int32_t)lat;
  return lat;
}

const double gd_hist_edges_ms[GD_HIST_N - 1] = {0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 1000};

void gd_hist_add(gd_hist* h, double seconds) {
  double ms = 1e3 * seconds;
  int i = 0;
  while (i < GD_HIST_N - 1 && !(ms <= gd_hist_edges_ms[i])) i++;
  h->count[i]++;
  h->n++;
  if (seconds > h->max_s) h->max_s = seconds;
}

void gd_hist_json(const gd_hist* h, const char* key, char* buf, size_t bufsz) {
  size_t k = 0;
  k += (size_t)snprintf(buf + k, bufsz - k, "\"%s\": {\"edges_ms\": [", key);
  for (int i = 0; i < GD_HIST_N - 1 && k < bufsz; i++)
    k += (size_t)snprintf(buf + k, bufsz - k, "%s%g", i ? ", " : "", gd_hist_edges_ms[i]);
  if (k < bufsz) k += (size_t)snprintf(buf + k, bufsz - k, "], \"counts\": [");
  for (int i = 0; i < GD_HIST_N && k < bufsz; i++)
    k += (size_t)snprintf(buf + k, bufsz - k, "%s%lld", i ? ", " : "", (long long)h->count[i]);
  if (k < bufsz) snprintf(buf + k, bufsz - k, "], \"max_ms\": %.3f}", 1e3 * h->max_s);
}

void gd_hold_init(gd_hold* h, double hold_ms, int hold_periods, double period_s) {
  memset(h, 0, sizeof *h);
  h->by_periods = hold_ms < 0;
  h->hold_periods = hold_periods;
  h->hold_s = h->by_periods ? hold_periods * period_s : 1e-3 * hold_ms;
  h->last_rx_s = -1;
}

void gd_hold_fresh(gd_hold* h, double now_s) {
  if (h->last_rx_s >= 0) gd_hist_add(&h->gaps, now_s - h->last_rx_s);
  h->last_rx_s = now_s;
  h->silence_s = 0;
}

int gd_hold_expired(gd_hold* h, double now_s, int held) {
  if (h->last_rx_s < 0) return 0;
  h->silence_s = now_s - h->last_rx_s;
  return h->by_periods ? held > h->hold_periods : h->silence_s > h->hold_s;
}

void gd_hold_describe(const gd_hold* h, char* buf, size_t bufsz) {
  if (h->by_periods)
    snprintf(buf, bufsz, "%d periods (%g ms)", h->hold_periods, 1e3 * h->hold_s);
  else
    snprintf(buf, bufsz, "%g ms", 1e3 * h->hold_s);
}

void gd_hold_json(const gd_hold* h, char* buf, size_t bufsz) {
  char hist[400], per[24];
  gd_hist_json(&h->gaps, "rt_peer_gap_hist", hist, sizeof hist);
  if (h->by_periods) snprintf(per, sizeof per, "%d", h->hold_periods);
  else snprintf(per, sizeof per, "null");
  snprintf(buf, bufsz, "  \"rt_hold_ms\": %.3f,\n  \"rt_hold_periods\": %s,\n"
           "  \"rt_peer_silence_ms\": %.3f,\n  %s", 1e3 * h->hold_s, per, 1e3 * h->silence_s,
           hist);
}

static int cmp_i32(const void* a, const void* b) {
  int32_t x = *(const int32_t*)a, y = *(const int32_t*)b;
  return (x > y) - (x < y);
}

void gd_rt_json(gd_rt* r, char* buf, size_t bufsz) {
  int64_t recount = 0;
  for (int64_t i = 0; i < r->n; i++) recount += r->lat_ns[i] > r->period_ns;
  qsort(r->lat_ns, (size_t)r->n, sizeof *r->lat_ns, cmp_i32);
  double p50 = r->n ? 1e-3 * r->lat_ns[r->n / 2] : 0;
  double p99 = r->n ? 1e-3 * r->lat_ns[(r->n * 99) / 100 < r->n ? (r->n * 99) / 100 : r->n - 1] : 0;
  char hist[400];
  gd_hist_json(&r->lat_hist, "rt_latency_hist", hist, sizeof hist);
  snprintf(buf, bufsz,
           "  \"rt_period_us\": %.3f,\n  \"rt_periods\": %lld,\n  \"rt_deadline_misses\": %lld,\n"
           "  \"rt_misses_recounted_from_samples\": %lld,\n  \"rt_samples\": %lld,\n"
           "  \"rt_periods_skipped\": %lld,\n"
           "  \"rt_latency_p50_us\": %.3f,\n  \"rt_latency_p99_us\": %.3f,\n"
           "  \"rt_latency_max_us\": %.3f,\n  %s",
           1e-3 * (double)r->period_ns, (long long)r->periods, (long long)r->misses,
           (long long)recount, (long long)r->n, (long long)r->skipped, p50, p99,
           1e-3 * (double)r->max_lat_ns, hist);
}
