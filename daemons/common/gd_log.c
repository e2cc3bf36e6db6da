/*
 * gd_log.c -- a daemon's own LCM event log, written by a thread (see gd_log.h).
 *
 * The buffer is a byte ring of records, one producer (the daemon's loop) and one consumer
 * (the writer).  head and tail count bytes since the open (positions are taken modulo the
 * size); a record never wraps: one that does not fit before the end leaves a skip marker
 * and starts again at the beginning.  The mutex guards head, tail and the flags only; the
 * writer reads the records between tail and the head it saw without it (the producer
 * writes only outside them) and writes them to the file unlocked.
 */
#define _POSIX_C_SOURCE 200809L
#include "gd_log.h"

#include <errno.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <lcm/eventlog.h>

/* One record: this header, the payload, padding to 8 bytes. */
typedef struct rec {
  uint32_t size;                /* the whole record, padded; SKIP: go to the ring's start */
  uint32_t n;                   /* payload bytes */
  int64_t utime;
  int32_t ch;
  int32_t pad;
} rec;
#define SKIP 0xFFFFFFFFu
#define WAKE_EVERY_NS 2000000 /* the writer looks every 2 ms, sooner when asked */

struct gd_log {
  lcm_eventlog_t* log;
  gd_counters* k;
  unsigned char* ring;
  size_t cap;
  pthread_t thread;
  pthread_mutex_t mu;
  pthread_cond_t data, room;
  uint64_t head, tail;          /* bytes produced, consumed */
  int closing, failed;
  int64_t written, failed_events; /* the writer's counts (under mu) */
  char error[160];
};

static size_t rec_size(size_t n) { return (sizeof(rec) + n + 7) & ~(size_t)7; }

/* The writer failed: the rest of the events are not written. */
static void fail(gd_log* L, const char* what, int e) {
  if (!L->failed)
    snprintf(L->error, sizeof L->error, "%s: %s", what, strerror(e ? e : EIO));
  L->failed = 1;
}

/* Writes the records in [from, to) to the file; the number of events in them. */
static int64_t write_span(gd_log* L, uint64_t from, uint64_t to, int* bad, int* err) {
  int64_t n = 0;
  while (from < to) {
    size_t at = (size_t)(from % L->cap);
    /* the size first: a skip marker is only that word, and it may sit closer to the
     * ring's end than a header's length (ASan saw the whole header read past it) */
    uint32_t size;
    memcpy(&size, L->ring + at, sizeof size);
    if (size == SKIP) {
      from += L->cap - at;
      continue;
    }
    rec r;
    memcpy(&r, L->ring + at, sizeof r);
    n++;
    if (!*bad) {
      lcm_eventlog_event_t ev;
      memset(&ev, 0, sizeof ev);
      ev.timestamp = r.utime;
      ev.channel = (char*)gd_channel_names[r.ch];
      ev.channellen = (int32_t)strlen(ev.channel);
      ev.datalen = (int32_t)r.n;
      ev.data = L->ring + at + sizeof r;
      errno = 0;
      if (lcm_eventlog_write_event(L->log, &ev) != 0) {
        *bad = 1;
        *err = errno;
      }
    }
    from += r.size;
  }
  return n;
}

static void* writer(void* arg) {
  gd_log* L = arg;
  pthread_mutex_lock(&L->mu);
  for (;;) {
    while (L->head == L->tail && !L->closing) {
      struct timespec ts;
      clock_gettime(CLOCK_REALTIME, &ts);
      ts.tv_nsec += WAKE_EVERY_NS;
      if (ts.tv_nsec >= 1000000000) {
        ts.tv_sec++;
        ts.tv_nsec -= 1000000000;
      }
      pthread_cond_timedwait(&L->data, &L->mu, &ts);
    }
    if (L->head == L->tail) break; /* closing, and nothing left */
    uint64_t from = L->tail, to = L->head;
    int bad = L->failed, err = 0;
    pthread_mutex_unlock(&L->mu);
    int64_t n = write_span(L, from, to, &bad, &err);
    if (!bad) {
      errno = 0;
      if (fflush(L->log->f) != 0) {
        bad = 1;
        err = errno;
      }
    }
    pthread_mutex_lock(&L->mu);
    if (bad) {
      fail(L, "writing the log", err);
      L->failed_events += n;
    } else {
      L->written += n;
    }
    L->tail = to;
    pthread_cond_broadcast(&L->room);
  }
  pthread_mutex_unlock(&L->mu);
  return NULL;
}

