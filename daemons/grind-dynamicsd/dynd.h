/*
 * dynd.h -- grind-dynamicsd's modules and the state they share.
 *
 *   main.c        options, set-up from the run configuration, the final report
 *   step.c        one step, the same in both modes: the setpoint source's next setpoint,
 *                 grind_loop_begin (effects, structure), the axis state to send; then, with
 *                 the process's answer, grind_loop_end and the record row
 *   peer.c        what arrives from the process daemon (forces, status, RESUME) and the
 *                 safe stop sent to it
 *   snapshots.c   the loop's state at checkpoint steps, and the rollback to one on RESUME
 *   recorder.c    the per-step record file
 *   lockstep.c    lockstep: one step per answer, re-sent after a timeout
 *   realtime.c    soft real time: a fixed period, the latest answer, the hold policy
 *   cnc.c         --cnc: the setpoints from a CNC over CAN, the drives CiA 402 nodes
 */
#ifndef DYND_H
#define DYND_H

#include <stdio.h>

#include "gd_common.h"
#include "gd_transport.h"
#include "drives.h"
#include "gd_wire.h"
#include "grind/runconf.h"

#define NAME "grind-dynamicsd"

typedef struct options {
  const char *conf_path, *url, *record, *status_out, *mode;
  const char* log;              /* --log FILE: the LCM event log of what it sends, or NULL */
  double status_hz, retransmit_ms, peer_timeout_s, wait_peer_s, period_us, await_s;
  int hold_max;
  const char* cnc;              /* --cnc URL: the setpoints from a CNC over CAN, or NULL */
  const char* cnc_home;         /* --cnc-home-mm X,Y,Z as given, or NULL */
  const char* cnc_log;          /* --cnc-log FILE: the demand of every period, or NULL */
  double cnc_home_m[3];         /* the axes' positions at power-up */
  double cnc_wait_s, cnc_timeout_ms;
  const char* transport;        /* --transport: lcm, or can:URL (the per-step messages) */
  double hold_ms;               /* --hold-ms (real time; unused when --hold-periods given) */
  double spin_us;               /* --spin-us (lockstep): poll before sleeping */
} options;

struct dynd;
/* The CNC source (cnc.c): the drives on the bus and the current interpolation period. */
typedef struct cnc {
  struct dynd* d;
  co_drives D;
  int started, was_enabled, lost;
  int64_t first, nsub;          /* the period: its first step and its steps */
  double period_s;
  grind_pose from, to;          /* the drives' demand at the period's start and end */
  double vel[3];                /* X, Y, Z over the period, m/s */
  double lift_m;                /* the retract after the master was lost */
  uint64_t drive_us;
  int64_t periods, free_periods;
  FILE* log;                    /* --cnc-log: one line a period */
} cnc;
int cnc_open(cnc* c, struct dynd* d, char* err, size_t errsz);
grind_source cnc_as_source(cnc* c);
int cnc_close(cnc* c);      /* GRIND_EIO when the --cnc-log is incomplete */
int cnc_json(const cnc* c, char* out, size_t cap);

/* The record file: GRIND_REC_NCOLS doubles a row, one row per step from step 0. */
typedef struct recorder {
  FILE* f;
  int failed;                   /* a row was not written (disk full): said at close */
} recorder;
int rec_open(recorder* r, const char* path, char* err, size_t errsz);
void rec_row(recorder* r, const double* row);
int rec_truncate(recorder* r, int64_t rows, char* err, size_t errsz);
int rec_close(recorder* r);   /* GRIND_EIO if any row or the close failed */

/* The loop's changing state at one step: loop data and structure, the source's state, the
 * segment count. */
typedef struct snapshot {
  int64_t step;                 /* -1: empty */
  int64_t segments;
  unsigned char* loop;          /* grind_loop_save */
  unsigned char* source;        /* the source's save */
} snapshot;
typedef struct snapshots {
  snapshot* s;
  int n, next;                  /* a ring of n, next the one to overwrite */
} snapshots;

typedef struct dynd {
  options opt;
  gd_transport t;
  grind_model model;
  grind_loop_model lm;          /* the loop's constant part: structure and effects */
  grind_loop_data ld;           /* its changing part; no process state: that is processd's */
  grind_dyn* dyn;               /* the structure (NULL: rigid), owned */
  grind_runconf_source source;  /* where the setpoints come from (the CNC's replaces its src) */
  cnc* cnc;                     /* --cnc, or NULL */
  int source_exit;              /* the exit status when the source ends (cnc: 3, master lost) */
  int64_t checkpoint_every;     /* snapshots every N steps too (0: at segment starts only) */
  uint64_t config_hash;
  recorder rec;
  snapshots snaps;

  int64_t step;                 /* the step being run (waiting for its force) */
  int64_t segments;             /* segments begun */
  int64_t seq;                  /* axis states sent (not counting re-sends) */
  grind_setpoint sp;            /* the setpoint of the step being run */
  int done;                     /* the source has ended */

  int have_force;               /* lockstep: the answer to `step` arrived */
  grindmsg_process_force_t force;
  int peer_seen;                /* a grind-processd status arrived */

  int rt;                       /* real time: the handler copies the latest force */
  int have_rx;
  int64_t last_rx_seq;
  int slot_new;
  int64_t rt_periods;
  grindmsg_process_force_t slot;

  int64_t resume_req;           /* the step a RESUME asked for, -1 none */
  int64_t resume_session, last_resume_session;
  int64_t rollbacks, steps_redone, safe_stops, detect_periods, nsub;
  gd_hold hold;                 /* real time: the hold policy and the peer's gaps */

  int state_code;
  gd_counters k;
  char message[240];
  double status_period, next_status;
} dynd;

/* step.c */
int dyn_begin(dynd* d, grindmsg_axis_state_t* a);
int dyn_end(dynd* d, const grindmsg_process_force_t* f);
/* peer.c */
extern const gd_handlers dyn_handlers;
void dyn_status_if_due(dynd* d);
void dyn_safe_stop(dynd* d);
/* snapshots.c */
int snaps_make(snapshots* S, const dynd* d, int n);
void snaps_free(snapshots* S);
void snaps_take(dynd* d);
const snapshot* snaps_find(const snapshots* S, int64_t step);
int dyn_rollback(dynd* d);
/* lockstep.c, realtime.c: the exit status (0 done, 1 signal, 3 safe stop, 4 error) */
int dyn_lockstep(dynd* d);
int dyn_realtime(dynd* d, gd_rt* rt);

#endif /* DYND_H */
