/*
 * gd_common.h -- the plumbing both co-simulation daemons share: signals through a
 * self-pipe, clocks, systemd notification, the status counters and report, and the
 * real-time period loop.
 *
 * The daemons are thin: every number comes from libgrind, the run configuration is
 * parsed by it (grind/runconf.h), the messages travel through gd_transport.h and are
 * packed and checked by gd_wire.h.  What lives here is what a real daemon needs and must
 * be the same in both (a status counts the same things in each).
 */
#ifndef GD_COMMON_H
#define GD_COMMON_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "grind/grind.h"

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

/* The LCM channels, in this order wherever they are counted (GD_CH_*). */
enum { GD_CH_AXIS, GD_CH_FORCE, GD_CH_STATUS, GD_CH_CONTROL, GD_CH_SURFACE, GD_CHANNELS };
extern const char* const gd_channel_names[GD_CHANNELS];

/* Why a datagram was refused (gd_udpm.h), in the order it is checked. */
enum {
  GD_REFUSED_OVERSIZE,        /* longer than any message of the daemons' can be */
  GD_REFUSED_TRUNCATED,       /* shorter than the 8-byte header */
  GD_REFUSED_FRAGMENT,        /* "LC03": a fragment of a large message (the daemons' never are) */
  GD_REFUSED_BAD_MAGIC,       /* neither "LC02" nor "LC03" */
  GD_REFUSED_NO_TERMINATOR,   /* no NUL ends the channel within 64 bytes or the datagram */
  GD_REFUSED_BAD_CHANNEL,     /* an empty channel, or bytes outside printable ASCII */
  GD_REFUSED_WRONG_SIZE,      /* a listened-to channel, a payload not its type's size */
  GD_REFUSED_BAD_FINGERPRINT, /* the right size, another type's fingerprint */
  GD_REFUSED_N
};
extern const char* const gd_refused_names[GD_REFUSED_N];

typedef struct gd_counters {
  int64_t rx_ok, rx_bad_decode, rx_bad_value, rx_bad_step, rx_duplicate;
  int64_t tx_retransmit, deadline_misses, late, lost, process_warnings;
  /* The CAN transport's frames (docs/cantransport.md; reported when can is set): received,
   * ignored (not the transport's), refused (bad frame, out of sequence, set dropped, bad
   * payload: their sum is in rx_bad_decode), messages completed; sent, messages refused
   * (a value outside its field's range), send errors; the bus gone. */
  int can;
  int64_t can_rx_frames, can_ignored, can_bad_frame, can_bad_sequence, can_sets_dropped;
  int64_t can_bad_payload, can_rx_messages, can_tx_frames, can_tx_refused, can_tx_errors;
  int can_broken;
  /* The LCM datagrams (gd_udpm.h; docs/cosim.md, "Untrusted input"; reported when udpm is
   * set): received, handed to a handler, ignored (well formed, on a channel not listened
   * to), refused by reason (GD_REFUSED_*: their sum is in rx_bad_decode), dropped by the
   * kernel for want of buffer (SO_RXQ_OVFL), receive and send errors; the receive buffer
   * the kernel granted. */
  int udpm;
  int64_t udpm_datagrams, udpm_delivered, udpm_ignored, udpm_refused[GD_REFUSED_N];
  int64_t udpm_kernel_dropped, udpm_recv_errors, udpm_tx_errors;
  int udpm_rcvbuf;
  /* The daemon's own event log (gd_log.h, --log FILE; reported when log is set): events
   * handed to it (per channel too), written and flushed, not written (a write failed: the
   * first error's text), waits for room in its buffer and the longest, in ns. */
  int log;
  int64_t log_events, log_written, log_failed, log_waits, log_wait_max_ns;
  int64_t log_channel[GD_CHANNELS];
  char log_error[160];
  /* Where a daemon's time goes (docs/cosim.md, "Lockstep speed"): seconds spent waiting
   * in gd_transport_wait (blocked or spinning), waits that ended with a message caught
   * while spinning (--spin-us), and waits in all. */
  double wait_s;
  int64_t waits, spin_hits;
} gd_counters;