gd_log* gd_log_open(const char* path, size_t ring_bytes, gd_counters* k, char* err,
                    size_t errsz) {
  gd_log* L = calloc(1, sizeof *L);
  if (!L) {
    snprintf(err, errsz, "out of memory for the log %s", path);
    return NULL;
  }
  L->cap = ring_bytes & ~(size_t)7;
  L->ring = malloc(L->cap);
  if (L->cap < 2 * rec_size(GD_LOG_MAX_EVENT) || !L->ring) {
    snprintf(err, errsz, "out of memory for the log %s's buffer (%zu bytes)", path, L->cap);
    free(L->ring);
    free(L);
    return NULL;
  }
  memset(L->ring, 0, L->cap); /* touched: resident when memory is locked (real time) */
  errno = 0;
  if (!(L->log = lcm_eventlog_create(path, "w"))) {
    snprintf(err, errsz, "cannot create the log %s: %s", path, strerror(errno ? errno : EIO));
    free(L->ring);
    free(L);
    return NULL;
  }
  setvbuf(L->log->f, NULL, _IOFBF, 1 << 18);
  L->k = k;
  pthread_mutex_init(&L->mu, NULL);
  pthread_cond_init(&L->data, NULL);
  pthread_cond_init(&L->room, NULL);
  /* The writer runs SCHED_OTHER whatever the daemon becomes (it must never take the CPU
   * from a real-time loop), on a small stack (locked in real time), with every signal
   * blocked (the daemon's self-pipe gets them; a write is never interrupted). */
  pthread_attr_t at;
  pthread_attr_init(&at);
  pthread_attr_setinheritsched(&at, PTHREAD_EXPLICIT_SCHED);
  pthread_attr_setschedpolicy(&at, SCHED_OTHER);
  struct sched_param sp = {0};
  pthread_attr_setschedparam(&at, &sp);
  pthread_attr_setstacksize(&at, 256 << 10);
  sigset_t all, old;
  sigfillset(&all);
  pthread_sigmask(SIG_SETMASK, &all, &old);
  int rc = pthread_create(&L->thread, &at, writer, L);
  pthread_sigmask(SIG_SETMASK, &old, NULL);
  pthread_attr_destroy(&at);
  if (rc != 0) {
    snprintf(err, errsz, "cannot start the writer of the log %s: %s", path, strerror(rc));
    lcm_eventlog_destroy(L->log);
    free(L->ring);
    free(L);
    return NULL;
  }
  k->log = 1;
  return L;
}

void gd_log_event(gd_log* L, int64_t utime, int ch, const void* data, size_t n) {
  gd_counters* k = L->k;
  k->log_events++;
  k->log_channel[ch]++;
  size_t need = rec_size(n);
  pthread_mutex_lock(&L->mu);
  int64_t t0 = 0;
  for (;;) {
    if (L->failed || L->closing || n > GD_LOG_MAX_EVENT) { /* never written: not waited for */
      L->failed_events++;
      if (n > GD_LOG_MAX_EVENT) fail(L, "an event larger than the log takes", EMSGSIZE);
      pthread_mutex_unlock(&L->mu);
      return;
    }
    /* empty: start at the beginning (the writer reads nothing while head == tail), so
     * that a record always fits an empty ring */
    if (L->head == L->tail) L->head = L->tail = 0;
    size_t at = (size_t)(L->head % L->cap);
    size_t tail_gap = L->cap - at; /* bytes to the ring's end */
    size_t want = need <= tail_gap ? need : tail_gap + need;
    if (L->head + want - L->tail <= L->cap) break;
    if (!t0) {
      t0 = gd_mono_ns();
      k->log_waits++;
    }
    pthread_cond_signal(&L->data);
    pthread_cond_wait(&L->room, &L->mu);
  }
  if (t0 && gd_mono_ns() - t0 > k->log_wait_max_ns) k->log_wait_max_ns = gd_mono_ns() - t0;
  uint64_t head = L->head;
  pthread_mutex_unlock(&L->mu);
  /* Outside [tail, head): the writer does not read here until head moves past it. */
  size_t at = (size_t)(head % L->cap);
  if (need > L->cap - at) {
    uint32_t skip = SKIP;
    memcpy(L->ring + at, &skip, sizeof skip);
    head += L->cap - at;
    at = 0;
  }
  rec r = {(uint32_t)need, (uint32_t)n, utime, ch, 0};
  memcpy(L->ring + at, &r, sizeof r);
  memcpy(L->ring + at + sizeof r, data, n);
  pthread_mutex_lock(&L->mu);
  L->head = head + need;
  /* wake the writer early only when the buffer fills (a system call a message is too
   * much for lockstep); it looks every 2 ms anyway */
  if (L->head - L->tail > L->cap / 4) pthread_cond_signal(&L->data);
  pthread_mutex_unlock(&L->mu);
}

int gd_log_close(gd_log* L) {
  if (!L) return 0;
  gd_counters* k = L->k;
  pthread_mutex_lock(&L->mu);
  L->closing = 1;
  pthread_cond_signal(&L->data);
  pthread_mutex_unlock(&L->mu);
  pthread_join(L->thread, NULL);
  if (!L->failed) {
    errno = 0;
    /* fsync: EINVAL for a special file (--log /dev/null), which is not a failure */
    if (fflush(L->log->f) != 0 || (fsync(fileno(L->log->f)) != 0 && errno != EINVAL)) {
      fail(L, "flushing the log", errno);
      L->failed_events += L->written; /* flushed before, but not known to be on disk */
      L->written = 0;
    }
  }
  k->log_written = L->written;
  k->log_failed = L->failed_events;
  snprintf(k->log_error, sizeof k->log_error, "%s", L->error);
  lcm_eventlog_destroy(L->log);
  pthread_mutex_destroy(&L->mu);
  pthread_cond_destroy(&L->data);
  pthread_cond_destroy(&L->room);
  free(L->ring);
  int bad = L->failed || k->log_written != k->log_events;
  free(L);
  return bad ? GRIND_EIO : 0;
}
