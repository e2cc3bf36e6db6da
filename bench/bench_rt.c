/*
 * bench_rt.c -- soft real-time wake-up latency: a cyclictest-style bare loop beside the
 * same loop doing a period's process work, in one run (no daemons, no LCM).
 *
 * Both loops sleep with clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) to absolute
 * deadlines one period apart (1 kHz by default) and measure each wake-up's latency
 * (wake time - deadline).  A wake-up later than the next deadline (latency > period) is
 * a deadline miss; the loop then continues at the next deadline still ahead.  The
 * process loop does, after each wake-up, what grind-processd does in a period: round(
 * period / dt) grind_step sub-steps of the reference cut (grind_config_default, the 57 mm
 * wheel on a 57 mm wide workpiece, a = 0.01 mm per stroke, Vw = 5 m/min, 1322 rpm; each
 * stroke 0.01 mm deeper than the last, in the opposite direction).  As the daemons do, it
 * locks memory (mlockall) and runs SCHED_FIFO when permitted (a warning when not).
 *
 * Usage: grind-bench-rt [--seconds N] [--period-us N] [--prio P] [--bare-only] [--json FILE]
 *   each loop runs N seconds (default 60), so a run takes 2 N seconds; --bare-only runs
 *   the bare loop alone (N seconds; bench/bench_cosim.py uses it as the baseline of the
 *   co-simulation daemons), --json FILE also writes the figures to FILE as JSON.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#include "grind/grind.h"
#include "bench_util.h"

static int64_t mono_ns(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

typedef struct stats {
  int32_t* lat;   /* latency samples, ns */
  int32_t* work;  /* work per period, ns */
  int64_t n, cap, misses, skipped;
} stats;

typedef struct work {
  const grind_model* m;
  grind_state* s;
  grind_pass pass;
  int64_t k, n, nsub, steps, errors;
} work;

static void do_work(work* w) {
  for (int64_t j = 0; j < w->nsub; j++) {
    if (w->k >= w->n) { /* next stroke: 0.01 mm deeper, the other way */
      w->pass.z_m -= 1e-5;
      w->pass.direction = -w->pass.direction;
      w->n = grind_pass_steps(w->m, &w->pass);
      w->k = 0;
    }
    grind_pose p;
    grind_pass_pose(w->m, &w->pass, w->k++, &p);
    if (grind_step(w->m, w->s, &p) < 0) w->errors++;
    w->steps++;
  }
}

static void loop(stats* st, int64_t period_ns, double seconds, work* w) {
  int64_t deadline = mono_ns(), end = deadline + (int64_t)(seconds * 1e9);
  while (deadline < end && st->n < st->cap) {
    deadline += period_ns;
    struct timespec ts = {(time_t)(deadline / 1000000000), (long)(deadline % 1000000000)};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
    }
    int64_t now = mono_ns(), lat = now - deadline;
    if (lat < 0) lat = 0;
    if (w) do_work(w);
    int64_t done = mono_ns();
    st->lat[st->n] = lat > INT32_MAX ? INT32_MAX : (int32_t)lat;
    st->work[st->n] = (int32_t)((done - now) > INT32_MAX ? INT32_MAX : done - now);
    st->n++;
    if (lat > period_ns) {
      st->misses++;
      st->skipped += lat / period_ns;
      deadline += (lat / period_ns) * period_ns;
    }
  }
}

static int cmp(const void* a, const void* b) {
  int32_t x = *(const int32_t*)a, y = *(const int32_t*)b;
  return (x > y) - (x < y);
}

static double pct(int32_t* v, int64_t n, double q) {
  if (n == 0) return 0;
  int64_t i = (int64_t)(q * (double)n);
  if (i >= n) i = n - 1;
  return 1e-3 * v[i];
}

/* The stall histogram: wake-up latencies counted in the daemons' buckets (upper edges in
 * ms, gd_hist_edges_ms of daemons/common/gd_common.c; the last bucket is open).  v sorted. */
static const double EDGES_MS[] = {0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 1000};
#define NEDGES ((int)(sizeof EDGES_MS / sizeof EDGES_MS[0]))

static void hist(const int32_t* v, int64_t n, int64_t* count) {
  int64_t i = 0;
  for (int b = 0; b <= NEDGES; b++) {
    int64_t c = 0;
    while (i < n && (b == NEDGES || 1e-6 * v[i] <= EDGES_MS[b])) i++, c++;
    count[b] = c;
  }
}

static void print_hist(const char* name, const int32_t* v, int64_t n) {
  int64_t count[NEDGES + 1];
  hist(v, n, count);
  printf("\n%s: wake-up latency histogram (stalls)\n", name);
  for (int b = 0; b <= NEDGES; b++) {
    if (b < NEDGES) printf("  %8s <= %7.1f ms %12lld\n", b ? "" : "", EDGES_MS[b], (long long)count[b]);
    else printf("  %8s  > %7.1f ms %12lld\n", "", EDGES_MS[NEDGES - 1], (long long)count[b]);
  }
}

