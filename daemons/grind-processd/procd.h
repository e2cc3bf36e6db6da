/*
 * procd.h -- grind-processd's modules and the state they share.
 *
 *   main.c          options, set-up, the lockstep wait loop, the final report
 *   peer.c          what arrives from the dynamics daemon (axis states, STOP) and the
 *                   RESUME announced to it
 *   cut.c           the process step, the same in both modes: a new segment (profile,
 *                   checkpoint, rebase), then the z-buffer cut at the axis state's pose
 *                   (lockstep) or along its path (real time), and the answer
 *   checkpoints.c   surface checkpoints (inline, or a forked writer in real time) and the
 *                   newest one for --resume
 *   surface.c       the finished segment's profile on GRIND_SURFACE; the final surface file
 *   realtime.c      soft real time: a fixed period, the latest axis state, the hold policy
 */
#ifndef PROCD_H
#define PROCD_H

#include <sys/types.h>

#include "gd_common.h"
#include "gd_transport.h"
#include "gd_wire.h"
#include "grind/runconf.h"

#define NAME "grind-processd"

typedef struct options {
  const char *conf_path, *url, *surface_out, *status_out, *mode, *ckpt_dir;
  const char* log;              /* --log FILE: the LCM event log of what it sends, or NULL */
  double status_hz, period_us;
  int hold_max, keep, resume;
  const char* transport;        /* --transport: lcm, or can:URL (the per-step messages) */
  double hold_ms;               /* --hold-ms (real time; unused when --hold-periods given) */
  double spin_us;               /* --spin-us (lockstep): poll before sleeping */
} options;

/* Surface checkpoints (--checkpoint-dir): DIR/stroke-NNNN.ckpt, NNNN the segment's index
 * (the step it was taken at is in the file's header); every-N-steps ones inside a segment
 * DIR/stroke-NNNN-step-SSSSSSSSSSSS.ckpt. */
typedef struct ckpts {
  const char* dir;              /* NULL: none */
  int keep;                     /* newest kept; 0: all */
  int64_t written, failed, skipped;
  int last_index;               /* the newest written, -1 none */
  pid_t child;                  /* real time: the child writing one, 0 none */
  int child_index;
  int64_t fork_ns_max;
  char last_periodic[600];      /* the newest every-N-steps checkpoint, "" none */
} ckpts;

/* The profile along Y under the centre of each finished segment, published in tiles of
 * 256 rows (real time: a few a period). */
typedef struct surface_pub {
  double* z;                    /* [ny] the profile being published */
  int index, column;
  int64_t step;
  int offset;                   /* next row to publish; -1 none pending */
  int64_t sent;                 /* whole profiles published */
} surface_pub;

/* Soft real time (realtime.c). */
typedef struct rt_state {
  int64_t nsub;                 /* process steps per period: round(period / dt) */
  int have_rx;                  /* an axis state was accepted (the peer is armed) */
  int64_t last_rx_step, last_rx_seq;
  int slot_new;
  grindmsg_axis_state_t slot;   /* latest accepted, copied by the handler */
  grindmsg_axis_state_t cur;    /* the one in use (held while none arrives) */
  int have_cur;
  int64_t next_cut;             /* the step the z-buffer is cut to */
  int64_t periods, steps_cut, forces_sent, steps_caught_up, detect_periods;
  gd_hold hold;                 /* the hold policy and the peer's gaps */
  int held;                     /* consecutive periods without a fresh axis state */
  char stop_reason[200];
} rt_state;

typedef struct procd {
  options opt;
  gd_transport t;
  grind_model model;
  grind_state* state;
  uint64_t config_hash;
  int64_t checkpoint_every;     /* checkpoints every N steps too (0: segment starts only) */

  int64_t next_step;            /* the step expected next */
  int have_last;
  grindmsg_process_force_t last; /* answer to step next_step - 1 */
  int stop;                     /* STOP received */

  int64_t seg_start;            /* the segment being cut: its first step (-1 none yet) */
  int seg_index;                /* segments begun - 1 */
  double seg_x_m;               /* its wheel X (the profile's column) */

  int rt;
  rt_state r;
  ckpts ck;
  surface_pub sp;

  int64_t session;              /* this incarnation (run_control_t.session) */
  int resuming;                 /* announcing RESUME until the resume step arrives */
  int64_t resume_step;          /* the step the resumed checkpoint was taken at (0 fresh) */
  int resume_index;
  char resumed_from[600];       /* the checkpoint loaded, "" when started fresh */

  int state_code;
  gd_counters k;
  char message[200];
} procd;

/* cut.c */
void proc_segment(procd* d, const grindmsg_axis_state_t* a, int64_t last_step);
int proc_cut_path(procd* d, const grindmsg_axis_state_t* a, int64_t from, int64_t to);
void proc_answer_exact(procd* d, const grindmsg_axis_state_t* a);
/* peer.c */
extern const gd_handlers proc_handlers;
void proc_announce_resume(procd* d);
void proc_publish_last(procd* d);
/* checkpoints.c */
void ckpt_take(procd* d, int64_t step, int index);
void ckpt_reap(procd* d, int wait);
int ckpt_resume(procd* d, char* err, size_t errsz);
/* surface.c */
int surf_init(procd* d);
void surf_take(procd* d, int64_t last_step);
void surf_pump(procd* d, int max_tiles);
int surf_write(const procd* d, const char* path);
int surf_read_heights(procd* d, const char* path, char* err, size_t errsz);
/* realtime.c: 1 on a signal, 0 otherwise */
int proc_realtime(procd* d, gd_rt* rt);

#endif /* PROCD_H */
