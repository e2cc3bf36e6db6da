/*
 * gd_log.h -- a daemon's own LCM event log (--log FILE): every message it sends on LCM,
 * written through liblcm's event-log API (lcm_eventlog_write_event, <lcm/eventlog.h>), off
 * the daemon's loop.
 *
 * Why: lcm-logger, a separate process on the multicast group, cannot ask for a datagram
 * again and lost up to 10 % of a lockstep run's axis states with one core busy, without a
 * word.  A daemon knows what it sent, so it logs that itself, and nothing the network or
 * the scheduler does can take an event out of the log: the sending thread copies the
 * event into a buffer made at open (gd_log_event: a memcpy, no allocation, no system call
 * but a wake-up now and then), and a writer thread (SCHED_OTHER, every signal blocked)
 * drains it to the file and flushes.  When the buffer is full the sender waits for room
 * (counted, with the longest wait): nothing is dropped.  An event is "written" once the
 * flush after it succeeded; when a write fails (disk full, I/O error) every event not
 * yet flushed and every later one is counted as failed, the first error's text kept, and
 * the sender never waits on a writer that can no longer write.
 *
 * The file is a plain LCM log (lcm-logplayer, Python's lcm.EventLog): event numbers 0,
 * 1, 2, ... in the order sent, each with the message's utime (the send time).  ./grind
 * cosim merges the daemons' logs into one cosim.lcmlog in time order (docs/cosim.md).
 */
#ifndef GD_LOG_H
#define GD_LOG_H

#include <stddef.h>
#include <stdint.h>

#include "gd_common.h"

#define GD_LOG_RING_BYTES (8u << 20) /* ~30,000 events of the largest kind; seconds of a run */
#define GD_LOG_MAX_EVENT 4096        /* the largest payload (the daemons' are <= 2,100 bytes) */

typedef struct gd_log gd_log;

/* Creates path (truncated), the buffer and the writer; NULL with a message naming the
 * path and the cause.  k->log is set; the counters k->log_* are kept up to date. */
gd_log* gd_log_open(const char* path, size_t ring_bytes, gd_counters* k, char* err,
                    size_t errsz);
/* Hands one event to the writer (copied); channel is one of gd_channel_names (ch its
 * index).  Waits when the buffer is full; never drops. */
void gd_log_event(gd_log* L, int64_t utime, int ch, const void* data, size_t n);
/* Writes what is left, flushes, fsyncs and closes; the counters are final.  0 when every
 * event was written, GRIND_EIO otherwise (k->log_error says why).  NULL: a no-op. */
int gd_log_close(gd_log* L);

#endif /* GD_LOG_H */