/* One loop's figures as a JSON object (latencies and work in microseconds; the arrays
 * are sorted).  with_work: add the work per period (the process loop). */
static void json_loop(FILE* f, const char* name, stats* st, int with_work, const work* w,
                      int last) {
  fprintf(f, "  \"%s\": {\"periods\": %lld, \"latency_p50_us\": %.3f, \"latency_p99_us\": %.3f, "
          "\"latency_max_us\": %.3f, \"deadline_misses\": %lld, \"deadlines_skipped\": %lld",
          name, (long long)st->n, pct(st->lat, st->n, .5), pct(st->lat, st->n, .99),
          st->n ? 1e-3 * st->lat[st->n - 1] : 0.0, (long long)st->misses, (long long)st->skipped);
  int64_t count[NEDGES + 1];
  hist(st->lat, st->n, count);
  fprintf(f, ", \"latency_hist\": {\"edges_ms\": [");
  for (int b = 0; b < NEDGES; b++) fprintf(f, "%s%g", b ? ", " : "", EDGES_MS[b]);
  fprintf(f, "], \"counts\": [");
  for (int b = 0; b <= NEDGES; b++) fprintf(f, "%s%lld", b ? ", " : "", (long long)count[b]);
  fprintf(f, "], \"max_ms\": %.3f}", st->n ? 1e-6 * st->lat[st->n - 1] : 0.0);
  if (with_work)
    fprintf(f, ", \"work_p50_us\": %.3f, \"work_p99_us\": %.3f, \"work_max_us\": %.3f, "
            "\"process_steps\": %lld, \"process_step_errors\": %lld",
            pct(st->work, st->n, .5), pct(st->work, st->n, .99),
            st->n ? 1e-3 * st->work[st->n - 1] : 0.0, (long long)w->steps, (long long)w->errors);
  fprintf(f, "}%s\n", last ? "" : ",");
}

