/*
 * grind-processd -- the process daemon: the z-buffer workpiece and the force model.
 *
 * It owns a libgrind model and state.  For every axis_state_t it accepts (the pose the
 * process sees and the step's implicit compliance, computed by grind-dynamicsd with
 * grind_loop_begin) it runs grind_step_compliant and answers with a process_force_t (the
 * filtered and the raw outputs).  A new stroke (pass_index) first rebases the z-buffer to
 * the stroke's datum, exactly where the offline simulator does (sim.py: proc.rebase
 * before each pass), so the arithmetic is the offline run's and lockstep equals offline
 * bit for bit.
 *
 * Untrusted input: every message is decoded with the generated code (size, fingerprint),
 * then checked (finite values, physical ranges, step index); a bad one is dropped and
 * counted, never used.  A repeat of the last step (the peer re-sent after a lost answer)
 * is answered again from the stored output without stepping twice.
 *
 * Soft real-time mode (--mode realtime --period-us N --hold-periods H): a fixed period on
 * absolute CLOCK_MONOTONIC deadlines (memory locked, SCHED_FIFO when permitted); the
 * handlers only validate, count and copy the latest axis state; the loop sub-steps the
 * z-buffer over the period's steps (round(period / dt)) and publishes the force every
 * period; without a fresh axis state it holds the last one for at most H periods, then
 * stops cutting (safe stop, exit 3).  The policy is in docs/cosim.md.
 *
 * Surface checkpoints (--checkpoint-dir DIR): at the start of every stroke, before its
 * rebase, the whole process state goes to DIR/stroke-NNNN.ckpt (grind_checkpoint_write:
 * atomic, checksummed); the newest --keep-checkpoints are kept (0: all, which the
 * co-simulation front end uses for its per-stroke surfaces).  In lockstep the write is
 * inline; in real-time mode a forked child writes a copy-on-write image while the loop
 * goes on (a checkpoint still being written when the next is due is skipped, counted).
 * A daemon started with --resume loads the newest checkpoint in DIR (it must carry this
 * run configuration's hash) and announces a run_control_t RESUME with the stroke's first
 * step until the dynamics daemon, which keeps a snapshot of its own state at every
 * stroke start, rolls back to it and sends that step: the run goes on on the same
 * surface, and in lockstep ends bit for bit as an uninterrupted one.
 *
 * Shutdown (SIGINT, SIGTERM or a run_control_t STOP with the run's config hash): the
 * surface is written (--surface-out), the final status too (--status-out), then exit 0.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <dirent.h>
#include <signal.h>
#include <sys/select.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include "gd_common.h"
#include "grindmsg_axis_state_t.h"
#include "grindmsg_daemon_status_t.h"
#include "grindmsg_process_force_t.h"
#include "grindmsg_run_control_t.h"
#include "grindmsg_surface_snapshot_t.h"

#define NAME "grind-processd"

/* Physical ranges an axis state must lie in (generous: they catch garbage, not physics). */
#define MAX_ABS_POS_M 10.0
#define MAX_OMEGA 1e5
#define MAX_COMPLIANCE 1e-3

typedef struct procd {
  lcm_t* lcm;
  grind_model model;
  grind_state* state;
  uint64_t config_hash;

  int64_t next_step;             /* the step index expected next */
  int cur_pass;                  /* -1 before the first stroke */
  int have_last;
  grindmsg_process_force_t last; /* answer to step next_step - 1 */

  int stop;                      /* STOP received */

  /* soft real-time mode (--mode realtime) */
  int rt;
  int64_t nsub;                  /* process steps per period: round(period / dt) */
  int hold_max;                  /* H: periods a held axis state may be used */
  grind_pass* passes;
  int npasses;
  int64_t* pass_start;           /* global step index of each stroke's first step */
  int64_t total_steps;
  int have_rx;                   /* an axis state was accepted (the peer is armed) */
  int64_t last_rx_step;          /* step of the last accepted axis state */
  int slot_new;                  /* the handler copied a fresh one into slot */
  grindmsg_axis_state_t slot;    /* latest accepted, copied by the handler */
  grindmsg_axis_state_t cur;     /* the one in use (held while none arrives) */
  int64_t next_cut;              /* global step the z-buffer is cut to */
  int64_t rt_periods;            /* own periods so far */
  int64_t steps_cut;             /* process steps run */
  int64_t seq;                   /* force messages published (their step field) */
  int held;                      /* consecutive periods without a fresh axis state */
  int have_cur;                  /* cur holds an accepted axis state */
  int64_t steps_caught_up;       /* steps of a stroke cut late, when the next one began */
  int64_t detect_periods;        /* periods from the last fresh message to the safe stop */
  char stop_reason[120];
  int state_code;
  gd_counters k;
  char message[200];

  /* surface checkpoints (--checkpoint-dir) and resume (--resume) */
  const char* ckpt_dir;          /* NULL: none */
  int ckpt_keep;                 /* newest kept; 0: all */
  int64_t ckpt_written, ckpt_failed, ckpt_skipped;
  int ckpt_last_pass;            /* stroke of the newest checkpoint written, -1 none */
  pid_t ckpt_child;              /* real time: the child writing one, 0 none */
  int ckpt_child_pass;
  int64_t ckpt_fork_ns_max;
  int64_t session;               /* this incarnation (run_control_t.session) */
  int resuming;                  /* announcing RESUME until the resume step arrives */
  int64_t resume_step;           /* first step after the resumed checkpoint (0 fresh) */
  int resume_pass;
  char resumed_from[600];        /* the checkpoint loaded, "" when started fresh */

  /* surface snapshots on GRIND_SURFACE: the profile along Y under the centre of each
   * stroke just ground, in tiles of 256 rows (real time: a few tiles a period) */
  double* snap_z;                /* [ny] the profile being published */
  int snap_pass, snap_col;
  int64_t snap_step;
  int snap_offset;               /* next row to publish; -1 none pending */
  int64_t snaps_sent;            /* whole profiles published */
} procd;