/* Writes the status as JSON to path (atomically: path.tmp then rename); extra is a JSON
 * fragment of further members ("" for none).  0 or GRIND_EIO. */
int gd_write_status_json(const char* path, const char* name, int state, int64_t step,
                         const gd_counters* k, const char* message, const char* extra);

/* 1 if every one of the n doubles is finite. */
int gd_all_finite(const double* v, int n);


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
/* A histogram of durations (wake-up latencies, gaps between a peer's messages): counts in
 * fixed buckets whose upper edges are gd_hist_edges_ms (the last bucket is open), and the
 * largest value.  What a hold limit in time is chosen from (docs/cosim.md). */
#define GD_HIST_N 12
extern const double gd_hist_edges_ms[GD_HIST_N - 1];
typedef struct gd_hist {
  int64_t count[GD_HIST_N];
  int64_t n;
  double max_s;
} gd_hist;
void gd_hist_add(gd_hist* h, double seconds);
/* The JSON member "key": {"edges_ms": [...], "counts": [...], "max_ms": m} (no comma). */
void gd_hist_json(const gd_hist* h, const char* key, char* buf, size_t bufsz);

/* The real-time hold policy (docs/cosim.md, "Real time"): without a fresh message from
 * the peer a daemon goes on with the last one for at most hold_s seconds (--hold-ms, the
 * default GD_HOLD_MS_DEFAULT), or, when --hold-periods H is given instead, for at most H
 * periods; then a safe stop.  The gaps between fresh messages are counted in a histogram
 * (the statistics the default is chosen from). */
#define GD_HOLD_MS_DEFAULT 45.0
/* Lockstep: how long gd_transport_wait polls for the peer's answer before it sleeps
 * (--spin-us; docs/cosim.md, "Lockstep speed"). */
#define GD_SPIN_US_DEFAULT 0.0
typedef struct gd_hold {
  double hold_s;        /* the limit in time (H periods when by_periods) */
  int by_periods;       /* --hold-periods given: the limit counts periods */
  int hold_periods;
  double last_rx_s;     /* gd_mono_s() of the last fresh message; < 0: none yet */
  double silence_s;     /* time since it, at the last check */
  gd_hist gaps;         /* between consecutive fresh messages */
} gd_hold;
/* hold_ms < 0: by periods (hold_periods), else in time. */
void gd_hold_init(gd_hold* h, double hold_ms, int hold_periods, double period_s);
void gd_hold_fresh(gd_hold* h, double now_s);
/* 1 when a peer that has spoken has been silent past the limit (held: the periods without
 * a fresh message so far). */
int gd_hold_expired(gd_hold* h, double now_s, int held);
/* The limit in words, e.g. "25 ms" or "5 periods (5 ms)", for messages. */
void gd_hold_describe(const gd_hold* h, char* buf, size_t bufsz);
/* JSON members (no braces): rt_hold_ms, rt_hold_periods (null when in time),
 * rt_peer_silence_ms (at the end or the stop), rt_peer_gap_hist. */
void gd_hold_json(const gd_hold* h, char* buf, size_t bufsz);

typedef struct gd_rt {
  int64_t period_ns;
  int64_t deadline_ns;   /* the deadline slept to last */
  int64_t periods;       /* wake-ups so far */
  int64_t misses;        /* wake-ups with latency > period */
  int64_t skipped;       /* deadlines passed over after a miss (no catch-up burst) */
  int64_t max_lat_ns;
  int32_t* lat_ns;       /* latency samples (clamped to INT32_MAX ns) */
  int64_t cap, n;
  gd_hist lat_hist;      /* every wake-up's latency, also past cap */
} gd_rt;

/* 0 or GRIND_ENOMEM (the latency samples are taken here, touched so that they are resident
 * when memory is locked). */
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
 * latency p50/p99/max in us, the latency histogram (rt_latency_hist).  Sorts the samples. */
void gd_rt_json(gd_rt* r, char* buf, size_t bufsz);

#endif /* GD_COMMON_H */