int main(int argc, char** argv) {
  setvbuf(stdout, NULL, _IOLBF, 0);
  double seconds = 60, period_us = 1000;
  int prio = 80, bare_only = 0;
  const char* json = NULL;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--seconds") && i + 1 < argc) seconds = atof(argv[++i]);
    else if (!strcmp(argv[i], "--period-us") && i + 1 < argc) period_us = atof(argv[++i]);
    else if (!strcmp(argv[i], "--prio") && i + 1 < argc) prio = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--bare-only")) bare_only = 1;
    else if (!strcmp(argv[i], "--json") && i + 1 < argc) json = argv[++i];
    else {
      fprintf(stderr, "usage: %s [--seconds N (60)] [--period-us N (1000)] [--prio P (80)] "
              "[--bare-only] [--json FILE]\n", argv[0]);
      return 2;
    }
  }
  if (!(seconds > 0 && seconds <= 86400) || !(period_us >= 10 && period_us <= 1e6)) {
    fprintf(stderr, "grind-bench-rt: --seconds in (0, 86400], --period-us in [10, 1e6]\n");
    return 2;
  }
  grind_config c;
  grind_model m;
  grind_state* s;
  if (reference_cut(&c, &m, &s)) return 1;
  int64_t period_ns = (int64_t)(period_us * 1e3);
  int64_t nsub = (int64_t)floor(1e-6 * period_us / c.dt_s + 0.5);
  if (nsub < 1) nsub = 1;
  int64_t cap = (int64_t)(seconds * 1e9 / (double)period_ns) + 16;
  stats bare = {calloc((size_t)cap, 4), calloc((size_t)cap, 4), 0, cap, 0, 0};
  stats proc = {calloc((size_t)cap, 4), calloc((size_t)cap, 4), 0, cap, 0, 0};
  if (!bare.lat || !bare.work || !proc.lat || !proc.work) { fprintf(stderr, "out of memory\n"); return 1; }
  memset(bare.lat, 0, (size_t)cap * 4); memset(bare.work, 0, (size_t)cap * 4);
  memset(proc.lat, 0, (size_t)cap * 4); memset(proc.work, 0, (size_t)cap * 4);
  int locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
  if (!locked) fprintf(stderr, "grind-bench-rt: warning: mlockall not permitted (%s)\n", strerror(errno));
  struct sched_param sp = {.sched_priority = prio};
  int fifo = sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
  if (!fifo) fprintf(stderr, "grind-bench-rt: warning: SCHED_FIFO not permitted (%s)\n", strerror(errno));
  work w = {&m, s, {0, -1e-5, 5.0 / 60, 1322 * 2 * M_PI / 60, 1}, 0, 0, nsub, 0, 0};
  w.n = grind_pass_steps(&m, &w.pass);
  printf("grind-bench-rt: period %.0f us (%.1f Hz), %.0f s per loop, memory %s, %s (prio %d)\n",
         period_us, 1e6 / period_us, seconds, locked ? "locked" : "NOT locked",
         fifo ? "SCHED_FIFO" : "SCHED_OTHER", fifo ? prio : 0);
  if (!bare_only)
    printf("process work: %lld grind_step sub-steps a period (dt = %.4g ms), grid %d x %d, "
           "57 mm wheel on a 57 mm wide workpiece, a = 0.01 mm, Vw = 5 m/min, 1322 rpm\n",
           (long long)nsub, 1e3 * c.dt_s, m.nx, m.ny);
  printf("running the bare loop (%.0f s) ...\n", seconds);
  loop(&bare, period_ns, seconds, NULL);
  if (!bare_only) {
    printf("running the process loop (%.0f s) ...\n", seconds);
    loop(&proc, period_ns, seconds, &w);
  }
  stats* S[2] = {&bare, &proc};
  for (int i = 0; i < 2; i++) {
    qsort(S[i]->lat, (size_t)S[i]->n, 4, cmp);
    qsort(S[i]->work, (size_t)S[i]->n, 4, cmp);
  }
  if (json) {
    FILE* f = fopen(json, "w");
    if (!f) {
      fprintf(stderr, "grind-bench-rt: %s: %s\n", json, strerror(errno));
      grind_state_free(s);
      return 1;
    }
    fprintf(f, "{\n  \"period_us\": %.3f,\n  \"seconds\": %.3f,\n  \"memory_locked\": %s,\n"
            "  \"sched_fifo\": %s,\n  \"prio\": %d,\n  \"steps_per_period\": %lld,\n",
            period_us, seconds, locked ? "true" : "false", fifo ? "true" : "false",
            fifo ? prio : 0, (long long)nsub);
    json_loop(f, "bare", &bare, 0, &w, bare_only);
    if (!bare_only) json_loop(f, "process", &proc, 1, &w, 1);
    fprintf(f, "}\n");
    if (fclose(f) != 0) {
      fprintf(stderr, "grind-bench-rt: %s: write failed\n", json);
      grind_state_free(s);
      return 1;
    }
  }
  if (bare_only) {
    printf("\n%-28s %14s\n", "", "bare loop");
    printf("%-28s %14lld\n", "periods (wake-ups)", (long long)bare.n);
    printf("%-28s %14.1f\n", "wake-up latency p50 [us]", pct(bare.lat, bare.n, .5));
    printf("%-28s %14.1f\n", "wake-up latency p99 [us]", pct(bare.lat, bare.n, .99));
    printf("%-28s %14.1f\n", "wake-up latency max [us]", 1e-3 * bare.lat[bare.n - 1]);
    printf("%-28s %14lld\n", "deadline misses", (long long)bare.misses);
    printf("%-28s %14lld\n", "deadlines skipped", (long long)bare.skipped);
    print_hist("bare loop", bare.lat, bare.n);
    grind_state_free(s);
    return 0;
  }
  printf("\n%-28s %14s %14s\n", "", "bare loop", "process loop");
  printf("%-28s %14lld %14lld\n", "periods (wake-ups)", (long long)bare.n, (long long)proc.n);
  printf("%-28s %14.1f %14.1f\n", "wake-up latency p50 [us]", pct(bare.lat, bare.n, .5), pct(proc.lat, proc.n, .5));
  printf("%-28s %14.1f %14.1f\n", "wake-up latency p99 [us]", pct(bare.lat, bare.n, .99), pct(proc.lat, proc.n, .99));
  printf("%-28s %14.1f %14.1f\n", "wake-up latency max [us]", 1e-3 * bare.lat[bare.n - 1], 1e-3 * proc.lat[proc.n - 1]);
  printf("%-28s %14lld %14lld\n", "deadline misses", (long long)bare.misses, (long long)proc.misses);
  printf("%-28s %14lld %14lld\n", "deadlines skipped", (long long)bare.skipped, (long long)proc.skipped);
  printf("%-28s %14s %14.1f\n", "work per period p50 [us]", "-", pct(proc.work, proc.n, .5));
  printf("%-28s %14s %14.1f\n", "work per period p99 [us]", "-", pct(proc.work, proc.n, .99));
  printf("%-28s %14s %14.1f\n", "work per period max [us]", "-", 1e-3 * proc.work[proc.n - 1]);
  printf("%-28s %14s %14lld\n", "process steps", "-", (long long)w.steps);
  printf("%-28s %14s %14.3f\n", "p99 latency / bare p99", "-",
         pct(bare.lat, bare.n, .99) > 0 ? pct(proc.lat, proc.n, .99) / pct(bare.lat, bare.n, .99) : 0);
  print_hist("bare loop", bare.lat, bare.n);
  print_hist("process loop", proc.lat, proc.n);
  if (w.errors) printf("process step errors: %lld\n", (long long)w.errors);
  grind_state_free(s);
  return w.errors ? 1 : 0;
}