#define SNAP_TILE 256
#define SNAP_TILES_PER_PERIOD 4

/* Publishes up to max_tiles tiles of the pending profile (all when max_tiles <= 0). */
static void snapshot_pump(procd* d, int max_tiles) {
  for (int t = 0; d->snap_offset >= 0 && (max_tiles <= 0 || t < max_tiles); t++) {
    grindmsg_surface_snapshot_t m;
    memset(&m, 0, sizeof m);
    m.utime = gd_utime();
    m.step = d->snap_step;
    m.pass_index = d->snap_pass;
    m.column = d->snap_col;
    m.ny = d->model.ny;
    m.offset = d->snap_offset;
    m.n = d->model.ny - d->snap_offset < SNAP_TILE ? d->model.ny - d->snap_offset : SNAP_TILE;
    m.dy_m = d->model.cfg.dy_m;
    memcpy(m.z_m, d->snap_z + d->snap_offset, (size_t)m.n * sizeof(double));
    grindmsg_surface_snapshot_t_publish(d->lcm, GD_CH_SURFACE, &m);
    d->snap_offset += m.n;
    if (d->snap_offset >= d->model.ny) {
      d->snap_offset = -1;
      d->snaps_sent++;
    }
  }
}

/* Takes the profile of stroke `pass` (just ground) under its wheel centre, as sim.py's
 * profile_m, for publishing.  A profile still pending is published whole first. */
static void snapshot_take(procd* d, int pass, int64_t last_step) {
  if (pass < 0 || pass >= d->npasses) return;
  if (d->snap_offset >= 0) snapshot_pump(d, 0);
  const grind_model* m = &d->model;
  int col = (int)((d->passes[pass].x_m + 0.5 * m->cfg.wheel_width_m) / m->cfg.dx_m);
  if (col > m->nx - 1) col = m->nx - 1;
  if (col < 0) col = 0;
  for (int iy = 0; iy < m->ny; iy++) d->snap_z[iy] = grind_zbuffer_height(m, d->state, col, iy);
  d->snap_pass = pass;
  d->snap_col = col;
  d->snap_step = last_step;
  d->snap_offset = 0;
}

static void ckpt_path(char* buf, size_t n, const char* dir, int pass) {
  snprintf(buf, n, "%s/stroke-%04d.ckpt", dir, pass);
}

/* Writes the checkpoint of stroke `pass` (the state it starts from) and removes the one
 * that falls out of the kept window; 0 or -1 with a message on stderr. */
static int ckpt_write_now(const procd* d, int64_t step, int pass) {
  char path[600], err[800];
  ckpt_path(path, sizeof path, d->ckpt_dir, pass);
  grind_checkpoint_info info = {step, pass, 0, d->config_hash};
  if (grind_checkpoint_write(&d->model, d->state, &info, path, err, sizeof err) < 0) {
    fprintf(stderr, "grind-processd: warning: checkpoint not written: %s\n", err);
    return -1;
  }
  if (d->ckpt_keep > 0 && pass - d->ckpt_keep >= 0) {
    ckpt_path(path, sizeof path, d->ckpt_dir, pass - d->ckpt_keep);
    unlink(path);
  }
  return 0;
}

/* Real time: collects a finished checkpoint child (non-blocking unless wait). */
static void ckpt_reap(procd* d, int wait) {
  if (d->ckpt_child <= 0) return;
  int st;
  pid_t r = waitpid(d->ckpt_child, &st, wait ? 0 : WNOHANG);
  if (r == 0) return;
  if (r == d->ckpt_child && WIFEXITED(st) && WEXITSTATUS(st) == 0) {
    d->ckpt_written++;
    d->ckpt_last_pass = d->ckpt_child_pass;
  } else {
    d->ckpt_failed++;
  }
  d->ckpt_child = 0;
}

