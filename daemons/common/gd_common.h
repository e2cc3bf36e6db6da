/*
 * gd_common.h -- what both co-simulation daemons share: the effects of the run
 * configuration file (libgrind parses the rest), signals through a self-pipe, systemd
 * notification, clocks and the status counters.
 *
 * The daemons are thin: every number comes from libgrind.  What lives here is the
 * plumbing a real daemon needs and that must be the same in both (so that a run
 * configuration means the same thing to each, and a status message counts the same
 * things), kept out of the two main.c files.
 */
#ifndef GD_COMMON_H
#define GD_COMMON_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include <lcm/lcm.h>

#include "grind/dynamics.h"
#include "grind/grind.h"
#include "grind/loop.h"
#include "grind/runconf.h"

/* Decodes an LCM message of `type` from a handler's buffer into *msg; true only when
 * the whole datagram is exactly one well-formed message (untrusted input: a short,
 * long or malformed payload is refused, and the caller counts it). */
#define GD_DECODE(type, rb, msg) \
  (type##_decode((rb)->data, 0, (int)(rb)->data_size, (msg)) == (int)(rb)->data_size)

/* process_force_t's out[] and raw[] are grind_output arrays (grind_output_to_array). */
_Static_assert(GRIND_OUT_N == 9, "process_force_t.lcm's arrays hold GRIND_OUT_N doubles");

#define GD_CH_AXIS "GRIND_AXIS_STATE"
#define GD_CH_FORCE "GRIND_PROCESS_FORCE"
#define GD_CH_STATUS "GRIND_STATUS"
#define GD_CH_CONTROL "GRIND_RUN_CONTROL"
#define GD_CH_SURFACE "GRIND_SURFACE"
#define GD_DEFAULT_URL "udpm://239.255.76.67:7667?ttl=0"

/* ---- run configuration file --------------------------------------------------------
 * Parsed by libgrind (grind/runconf.h: the lines, the cfg.* model, the passes and the
 * machine's structure; grind/effect.h: the effect lines), the same parser ./grind sim
 * and ./grind identify use. */

/* ---- signals, clocks, systemd ------------------------------------------------------ */

/* Installs SIGINT/SIGTERM handlers writing to a self-pipe; returns its read end (-1 on
 * failure).  SIGPIPE is ignored. */
int gd_signals_install(void);
/* 1 once SIGINT or SIGTERM arrived (drains the pipe). */
int gd_signal_pending(int fd);

int64_t gd_utime(void);           /* CLOCK_REALTIME, microseconds (utime fields) */
double gd_mono_s(void);           /* CLOCK_MONOTONIC, seconds */

/* READY=1 / WATCHDOG=1 / STATUS=... through libsystemd when NOTIFY_SOCKET is set; a no-op
 * otherwise (and when built without libsystemd). */
void gd_notify(const char* state);
/* Whether systemd asked for a watchdog (WATCHDOG_USEC, WATCHDOG_PID), and its period in
 * seconds (0 if not). */
double gd_watchdog_s(void);
/* Sends WATCHDOG=1 when half the watchdog period has passed since the last one; nothing
 * when no watchdog was asked for (a notify socket nobody reads must not fill up and
 * block a daemon).  Call at least as often as that. */
void gd_watchdog_tick(void);

/* ---- status ------------------------------------------------------------------------ */

typedef struct gd_counters {
  int64_t rx_ok, rx_bad_decode, rx_bad_value, rx_bad_step, rx_duplicate;
  int64_t tx_retransmit, deadline_misses, late, lost, process_warnings;
} gd_counters;

/* Publishes a daemon_status_t on GRIND_STATUS. */
void gd_publish_status(lcm_t* lcm, const char* name, int state, int64_t step,
                       const gd_counters* k, const char* message);
/* Writes the same as JSON to path (atomically: path.tmp then rename); extra is a JSON
 * fragment of further members ("" for none). */
int gd_write_status_json(const char* path, const char* name, int state, int64_t step,
                         const gd_counters* k, const char* message, const char* extra);

/* 1 if every one of the n doubles is finite. */
int gd_all_finite(const double* v, int n);

#endif /* GD_COMMON_H */

/* ---- soft real-time mode ----------------------------------------------------------- */

/* mlockall(MCL_CURRENT|MCL_FUTURE) and SCHED_FIFO at prio; a one-line warning to stderr
 * for each that is not permitted (never a failure).  Returns a bit set: 1 locked, 2 FIFO. */
int gd_rt_setup(const char* name, int prio);

/* A fixed-period loop on absolute CLOCK_MONOTONIC deadlines (clock_nanosleep
 * TIMER_ABSTIME).  Every wake-up's latency (wake - deadline) is measured; a wake-up later
 * than the next deadline (latency > period) is a deadline miss; the loop then goes on
 * at the next deadline still ahead (the ones passed over are counted as skipped), so a
 * stall is not followed by a burst of empty periods.  Latencies are kept (up
 * to cap samples, preallocated) for the percentiles of the final report. */
typedef struct gd_rt {
  int64_t period_ns;
  int64_t deadline_ns;   /* the deadline slept to last */
  int64_t periods;       /* wake-ups so far */
  int64_t misses;        /* wake-ups with latency > period */
  int64_t skipped;       /* deadlines passed over after a miss (no catch-up burst) */
  int64_t max_lat_ns;
  int32_t* lat_ns;       /* latency samples (clamped to INT32_MAX ns) */
  int64_t cap, n;
} gd_rt;

int gd_rt_init(gd_rt* r, int64_t period_ns, int64_t cap);
void gd_rt_free(gd_rt* r);
int64_t gd_mono_ns(void);
/* (Re)starts the deadlines at multiples of the period plus phase_ns on CLOCK_MONOTONIC
 * (both daemons share the clock: the dynamics wakes at phase 0, the process daemon half a
 * period later, so each finds the other's message of the period waiting).  Call after
 * gd_rt_setup (mlockall can take milliseconds). */
void gd_rt_start(gd_rt* r, int64_t phase_ns);
/* Sleeps to the next deadline; returns the wake-up latency in ns. */
int64_t gd_rt_wait(gd_rt* r);
/* JSON members (no braces): periods, misses, the misses recounted from the samples,
 * latency p50/p99/max in us.  Sorts the samples. */
void gd_rt_json(gd_rt* r, char* buf, size_t bufsz);