/* The checkpoint at the start of stroke `pass` (first global step `step`). */
static void checkpoint(procd* d, int64_t step, int pass) {
  if (!d->ckpt_dir) return;
  if (!d->rt) {
    if (ckpt_write_now(d, step, pass) == 0) {
      d->ckpt_written++;
      d->ckpt_last_pass = pass;
    } else {
      d->ckpt_failed++;
    }
    return;
  }
  ckpt_reap(d, 0);
  if (d->ckpt_child > 0) { /* the previous one is still being written */
    d->ckpt_skipped++;
    return;
  }
  int64_t t0 = gd_mono_ns();
  pid_t c = fork();
  if (c == 0) { /* the child: SCHED_OTHER (SCHED_RESET_ON_FORK), no LCM, only file calls */
    _exit(ckpt_write_now(d, step, pass) == 0 ? 0 : 1);
  }
  int64_t dt = gd_mono_ns() - t0;
  if (dt > d->ckpt_fork_ns_max) d->ckpt_fork_ns_max = dt;
  if (c < 0) {
    d->ckpt_failed++;
    return;
  }
  d->ckpt_child = c;
  d->ckpt_child_pass = pass;
}

/* --resume: the newest stroke-NNNN.ckpt in dir, or "" (-1) when there is none. */
static int ckpt_newest(const char* dir, char* path, size_t n) {
  DIR* dp = opendir(dir);
  if (!dp) return -1;
  int best = -1;
  struct dirent* e;
  while ((e = readdir(dp))) {
    const char* nm = e->d_name;
    if (strncmp(nm, "stroke-", 7) != 0 || nm[7] < '0' || nm[7] > '9') continue;
    char* end;
    long k = strtol(nm + 7, &end, 10);
    if (strcmp(end, ".ckpt") == 0 && k > best && k < 1000000) best = (int)k;
  }
  closedir(dp);
  if (best >= 0) ckpt_path(path, n, dir, best);
  return best;
}

static void announce_resume(procd* d) {
  grindmsg_run_control_t c = {gd_utime(), d->resume_step, GRINDMSG_RUN_CONTROL_T_CMD_RESUME,
                              (int64_t)d->config_hash, d->session};
  grindmsg_run_control_t_publish(d->lcm, GD_CH_CONTROL, &c);
}

static void publish_force(procd* d) {
  d->last.utime = gd_utime();
  grindmsg_process_force_t_publish(d->lcm, GD_CH_FORCE, &d->last);
}

/* Checks a decoded axis state's values; 0 if usable. */
static int axis_valid(const grindmsg_axis_state_t* a) {
  double v[] = {a->datum_z_m, a->x_m, a->y_m, a->z_m, a->omega_rad_per_s,
                a->extra_compliance_m_per_N, a->wheel_angle_rad, a->cmd_y_m, a->cmd_z_m};
  if (!gd_all_finite(v, (int)(sizeof v / sizeof v[0]))) return -1;
  if (a->step < 0 || a->pass_index < 0) return -1;
  if (fabs(a->x_m) > MAX_ABS_POS_M || fabs(a->y_m) > MAX_ABS_POS_M ||
      fabs(a->z_m) > MAX_ABS_POS_M || fabs(a->datum_z_m) > MAX_ABS_POS_M)
    return -1;
  if (!(a->omega_rad_per_s > 0 && a->omega_rad_per_s < MAX_OMEGA)) return -1;
  if (!(a->extra_compliance_m_per_N >= 0 && a->extra_compliance_m_per_N < MAX_COMPLIANCE))
    return -1;
  return 0;
}

/* The step the dynamics' next period starts at, after one starting at step s: nsub steps
 * later, or the next stroke's first step (a period does not cross a stroke's end). */
static int64_t pass_of(const procd* d, int64_t s) {
  int i = 0;
  while (i + 1 < d->npasses && d->pass_start[i + 1] <= s) i++;
  return i;
}

static int64_t period_after(const procd* d, int64_t s) {
  int64_t i = pass_of(d, s);
  int64_t end = d->pass_start[i] + grind_pass_steps(&d->model, &d->passes[i]);
  return s + d->nsub < end ? s + d->nsub : end;
}

static void on_axis(const lcm_recv_buf_t* rb, const char* ch, void* user) {
  procd* d = user;
  grindmsg_axis_state_t a;
  if (!GD_DECODE(grindmsg_axis_state_t, rb, &a)) {
    d->k.rx_bad_decode++;
    return;
  }
  if (axis_valid(&a) < 0) {
    d->k.rx_bad_value++;
    return;
  }
  if (d->rt) { /* copy and count only: the periodic loop acts on it */
    if (a.step >= d->total_steps || a.pass_index >= d->npasses ||
        a.step < d->pass_start[a.pass_index] ||
        a.step >= d->pass_start[a.pass_index] + grind_pass_steps(&d->model, &d->passes[a.pass_index])) {
      d->k.rx_bad_value++;
      return;
    }
    if (a.step > d->resume_step + (d->rt_periods + 100) * d->nsub) { /* ahead of any peer */
      d->k.rx_bad_step++;
      return;
    }
    if (d->have_rx && a.step == d->last_rx_step) {
      d->k.rx_duplicate++;
      return;
    }
    if (d->have_rx && a.step < d->last_rx_step) {
      d->k.rx_bad_step++; /* out of order */
      return;
    }
    if (d->have_rx) /* periods between the last one and this one that never arrived */
      for (int64_t e = period_after(d, d->last_rx_step); e < a.step; e = period_after(d, e))
        d->k.lost++;
    d->k.rx_ok++;
    d->resuming = 0;
    d->have_rx = 1;
    d->last_rx_step = a.step;
    d->slot = a;
    d->slot_new = 1;
    return;
  }
  if (a.step == d->next_step - 1 && d->have_last) { /* the peer missed our answer */
    d->k.rx_duplicate++;
    publish_force(d);
    return;
  }
  if (a.step != d->next_step || a.pass_index < d->cur_pass) {
    d->k.rx_bad_step++;
    return;
  }
  d->k.rx_ok++;
  d->resuming = 0; /* the dynamics daemon is where the checkpoint is */
  if (a.pass_index != d->cur_pass) { /* a new stroke: sim.py's proc.rebase(p.z_m) */
    snapshot_take(d, d->cur_pass, a.step - 1);
    snapshot_pump(d, 0);
    checkpoint(d, a.step, a.pass_index);
    grind_zbuffer_rebase(&d->model, d->state, a.datum_z_m);
    d->cur_pass = a.pass_index;
  }
  grindmsg_process_force_t* f = &d->last;
  memset(f, 0, sizeof *f);
  f->step = a.step;
  f->pass_index = a.pass_index;
  if (a.flags & (GRINDMSG_AXIS_STATE_T_FLAG_HOLD | GRINDMSG_AXIS_STATE_T_FLAG_RETRACT)) {
    f->status = 0; /* safe state: no cut, zero force */
  } else {
    grind_pose p = {a.x_m, a.y_m, a.z_m, a.omega_rad_per_s};
    f->status = grind_step_compliant(&d->model, d->state, &p, a.extra_compliance_m_per_N);
    grind_output_to_array(&d->state->out, f->out);
    grind_output_to_array(&d->state->raw, f->raw);
    if (f->status < 0) {
      snprintf(d->message, sizeof d->message, "step %lld: %s", (long long)a.step,
               grind_strerror(f->status));
      d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_ERROR;
    }
  }
  f->removed_m3 = d->state->removed_m3;
  d->have_last = 1;
  d->next_step = a.step + 1;
  if (d->state_code == GRINDMSG_DAEMON_STATUS_T_STATE_READY)
    d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_RUNNING;
  publish_force(d);
}

static void on_control(const lcm_recv_buf_t* rb, const char* ch, void* user) {
  procd* d = user;
  grindmsg_run_control_t c;
  if (!GD_DECODE(grindmsg_run_control_t, rb, &c)) {
    d->k.rx_bad_decode++;
    return;
  }
  if (c.command == GRINDMSG_RUN_CONTROL_T_CMD_RESUME && c.session == d->session)
    return; /* our own announcement, back through the loopback */
  if ((uint64_t)c.config_hash != d->config_hash ||
      (c.command != GRINDMSG_RUN_CONTROL_T_CMD_STOP && c.command != GRINDMSG_RUN_CONTROL_T_CMD_START &&
       c.command != GRINDMSG_RUN_CONTROL_T_CMD_RESET)) {
    d->k.rx_bad_value++;
    return;
  }
  d->k.rx_ok++;
  if (c.command == GRINDMSG_RUN_CONTROL_T_CMD_STOP) d->stop = 1;
  /* START needs nothing in lockstep (the first axis state starts the run); RESET is
   * refused while the programme has state: not implemented, counted as accepted. */
}

/* Status messages from any daemon are validated like everything else (a peer's death is
 * the dynamics daemon's business in lockstep: it waits on us, not we on it). */
static void on_status(const lcm_recv_buf_t* rb, const char* ch, void* user) {
  procd* d = user;
  grindmsg_daemon_status_t s;
  if (!GD_DECODE(grindmsg_daemon_status_t, rb, &s)) {
    d->k.rx_bad_decode++;
    return;
  }
}

static int write_surface(const procd* d, const char* path) {
  size_t n = (size_t)d->model.nx * (size_t)d->model.ny;
  double* h = malloc(n * sizeof *h);
  if (!h) return -1;
  grind_zbuffer_heights(&d->model, d->state, h);
  char tmp[600];
  snprintf(tmp, sizeof tmp, "%s.tmp", path);
  FILE* f = fopen(tmp, "wb");
  int rc = -1;
  if (f) {
    rc = fwrite(h, sizeof *h, n, f) == n ? 0 : -1;
    if (fclose(f) != 0) rc = -1;
    if (rc == 0) rc = rename(tmp, path);
  }
  free(h);
  return rc;
}

static int read_heights(procd* d, const char* path, char* err, size_t errsz) {
  size_t n = (size_t)d->model.nx * (size_t)d->model.ny;
  double* h = malloc(n * sizeof *h);
  FILE* f = fopen(path, "rb");
  int rc = -1;
  if (h && f && fread(h, sizeof *h, n, f) == n && fgetc(f) == EOF && gd_all_finite(h, (int)n)) {
    grind_zbuffer_set_heights(&d->model, d->state, h);
    rc = 0;
  } else {
    snprintf(err, errsz, "%s: expected %zu finite doubles (nx x ny)", path, n);
  }
  if (f) fclose(f);
  free(h);
  return rc;
}

/* Cuts global steps [from, to) of stroke ip with the deviation (pose - commanded pose) and
 * compliance of the axis state in use, held constant over the period. */
static int cut_steps(procd* d, int ip, int64_t from, int64_t to) {
  const grindmsg_axis_state_t* a = &d->cur;
  const grind_pass* pass = &d->passes[ip];
  int rc = 0;
  for (int64_t j = from; j < to && rc >= 0; j++) {
    grind_pose cmd;
    grind_pass_pose(&d->model, pass, j - d->pass_start[ip], &cmd);
    grind_pose p = {a->x_m, cmd.y_m + (a->y_m - a->cmd_y_m), cmd.z_m + (a->z_m - a->cmd_z_m),
                    a->omega_rad_per_s};
    rc = grind_step_compliant(&d->model, d->state, &p, a->extra_compliance_m_per_N);
  }
  return rc;
}

static void rt_safe_stop(procd* d, const char* why) {
  d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP;
  snprintf(d->stop_reason, sizeof d->stop_reason, "%s", why);
  snprintf(d->message, sizeof d->message, "safe stop: %s", why);
}

/* Soft real-time mode: one period = drain the LCM socket (handlers copy), act on the
 * latest axis state (or hold the last one for at most H periods), cut, publish the force.
 * Returns 1 on a signal, 0 otherwise. */
static int rt_loop(procd* d, int sigfd, double status_hz, gd_rt* rt) {
  int lfd = lcm_get_fileno(d->lcm);
  double status_period = 1.0 / status_hz, next_status = 0, next_resume = 0;
  int64_t since_rx = 0;
  while (!d->stop && d->state_code != GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP &&
         d->state_code != GRINDMSG_DAEMON_STATUS_T_STATE_ERROR) {
    gd_rt_wait(rt);
    d->rt_periods = rt->periods + rt->skipped; /* deadlines passed since the start */
    for (;;) { /* drain without blocking */
      fd_set fds;
      FD_ZERO(&fds);
      FD_SET(lfd, &fds);
      FD_SET(sigfd, &fds);
      struct timeval tv = {0, 0};
      int r = select((lfd > sigfd ? lfd : sigfd) + 1, &fds, NULL, NULL, &tv);
      if (r <= 0) break;
      if (FD_ISSET(sigfd, &fds) && gd_signal_pending(sigfd)) return 1;
      if (FD_ISSET(lfd, &fds)) lcm_handle(d->lcm);
    }
    int64_t from = 0, to = 0;
    int ip = d->cur_pass;
    int prc = 0;
    if (d->slot_new) {
      d->slot_new = 0;
      d->held = 0;
      since_rx = 0;
      if (d->cur_pass >= 0 && d->have_cur && d->slot.pass_index != d->cur_pass &&
          !(d->slot.flags & (GRINDMSG_AXIS_STATE_T_FLAG_HOLD | GRINDMSG_AXIS_STATE_T_FLAG_RETRACT))) {
        /* The next stroke's first axis state superseded the last one(s) of this stroke (a
         * stall): finish this stroke with the axis state in use before moving on, so that
         * no step of it is left uncut. */
        int64_t end = d->pass_start[d->cur_pass] +
                      grind_pass_steps(&d->model, &d->passes[d->cur_pass]);
        if (d->next_cut < end) {
          prc = cut_steps(d, d->cur_pass, d->next_cut, end);
          d->steps_cut += end - d->next_cut;
          d->steps_caught_up += end - d->next_cut;
          d->next_cut = end;
        }
      }
      d->cur = d->slot;
      d->have_cur = 1;
      if (d->cur.flags & (GRINDMSG_AXIS_STATE_T_FLAG_HOLD | GRINDMSG_AXIS_STATE_T_FLAG_RETRACT)) {
        d->detect_periods = 0;
        rt_safe_stop(d, "the dynamics daemon announced feed hold / wheel retract");
        break;
      }
      ip = d->cur.pass_index;
      if (ip != d->cur_pass) { /* a new stroke: snapshot, checkpoint, rebase, as offline */
        snapshot_take(d, d->cur_pass, d->next_cut - 1);
        checkpoint(d, d->cur.step, ip);
        grind_zbuffer_rebase(&d->model, d->state, d->cur.datum_z_m);
        d->cur_pass = ip;
        d->next_cut = d->pass_start[ip]; /* from its first step: none left out */
      }
      if (d->state_code == GRINDMSG_DAEMON_STATUS_T_STATE_READY)
        d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_RUNNING;
      /* from where the z-buffer was cut to: steps of periods whose axis state was
       * superseded in the slot (after a stall) are cut now, with the latest deviation */
      from = d->next_cut;
      to = d->cur.step + d->nsub;
    } else if (d->have_rx) { /* nothing fresh: hold the last axis state */
      d->k.late++;
      d->held++;
      since_rx++;
      if (d->held > d->hold_max) {
        d->detect_periods = since_rx;
        char why[120];
        snprintf(why, sizeof why, "no axis state for %d periods (hold limit %d): peer lost",
                 d->held, d->hold_max);
        rt_safe_stop(d, why);
        break;
      }
      from = d->next_cut;
      to = d->next_cut + d->nsub;
    }
    if (d->have_rx) {
      int64_t end = d->pass_start[ip] + grind_pass_steps(&d->model, &d->passes[ip]);
      if (to > end) to = end;
      int rc = prc < 0 ? prc : from < to ? cut_steps(d, ip, from, to) : 0;
      if (from < to) d->steps_cut += to - from;
      if (to > d->next_cut) d->next_cut = to;
      grindmsg_process_force_t* f = &d->last;
      memset(f, 0, sizeof *f);
      f->step = d->seq++;
      f->pass_index = ip;
      f->status = rc < 0 ? rc : 0;
      grind_output_to_array(&d->state->out, f->out);
      grind_output_to_array(&d->state->raw, f->raw);
      f->removed_m3 = d->state->removed_m3;
      d->next_step = d->next_cut;
      publish_force(d);
      if (rc < 0) {
        snprintf(d->message, sizeof d->message, "step %lld: %s", (long long)(to - 1),
                 grind_strerror(rc));
        d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_ERROR;
      }
    }
    if (d->ckpt_child > 0) ckpt_reap(d, 0);
    if (d->snap_offset >= 0) snapshot_pump(d, SNAP_TILES_PER_PERIOD);
    double now = gd_mono_s();
    if (d->resuming && now >= next_resume) {
      announce_resume(d);
      next_resume = now + 0.02;
    }
    if (now >= next_status) {
      d->k.deadline_misses = rt->misses;
      d->k.process_warnings = d->state->warnings[0] + d->state->warnings[1];
      gd_publish_status(d->lcm, NAME, d->state_code, d->next_step - 1, &d->k, d->message);
      gd_watchdog_tick();
      next_status = now + status_period;
    }
  }
  return 0;
}

static void usage(FILE* f) {
  fprintf(f,
          "usage: " NAME " --config FILE [options]\n"
          "The process daemon of the libgrind co-simulation: z-buffer and force model.\n"
          "  -c, --config FILE       run configuration (key = value; see docs/cosim.md)\n"
          "  -u, --lcm-url URL       LCM URL (default " GD_DEFAULT_URL ")\n"
          "  -s, --surface-out FILE  final z-buffer heights, nx*ny float64 (at exit)\n"
          "  -S, --status-out FILE   final status report, JSON (at exit)\n"
          "  -r, --status-hz HZ      status/heartbeat rate on GRIND_STATUS (default 10)\n"
          "  -m, --mode MODE         lockstep (default) or realtime\n"
          "  -p, --period-us N       real-time period (default 1000)\n"
          "  -H, --hold-periods H    real time: hold the last axis state for at most H\n"
          "                          periods, then a safe stop (default 5)\n"
          "  -k, --checkpoint-dir DIR  surface checkpoint at each stroke start, DIR/stroke-NNNN.ckpt\n"
          "  -K, --keep-checkpoints N  keep the newest N (default 2; 0 keeps all)\n"
          "  -R, --resume            load the newest checkpoint in --checkpoint-dir and go on\n"
          "                          from its stroke (the dynamics daemon rolls back to it)\n"
          "  -h, --help\n");
}

int main(int argc, char** argv) {
  const char *conf_path = NULL, *url = GD_DEFAULT_URL, *surface_out = NULL, *status_out = NULL;
  double status_hz = 10, period_us = 1000;
  const char* mode = "lockstep";
  int hold_max = 5, keep = 2, resume = 0;
  const char* ckpt_dir = NULL;
  static const struct option opts[] = {
      {"config", required_argument, 0, 'c'},      {"lcm-url", required_argument, 0, 'u'},
      {"surface-out", required_argument, 0, 's'}, {"status-out", required_argument, 0, 'S'},
      {"status-hz", required_argument, 0, 'r'},   {"help", no_argument, 0, 'h'},
      {"mode", required_argument, 0, 'm'},        {"period-us", required_argument, 0, 'p'},
      {"hold-periods", required_argument, 0, 'H'}, {"checkpoint-dir", required_argument, 0, 'k'},
      {"keep-checkpoints", required_argument, 0, 'K'}, {"resume", no_argument, 0, 'R'},
      {0, 0, 0, 0}};
  int o;
  while ((o = getopt_long(argc, argv, "c:u:s:S:r:m:p:H:k:K:Rh", opts, NULL)) != -1) {
    switch (o) {
      case 'c': conf_path = optarg; break;
      case 'u': url = optarg; break;
      case 's': surface_out = optarg; break;
      case 'S': status_out = optarg; break;
      case 'r': status_hz = atof(optarg); break;
      case 'm': mode = optarg; break;
      case 'p': period_us = atof(optarg); break;
      case 'H': hold_max = atoi(optarg); break;
      case 'k': ckpt_dir = optarg; break;
      case 'K': keep = atoi(optarg); break;
      case 'R': resume = 1; break;
      case 'h': usage(stdout); return 0;
      default: usage(stderr); return 2;
    }
  }
  int rt_mode = !strcmp(mode, "realtime");
  if (!conf_path || !(status_hz > 0 && status_hz <= 1000) ||
      (!rt_mode && strcmp(mode, "lockstep") != 0) || !(period_us >= 10 && period_us <= 1e6) ||
      hold_max < 0 || keep < 0 || (resume && !ckpt_dir)) {
    if (resume && !ckpt_dir) fprintf(stderr, NAME ": error: --resume needs --checkpoint-dir\n");
    usage(stderr);
    return 2;
  }
  char err[1000];
  grind_runconf conf;
  static procd d;
  if (grind_runconf_read(&conf, conf_path, err, sizeof err) < 0 ||
      grind_runconf_model(&conf, &d.model, err, sizeof err) < 0) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 2;
  }
  d.config_hash = grind_runconf_hash(&conf);
  d.state = grind_state_make(&d.model, err, sizeof err);
  if (!d.state) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 2;
  }
  const char* init = grind_runconf_get(&conf, "initial_heights");
  if (init && read_heights(&d, init, err, sizeof err) < 0) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 2;
  }
  d.ckpt_dir = ckpt_dir;
  d.ckpt_keep = keep;
  d.ckpt_last_pass = -1;
  d.session = ((int64_t)getpid() << 32) ^ gd_utime();
  d.cur_pass = -1;
  if (resume) { /* the newest checkpoint, or the initial surface when there is none yet */
    char path[600];
    grind_checkpoint_info info;
    if (ckpt_newest(ckpt_dir, path, sizeof path) >= 0) {
      if (grind_checkpoint_read(&d.model, d.state, &info, path, err, sizeof err) < 0) {
        fprintf(stderr, NAME ": error: --resume: %s\n", err);
        return 2;
      }
      if (info.tag != d.config_hash) {
        fprintf(stderr, NAME ": error: --resume: %s was written for another run configuration "
                "(hash %016llx; %s has %016llx)\n", path, (unsigned long long)info.tag,
                conf_path, (unsigned long long)d.config_hash);
        return 2;
      }
      d.resume_step = info.step;
      d.resume_pass = info.pass_index;
      d.cur_pass = info.pass_index - 1; /* the state the stroke starts from, before its rebase */
      d.ckpt_last_pass = info.pass_index;
      snprintf(d.resumed_from, sizeof d.resumed_from, "%s", path);
      fprintf(stderr, NAME ": resuming from %s (stroke %d, step %lld)\n", path,
              info.pass_index, (long long)info.step);
    } else {
      fprintf(stderr, NAME ": --resume: no checkpoint in %s: starting from the initial "
              "surface\n", ckpt_dir);
    }
    d.next_step = d.resume_step;
    d.resuming = 1;
  }
  d.rt = rt_mode;
  d.hold_max = hold_max;
  if (grind_runconf_passes(&conf, &d.passes, &d.npasses, err, sizeof err) < 0) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 2;
  }
  d.pass_start = calloc((size_t)d.npasses + 1, sizeof *d.pass_start);
  d.snap_z = calloc((size_t)d.model.ny, sizeof *d.snap_z);
  if (!d.pass_start || !d.snap_z) {
    fprintf(stderr, NAME ": error: out of memory\n");
    return 3;
  }
  for (int i = 0; i < d.npasses; i++) {
    d.pass_start[i] = d.total_steps;
    d.total_steps += grind_pass_steps(&d.model, &d.passes[i]);
  }
  d.snap_offset = -1;
  if (rt_mode) {
    d.nsub = (int64_t)floor(1e-6 * period_us / d.model.cfg.dt_s + 0.5);
    if (d.nsub < 1) d.nsub = 1;
  }
  grind_runconf_free(&conf);
  int sigfd = gd_signals_install();
  d.lcm = lcm_create(url);
  if (!d.lcm || sigfd < 0) {
    fprintf(stderr, NAME ": error: cannot open LCM at %s\n", url);
    return 3;
  }
  lcm_subscribe(d.lcm, GD_CH_AXIS, on_axis, &d);
  lcm_subscribe(d.lcm, GD_CH_CONTROL, on_control, &d);
  lcm_subscribe(d.lcm, GD_CH_STATUS, on_status, &d);
  d.state_code = GRINDMSG_DAEMON_STATUS_T_STATE_READY;
  gd_notify("READY=1");
  double period = 1.0 / status_hz, next_status = gd_mono_s();
  int lfd = lcm_get_fileno(d.lcm);
  int interrupted = 0;
  static gd_rt rt;
  char rt_json[700] = "";
  if (rt_mode) {
    if (gd_rt_init(&rt, (int64_t)(period_us * 1e3), 4 * d.total_steps / d.nsub + 600000) < 0) {
      fprintf(stderr, NAME ": error: out of memory\n");
      return 3;
    }
    gd_rt_setup(NAME, 60);
    gd_rt_start(&rt, rt.period_ns / 2);
    interrupted = rt_loop(&d, sigfd, status_hz, &rt);
    d.k.deadline_misses = rt.misses;
    gd_rt_json(&rt, rt_json, sizeof rt_json);
  }
  double next_resume = 0;
  while (!rt_mode && !d.stop) {
    double now = gd_mono_s();
    if (d.resuming && now >= next_resume) {
      announce_resume(&d);
      next_resume = now + 0.05;
    }
    if (now >= next_status) {
      d.k.process_warnings = d.state->warnings[0] + d.state->warnings[1];
      gd_publish_status(d.lcm, NAME, d.state_code, d.next_step - 1, &d.k, d.message);
      gd_watchdog_tick();
      next_status = now + period;
    }
    double wait = next_status - now;
    if (d.resuming && next_resume - now < wait) wait = next_resume - now;
    if (wait < 0) wait = 0;
    struct timeval tv = {(time_t)wait, (suseconds_t)((wait - (double)(time_t)wait) * 1e6)};
    fd_set fds;
    FD_ZERO(&fds);
    FD_SET(lfd, &fds);
    FD_SET(sigfd, &fds);
    int r = select((lfd > sigfd ? lfd : sigfd) + 1, &fds, NULL, NULL, &tv);
    if (r < 0 && errno != EINTR) break;
    if (r > 0 && FD_ISSET(sigfd, &fds) && gd_signal_pending(sigfd)) {
      interrupted = 1;
      break;
    }
    if (r > 0 && FD_ISSET(lfd, &fds)) lcm_handle(d.lcm);
  }
  gd_notify("STOPPING=1");
  ckpt_reap(&d, 1);
  int rc = 0;
  if (d.state_code == GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP) {
    rc = 3;
    fprintf(stderr, NAME ": %s\n", d.message);
  } else if (d.state_code != GRINDMSG_DAEMON_STATUS_T_STATE_ERROR) {
    d.state_code = GRINDMSG_DAEMON_STATUS_T_STATE_DONE;
  }
  if (d.cur_pass >= 0 && d.state_code == GRINDMSG_DAEMON_STATUS_T_STATE_DONE) {
    snapshot_take(&d, d.cur_pass, d.next_step - 1); /* the last stroke's profile */
    snapshot_pump(&d, 0);
  }
  if (surface_out && write_surface(&d, surface_out) < 0) {
    fprintf(stderr, NAME ": error: cannot write %s: %s\n", surface_out, strerror(errno));
    rc = 1;
  }
  d.k.process_warnings = d.state->warnings[0] + d.state->warnings[1];
  gd_publish_status(d.lcm, NAME, d.state_code, d.next_step - 1, &d.k, d.message);
  if (status_out) {
    char extra[4000];
    int ne = snprintf(extra, sizeof extra,
             "  \"interrupted\": %s,\n  \"removed_m3\": %.17g,\n"
             "  \"removed_volume_m3\": %.17g,\n  \"nx\": %d,\n  \"ny\": %d,\n"
             "  \"warnings\": [%lld, %lld],\n  \"mode\": \"%s\"",
             interrupted ? "true" : "false", d.state->removed_m3,
             grind_zbuffer_removed_volume(&d.model, d.state), d.model.nx, d.model.ny,
             (long long)d.state->warnings[0], (long long)d.state->warnings[1], mode);
    if (ne > 0 && ne < (int)sizeof extra)
      ne += snprintf(extra + ne, sizeof extra - (size_t)ne,
                     ",\n  \"checkpoint_dir\": \"%s\",\n  \"checkpoints_written\": %lld,\n"
                     "  \"checkpoints_failed\": %lld,\n  \"checkpoints_skipped\": %lld,\n"
                     "  \"checkpoint_last_stroke\": %d,\n  \"checkpoint_fork_us_max\": %.1f,\n"
                     "  \"resumed_from\": \"%s\",\n  \"resumed_stroke\": %d,\n"
                     "  \"resumed_step\": %lld,\n  \"surface_snapshots_sent\": %lld", d.ckpt_dir ? d.ckpt_dir : "",
                     (long long)d.ckpt_written, (long long)d.ckpt_failed,
                     (long long)d.ckpt_skipped, d.ckpt_last_pass, 1e-3 * (double)d.ckpt_fork_ns_max,
                     d.resumed_from, d.resumed_from[0] ? d.resume_pass : -1,
                     (long long)d.resume_step, (long long)d.snaps_sent);
    if (rt_mode && ne > 0 && ne < (int)sizeof extra)
      snprintf(extra + ne, sizeof extra - (size_t)ne,
               ",\n%s,\n  \"rt_steps_per_period\": %lld,\n  \"rt_hold_periods\": %d,\n"
               "  \"rt_steps_cut\": %lld,\n  \"rt_steps_caught_up\": %lld,\n"
               "  \"rt_forces_sent\": %lld,\n"
               "  \"rt_detect_periods\": %lld,\n  \"safe_stop_reason\": \"%s\"",
               rt_json, (long long)d.nsub, d.hold_max, (long long)d.steps_cut,
               (long long)d.steps_caught_up,
               (long long)d.seq, (long long)d.detect_periods, d.stop_reason);
    if (gd_write_status_json(status_out, NAME, d.state_code, d.next_step - 1, &d.k, d.message,
                             extra) < 0)
      rc = 1;
  }
  lcm_destroy(d.lcm);
  grind_state_free(d.state);
  return rc;
}
