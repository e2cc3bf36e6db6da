/*
 * grind-dynamicsd -- the machine-dynamics daemon: structure, effects and the programme.
 *
 * It follows the built-in pass programme of the run configuration (the CNC arrives with
 * the CAN issue): for each stroke and step it takes the commanded pose (grind_pass_pose),
 * runs grind_loop_begin (effects' pose hooks, the structure's free response and known
 * feedthrough, the implicit compliance), sends the result to grind-processd as an
 * axis_state_t, waits for that step's process_force_t and runs grind_loop_end with the
 * raw force.  These are the calls grind_loop_run_pass makes in one process, with the same
 * numbers in the same order (doubles travel bit-exact), so a lockstep run reproduces the
 * offline simulator bit for bit.
 *
 * Lockstep and lost datagrams: LCM is UDP; if the answer does not come within
 * --retransmit-ms the same axis state is sent again (the process daemon answers a repeat
 * from its stored output without stepping twice).  No answer within --peer-timeout-s:
 * the peer is taken as dead, the run ends in the safe state (feed hold, wheel retract,
 * announced on GRIND_AXIS_STATE) with exit status 3.
 *
 * Soft real-time mode (--mode realtime --period-us N --hold-periods H): a fixed period;
 * each period advances the programme and the structure round(period / dt) steps with the
 * latest force received (the handler only copies it) and publishes the axis state of the
 * period's first step; without a fresh force for more than H periods: safe stop (feed
 * hold, wheel retract), exit 3.  The policy is in docs/cosim.md.
 *
 * A restarted process daemon (grind-processd --resume) announces a run_control_t RESUME
 * with the first step of the stroke of its newest surface checkpoint.  This daemon keeps
 * a snapshot of its own changing state (loop, structure, record length) at every stroke
 * start, rolls back to the one of that step, truncates its record and goes on from there
 * (once per process-daemon session): in lockstep the run then ends bit for bit as if
 * nothing had happened.  The restart must come within --peer-timeout-s.
 *
 * Records: one row of GRIND_REC_NCOLS doubles per step (as grind_loop_run_pass writes
 * them) to --record FILE, buffered.  At the end: a run_control_t STOP (so that the
 * process daemon writes its surface and exits), the final status (--status-out).
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <unistd.h>

#include "gd_common.h"
#include "grindmsg_axis_state_t.h"
#include "grindmsg_daemon_status_t.h"
#include "grindmsg_process_force_t.h"
#include "grindmsg_run_control_t.h"

#define NAME "grind-dynamicsd"
#define MAX_ABS_FORCE_N 1e7

typedef struct dynd {
  lcm_t* lcm;
  int sigfd;
  grind_model model;
  grind_loop_model lm;          /* the loop's constant part: structure and effects */
  grind_loop_data ld;           /* its changing part; no process state: that is processd's */
  grind_dyn* dyn;               /* the structure (NULL: rigid), owned */
  uint64_t config_hash;

  int64_t step;                 /* the step waiting for its force */
  int have_force;
  grindmsg_process_force_t force;
  int peer_seen;                /* a grind-processd status arrived */
  int interrupted;

  int state_code;
  gd_counters k;
  char message[240];
  double status_period, next_status;

  /* soft real-time mode */
  int rt;
  int have_rx;                  /* a force was accepted */
  int64_t last_rx_seq;          /* its step field (the process daemon's period count) */
  int slot_new;
  int64_t rt_periods;
  grindmsg_process_force_t slot; /* latest accepted, copied by the handler */

  /* resume after a process-daemon restart */
  const int64_t* pass_start;    /* global first step of each stroke */
  int npasses;
  int64_t resume_req;           /* the step a RESUME asked for, -1 none */
  int64_t resume_session, last_resume_session;
  int64_t rollbacks, steps_redone, safe_stops;
} dynd;

/* The changing state at a stroke's start, for the rollback on RESUME.  Its step is the
 * stroke's first (pass_start), which is also the number of record rows before it. */
typedef struct stroke_snap {
  int valid;
  unsigned char* loop;          /* grind_loop_save: loop, structure and effects' state */
  double t0;                    /* the record's time at the stroke start (accumulated) */
} stroke_snap;

static int force_valid(const grindmsg_process_force_t* f) {
  if (!gd_all_finite(f->out, GRIND_OUT_N) || !gd_all_finite(f->raw, GRIND_OUT_N) ||
      !isfinite(f->removed_m3))
    return -1;
  for (int i = 0; i < GRIND_OUT_N; i++)
    if (fabs(f->out[i]) > MAX_ABS_FORCE_N || fabs(f->raw[i]) > MAX_ABS_FORCE_N) return -1;
  if (f->out[GRIND_OUT_CELLS] < 0 || f->raw[GRIND_OUT_CELLS] < 0 || f->raw[GRIND_OUT_FN] < 0 ||
      f->pass_index < 0)
    return -1;
  return 0;
}

static void on_force(const lcm_recv_buf_t* rb, const char* ch, void* user) {
  dynd* d = user;
  grindmsg_process_force_t f;
  if (!GD_DECODE(grindmsg_process_force_t, rb, &f)) {
    d->k.rx_bad_decode++;
    return;
  }
  if (force_valid(&f) < 0) {
    d->k.rx_bad_value++;
    return;
  }
  if (d->rt) { /* copy and count only; the periodic loop uses the latest */
    if (d->have_rx && f.step == d->last_rx_seq) {
      d->k.rx_duplicate++;
      return;
    }
    if (d->have_rx && f.step < d->last_rx_seq) {
      d->k.rx_bad_step++; /* out of order */
      return;
    }
    if (f.step > d->rt_periods + 100) { /* more than the peer can have sent */
      d->k.rx_bad_step++;
      return;
    }
    if (d->have_rx) d->k.lost += f.step - d->last_rx_seq - 1;
    d->k.rx_ok++;
    d->have_rx = 1;
    d->last_rx_seq = f.step;
    d->slot = f;
    d->slot_new = 1;
    return;
  }
  if (f.step != d->step || d->have_force) {
    if (f.step < d->step || (f.step == d->step && d->have_force)) d->k.rx_duplicate++;
    else d->k.rx_bad_step++;
    return;
  }
  d->k.rx_ok++;
  d->force = f;
  d->have_force = 1;
}

static void on_status(const lcm_recv_buf_t* rb, const char* ch, void* user) {
  dynd* d = user;
  grindmsg_daemon_status_t s;
  if (!GD_DECODE(grindmsg_daemon_status_t, rb, &s)) {
    d->k.rx_bad_decode++;
    return;
  }
  s.name[sizeof s.name - 1] = 0;
  if (!strcmp((const char*)s.name, "grind-processd") &&
      s.state >= GRINDMSG_DAEMON_STATUS_T_STATE_READY)
    d->peer_seen = 1;
}

static void on_control(const lcm_recv_buf_t* rb, const char* ch, void* user) {
  dynd* d = user;
  grindmsg_run_control_t c;
  if (!GD_DECODE(grindmsg_run_control_t, rb, &c)) {
    d->k.rx_bad_decode++;
    return;
  }
  /* Our own STOP comes back through the loopback; of the others only a restarted process
   * daemon's RESUME is acted on: this run's hash, a new session, a stroke's first step not
   * ahead of us (the loop rolls back to it). */
  if (c.command != GRINDMSG_RUN_CONTROL_T_CMD_RESUME) return;
  if ((uint64_t)c.config_hash != d->config_hash || c.step < 0 || c.step > d->step) {
    d->k.rx_bad_value++;
    return;
  }
  int ok = 0;
  for (int i = 0; i < d->npasses && !ok; i++) ok = d->pass_start[i] == c.step;
  if (!ok) {
    d->k.rx_bad_value++;
    return;
  }
  if (c.session == d->last_resume_session) return; /* a repeat of one already honoured */
  d->k.rx_ok++;
  d->resume_req = c.step;
  d->resume_session = c.session;
}

static void status_if_due(dynd* d) {
  double now = gd_mono_s();
  if (now < d->next_status) return;
  gd_publish_status(d->lcm, NAME, d->state_code, d->step - 1, &d->k, d->message);
  gd_watchdog_tick();
  d->next_status = now + d->status_period;
}

/* Waits up to timeout_s for LCM traffic or a signal; handles one message.  Returns -1 on
 * a signal. */
static int pump(dynd* d, double timeout_s) {
  int lfd = lcm_get_fileno(d->lcm);
  struct timeval tv = {(time_t)timeout_s,
                       (suseconds_t)((timeout_s - (double)(time_t)timeout_s) * 1e6)};
  fd_set fds;
  FD_ZERO(&fds);
  FD_SET(lfd, &fds);
  FD_SET(d->sigfd, &fds);
  int r = select((lfd > d->sigfd ? lfd : d->sigfd) + 1, &fds, NULL, NULL, &tv);
  if (r > 0 && FD_ISSET(d->sigfd, &fds) && gd_signal_pending(d->sigfd)) {
    d->interrupted = 1;
    return -1;
  }
  if (r > 0 && FD_ISSET(lfd, &fds)) lcm_handle(d->lcm);
  return 0;
}

static void safe_stop(dynd* d, const grind_pass* pass, int pass_index) {
  /* Feed hold and wheel retract: the last commanded X, Y, the wheel raised clear of the
   * workpiece's top face, flagged so that the process does not cut. */
  grindmsg_axis_state_t a;
  memset(&a, 0, sizeof a);
  a.utime = gd_utime();
  a.step = d->step;
  a.pass_index = pass_index;
  a.flags = GRINDMSG_AXIS_STATE_T_FLAG_HOLD | GRINDMSG_AXIS_STATE_T_FLAG_RETRACT;
  a.x_m = pass->x_m;
  a.y_m = d->ld.out.pose.y_m;
  a.z_m = 0.005; /* 5 mm above the original top face */
  a.omega_rad_per_s = pass->omega_rad_per_s;
  a.datum_z_m = pass->z_m;
  if (!isfinite(a.y_m)) a.y_m = 0;
  grindmsg_axis_state_t_publish(d->lcm, GD_CH_AXIS, &a);
  d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP;
}

/* The axis-state message of one step: the pose the process is to see (p), the commanded
 * one (cmd, for records), the implicit compliance c and the wheel angle at the step's
 * start.  utime is left for the caller to stamp just before publishing. */
static grindmsg_axis_state_t axis_message(const dynd* d, int pass_index, const grind_pass* pass,
                                          const grind_pose* cmd, const grind_seen* seen,
                                          double angle) {
  const grind_pose* p = &seen->pose;
  grindmsg_axis_state_t a;
  memset(&a, 0, sizeof a);
  a.step = d->step;
  a.pass_index = pass_index;
  a.datum_z_m = pass->z_m;
  a.x_m = p->x_m;
  a.y_m = p->y_m;
  a.z_m = p->z_m;
  a.omega_rad_per_s = p->omega_rad_per_s;
  a.extra_compliance_m_per_N = seen->compliance_m_per_N;
  a.wheel_angle_rad = angle;
  a.cmd_y_m = cmd->y_m;
  a.cmd_z_m = cmd->z_m;
  return a;
}

/* One record row, as grind_loop_run_pass writes it offline. */
static void write_row(FILE* rec, const dynd* d, double t, const grindmsg_process_force_t* f) {
  double row[GRIND_REC_NCOLS];
  grind_output out, raw;
  grind_output_from_array(f->out, &out);
  grind_output_from_array(f->raw, &raw);
  grind_loop_record_row(&d->ld, t, &out, &raw, row);
  fwrite(row, sizeof row, 1, rec);
}

/* ---- stroke snapshots and the rollback on RESUME ------------------------------------ */

typedef struct snapshots {
  stroke_snap* s;
  int n;                        /* strokes */
} snapshots;

static int snapshots_make(snapshots* S, const dynd* d, int npasses) {
  S->n = npasses;
  S->s = calloc((size_t)npasses + 1, sizeof *S->s);
  if (!S->s) return -1;
  size_t nb = grind_loop_save_bytes(&d->lm);
  for (int i = 0; i < npasses; i++)
    if (!(S->s[i].loop = malloc(nb))) return -1;
  return 0;
}

static void snapshots_free(snapshots* S) {
  for (int i = 0; S->s && i < S->n; i++) free(S->s[i].loop);
  free(S->s);
  S->s = NULL;
}

/* At the start of stroke ip (allocates nothing: real-time safe). */
static void snapshot_take(const dynd* d, snapshots* S, int ip, double t0) {
  stroke_snap* sn = &S->s[ip];
  sn->valid = 1;
  grind_loop_save(&d->lm, &d->ld, sn->loop);
  sn->t0 = t0;
}

/* Rolls the loop, structure and record back to the start of the stroke whose first step
 * d->resume_req asked for (at most stroke *ip) and moves the programme position (*ip,
 * *k, *t0) there; 0, -1 if there is no snapshot of it (counted, nothing changed), -2 on
 * a failure (message set). */
static int rollback(dynd* d, snapshots* S, FILE* rec, int* ip, int64_t* k, double* t0) {
  int target = -1, upto = *ip;
  for (int i = 0; i <= upto && i < S->n; i++)
    if (S->s[i].valid && d->pass_start[i] == d->resume_req) target = i;
  d->last_resume_session = d->resume_session;
  d->resume_req = -1;
  if (target < 0) {
    d->k.rx_bad_value++;
    return -1;
  }
  stroke_snap* sn = &S->s[target];
  const int64_t step = d->pass_start[target];
  if (grind_loop_restore(&d->lm, &d->ld, sn->loop) < 0) {
    snprintf(d->message, sizeof d->message, "rollback to stroke %d failed", target);
    return -2;
  }
  if (rec && (fflush(rec) != 0 ||
              ftruncate(fileno(rec), (off_t)(step * (int64_t)(GRIND_REC_NCOLS * sizeof(double)))) != 0 ||
              fseek(rec, 0, SEEK_END) != 0)) {
    snprintf(d->message, sizeof d->message, "rollback: cannot truncate the record: %s",
             strerror(errno));
    return -2;
  }
  d->rollbacks++;
  d->steps_redone += d->step - step;
  fprintf(stderr, NAME ": the process daemon resumed from its checkpoint of stroke %d: "
          "rolled back from step %lld to %lld\n", target, (long long)d->step, (long long)step);
  *t0 = sn->t0;
  d->step = step;
  *ip = target;
  *k = 0;
  return 0;
}

/* Real time, after a safe stop for a lost peer: waits up to await_s for a restarted
 * process daemon's RESUME (the wheel stays retracted).  1 when one came, 0 on timeout,
 * -1 on a signal. */
static int await_resume(dynd* d, double await_s);

/* Soft real-time mode: each period drains the LCM socket (the handler copies the latest
 * force), applies the hold policy, advances the programme and the structure nsub loop
 * steps with the latest force and publishes the axis state of the period's first step.
 * Returns the exit status (0 done, 1 signal, 3 safe stop, 4 process/structure error);
 * *ip_out is the stroke reached. */
static int rt_run(dynd* d, const grind_pass* passes, int npasses, FILE* rec, gd_rt* rt,
                  int64_t nsub, int hold_max, double peer_timeout_s, double await_s,
                  snapshots* S, int* ip_out, int64_t* detect_periods) {
  const grind_model* m = &d->model;
  int lfd = lcm_get_fileno(d->lcm);
  grindmsg_process_force_t latest;
  memset(&latest, 0, sizeof latest);     /* zero force until the first answer */
  int held = 0, ip = 0, rc = 0;
  int64_t k = 0, since_rx = 0;
  double t0 = 0, start = gd_mono_s();
  while (ip < npasses) {
    gd_rt_wait(rt);
    d->rt_periods = rt->periods + rt->skipped; /* deadlines passed since the start */
    for (;;) {
      fd_set fds;
      FD_ZERO(&fds);
      FD_SET(lfd, &fds);
      FD_SET(d->sigfd, &fds);
      struct timeval tv = {0, 0};
      int r = select((lfd > d->sigfd ? lfd : d->sigfd) + 1, &fds, NULL, NULL, &tv);
      if (r <= 0) break;
      if (FD_ISSET(d->sigfd, &fds) && gd_signal_pending(d->sigfd)) {
        d->interrupted = 1;
        *ip_out = ip;
        return 1;
      }
      if (FD_ISSET(lfd, &fds)) lcm_handle(d->lcm);
    }
    int lost_peer = 0;
    if (d->slot_new) {
      d->slot_new = 0;
      latest = d->slot;
      held = 0;
      since_rx = 0;
    } else if (d->have_rx) {
      d->k.late++;
      held++;
      since_rx++;
      if (held > hold_max) {
        *detect_periods = since_rx;
        snprintf(d->message, sizeof d->message,
                 "no process force for %d periods (hold limit %d): peer lost, safe stop "
                 "(feed hold, wheel retract)", held, hold_max);
        lost_peer = 1;
      }
    } else if (gd_mono_s() - start > peer_timeout_s) {
      snprintf(d->message, sizeof d->message,
               "no process force within %g s of the start: safe stop", peer_timeout_s);
      lost_peer = 1;
    }
    if (lost_peer) {
      rc = 3;
      if (await_s <= 0) break;
      /* Feed hold and retract now; then wait for a restarted process daemon. */
      safe_stop(d, &passes[ip], ip);
      d->safe_stops++;
      gd_publish_status(d->lcm, NAME, d->state_code, d->step - 1, &d->k, d->message);
      int got = await_resume(d, await_s);
      if (got < 0) {
        *ip_out = ip;
        return 1;
      }
      if (got == 0) break;
      if (rollback(d, S, rec, &ip, &k, &t0) == -2) {
        rc = 4;
        break;
      }
      rc = 0;
      d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_RUNNING;
      snprintf(d->message, sizeof d->message, "resumed at stroke %d after a safe stop (the "
               "process daemon was restarted from its checkpoint)", ip);
      d->have_rx = 0; /* a new process daemon: its force count starts again at 0 */
      d->slot_new = 0;
      memset(&latest, 0, sizeof latest);
      held = 0;
      since_rx = 0;
      start = gd_mono_s();
      gd_rt_start(rt, 0); /* the wait is not a string of deadline misses */
      continue;
    }
    if (latest.status < 0) {
      snprintf(d->message, sizeof d->message, "the process refused a step: %s",
               grind_strerror(latest.status));
      rc = 4;
      break;
    }
    const grind_pass* pass = &passes[ip];
    int64_t n = grind_pass_steps(m, pass);
    grind_output raw;
    grind_output_from_array(latest.raw, &raw);
    int lrc = 0;
    if (k == 0) snapshot_take(d, S, ip, t0);
    for (int64_t j = 0; j < nsub && k < n && lrc >= 0; j++, k++) {
      grind_pose cmd;
      grind_seen seen;
      double angle = d->ld.wheel_angle_rad;
      grind_pass_pose(m, pass, k, &cmd);
      grind_loop_begin(&d->lm, &d->ld, &cmd, &seen);
      if (j == 0) {
        grindmsg_axis_state_t a = axis_message(d, ip, pass, &cmd, &seen, angle);
        a.utime = gd_utime();
        grindmsg_axis_state_t_publish(d->lcm, GD_CH_AXIS, &a);
      }
      lrc = grind_loop_end(&d->lm, &d->ld, &raw);
      if (rec) write_row(rec, d, t0 + (double)k * m->cfg.dt_s, &latest);
      d->step++;
    }
    if (lrc < 0) {
      snprintf(d->message, sizeof d->message, "the structure diverged at step %lld "
               "(machine.diverge_limit_mm): the coupling went unstable", (long long)d->step - 1);
      rc = 4;
      break;
    }
    if (k >= n) {
      t0 += (double)n * m->cfg.dt_s;
      k = 0;
      ip++;
    }
    d->k.deadline_misses = rt->misses;
    status_if_due(d);
  }
  *ip_out = ip < npasses ? ip + 1 : ip;
  return rc;
}

static int await_resume(dynd* d, double await_s) {
  double t_end = gd_mono_s() + await_s;
  while (gd_mono_s() < t_end) {
    status_if_due(d);
    if (pump(d, 0.01) < 0) return -1;
    if (d->resume_req >= 0) return 1;
  }
  snprintf(d->message, sizeof d->message,
           "peer lost, safe stop (feed hold, wheel retract); no process daemon resumed "
           "within %g s", await_s);
  return 0;
}

static void usage(FILE* f) {
  fprintf(f,
          "usage: " NAME " --config FILE [options]\n"
          "The machine-dynamics daemon of the libgrind co-simulation (lockstep or soft real time).\n"
          "  -c, --config FILE        run configuration (key = value; see docs/cosim.md)\n"
          "  -u, --lcm-url URL        LCM URL (default " GD_DEFAULT_URL ")\n"
          "  -o, --record FILE        per-step records, GRIND_REC_NCOLS float64 a row\n"
          "  -S, --status-out FILE    final status report, JSON\n"
          "  -r, --status-hz HZ       status/heartbeat rate (default 10)\n"
          "  -t, --retransmit-ms MS   re-send a step's axis state after MS (default 50)\n"
          "  -T, --peer-timeout-s S   no answer for S seconds: peer dead, safe stop (default 5)\n"
          "  -w, --wait-peer-s S      wait up to S seconds for grind-processd (default 10)\n"
          "  -m, --mode MODE          lockstep (default) or realtime\n"
          "  -p, --period-us N        real-time period (default 1000)\n"
          "  -H, --hold-periods H     real time: hold the last force for at most H periods,\n"
          "                           then a safe stop (default 5)\n"
          "  -A, --await-resume-s S   real time: after a safe stop for a lost process daemon,\n"
          "                           keep the wheel retracted and wait up to S s for a\n"
          "                           restarted one (--resume); 0 (default): exit 3\n"
          "  -h, --help\n");
}

int main(int argc, char** argv) {
  const char *conf_path = NULL, *url = GD_DEFAULT_URL, *record = NULL, *status_out = NULL;
  double status_hz = 10, retransmit_ms = 50, peer_timeout_s = 5, wait_peer_s = 10;
  double period_us = 1000, await_s = 0;
  const char* mode = "lockstep";
  int hold_max = 5;
  static const struct option opts[] = {
      {"config", required_argument, 0, 'c'},        {"lcm-url", required_argument, 0, 'u'},
      {"record", required_argument, 0, 'o'},        {"status-out", required_argument, 0, 'S'},
      {"status-hz", required_argument, 0, 'r'},     {"retransmit-ms", required_argument, 0, 't'},
      {"peer-timeout-s", required_argument, 0, 'T'}, {"wait-peer-s", required_argument, 0, 'w'},
      {"help", no_argument, 0, 'h'},                {"mode", required_argument, 0, 'm'},
      {"period-us", required_argument, 0, 'p'},     {"hold-periods", required_argument, 0, 'H'},
      {"await-resume-s", required_argument, 0, 'A'},
      {0, 0, 0, 0}};
  int o;
  while ((o = getopt_long(argc, argv, "c:u:o:S:r:t:T:w:m:p:H:A:h", opts, NULL)) != -1) {
    switch (o) {
      case 'c': conf_path = optarg; break;
      case 'u': url = optarg; break;
      case 'o': record = optarg; break;
      case 'S': status_out = optarg; break;
      case 'r': status_hz = atof(optarg); break;
      case 't': retransmit_ms = atof(optarg); break;
      case 'T': peer_timeout_s = atof(optarg); break;
      case 'w': wait_peer_s = atof(optarg); break;
      case 'm': mode = optarg; break;
      case 'p': period_us = atof(optarg); break;
      case 'H': hold_max = atoi(optarg); break;
      case 'A': await_s = atof(optarg); break;
      case 'h': usage(stdout); return 0;
      default: usage(stderr); return 2;
    }
  }
  if (!conf_path || !(status_hz > 0 && status_hz <= 1000) || !(retransmit_ms > 0) ||
      !(peer_timeout_s > 0) || !(wait_peer_s >= 0) ||
      (strcmp(mode, "realtime") != 0 && strcmp(mode, "lockstep") != 0) ||
      !(period_us >= 10 && period_us <= 1e6) || hold_max < 0 || !(await_s >= 0)) {
    usage(stderr);
    return 2;
  }
  static dynd d;
  char err[600];
  grind_runconf conf;
  grind_pass* passes = NULL;
  int npasses = 0;
  if (grind_runconf_read(&conf, conf_path, err, sizeof err) < 0 ||
      grind_runconf_model(&conf, &d.model, err, sizeof err) < 0 ||
      grind_runconf_passes(&conf, &passes, &npasses, err, sizeof err) < 0 ||
      grind_runconf_loop(&conf, &d.model, &d.lm, &d.dyn, err, sizeof err) < 0) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 2;
  }
  d.config_hash = grind_runconf_hash(&conf);
  grind_runconf_free(&conf);
  grind_loop_reset(&d.lm, &d.ld);
  int64_t* pass_start = calloc((size_t)npasses + 1, sizeof *pass_start);
  if (!pass_start) {
    fprintf(stderr, NAME ": error: out of memory\n");
    return 3;
  }
  for (int i = 0; i < npasses; i++)
    pass_start[i + 1] = pass_start[i] + grind_pass_steps(&d.model, &passes[i]);
  d.pass_start = pass_start;
  d.npasses = npasses;
  d.resume_req = -1;
  FILE* rec = NULL;
  if (record && !(rec = fopen(record, "wb"))) {
    fprintf(stderr, NAME ": error: cannot write %s: %s\n", record, strerror(errno));
    return 2;
  }
  if (rec) setvbuf(rec, NULL, _IOFBF, 1 << 20);
  d.sigfd = gd_signals_install();
  d.lcm = lcm_create(url);
  if (!d.lcm || d.sigfd < 0) {
    fprintf(stderr, NAME ": error: cannot open LCM at %s\n", url);
    return 3;
  }
  lcm_subscribe(d.lcm, GD_CH_FORCE, on_force, &d);
  lcm_subscribe(d.lcm, GD_CH_STATUS, on_status, &d);
  lcm_subscribe(d.lcm, GD_CH_CONTROL, on_control, &d);
  d.status_period = 1.0 / status_hz;
  d.next_status = gd_mono_s();
  d.state_code = GRINDMSG_DAEMON_STATUS_T_STATE_READY;
  gd_notify("READY=1");

  int rc = 0;
  double t_wait = gd_mono_s();
  while (!d.peer_seen && !d.interrupted) {
    status_if_due(&d);
    if (pump(&d, 0.02) < 0) break;
    if (gd_mono_s() - t_wait > wait_peer_s) {
      snprintf(d.message, sizeof d.message, "no grind-processd status within %g s", wait_peer_s);
      d.state_code = GRINDMSG_DAEMON_STATUS_T_STATE_ERROR;
      rc = 3;
      break;
    }
  }
  if (d.peer_seen) d.state_code = GRINDMSG_DAEMON_STATUS_T_STATE_RUNNING;

  const grind_model* m = &d.model;
  d.rt = !strcmp(mode, "realtime");
  snapshots S;
  if (snapshots_make(&S, &d, npasses) < 0) {
    fprintf(stderr, NAME ": error: out of memory\n");
    return 3;
  }
  static gd_rt rt;
  char rt_json[700] = "";
  int64_t nsub = 1, detect_periods = 0;
  int ip = 0;
  if (d.rt && d.peer_seen && rc == 0 && !d.interrupted) {
    nsub = (int64_t)floor(1e-6 * period_us / m->cfg.dt_s + 0.5);
    if (nsub < 1) nsub = 1;
    int64_t total = 0;
    for (int i = 0; i < npasses; i++) total += grind_pass_steps(m, &passes[i]);
    if (gd_rt_init(&rt, (int64_t)(period_us * 1e3), total / nsub + npasses + 1000) < 0) {
      fprintf(stderr, NAME ": error: out of memory\n");
      return 3;
    }
    gd_rt_setup(NAME, 70);
    gd_rt_start(&rt, 0);
    rc = rt_run(&d, passes, npasses, rec, &rt, nsub, hold_max, peer_timeout_s, await_s, &S,
                &ip, &detect_periods);
    if (rc == 1) rc = 0; /* a signal: handled below as an interruption */
    d.k.deadline_misses = rt.misses;
  }
  /* Lockstep: stroke ip, step k of it; a stroke's start snapshots what a RESUME rolls
   * back to. */
  double t0 = 0;
  int64_t k = 0;
  for (ip = d.rt ? ip : 0; !d.rt && ip < npasses && d.peer_seen && rc == 0 && !d.interrupted;) {
    const grind_pass* pass = &passes[ip];
    int64_t n = grind_pass_steps(m, pass);
    if (k == 0) snapshot_take(&d, &S, ip, t0);
    grind_pose cmd;
    grind_seen seen;
    grind_pass_pose(m, pass, k, &cmd);
    double angle = d.ld.wheel_angle_rad;
    grind_loop_begin(&d.lm, &d.ld, &cmd, &seen);
    grindmsg_axis_state_t a = axis_message(&d, ip, pass, &cmd, &seen, angle);
    d.have_force = 0;
    double sent = gd_mono_s(), first = sent;
    a.utime = gd_utime();
    grindmsg_axis_state_t_publish(d.lcm, GD_CH_AXIS, &a);
    while (!d.have_force && d.resume_req < 0) {
      status_if_due(&d);
      double now = gd_mono_s();
      if (now - first > peer_timeout_s) {
        snprintf(d.message, sizeof d.message,
                 "no process force for step %lld within %g s: peer lost, safe stop",
                 (long long)d.step, peer_timeout_s);
        rc = 3;
        break;
      }
      if (now - sent > 1e-3 * retransmit_ms) {
        a.utime = gd_utime();
        grindmsg_axis_state_t_publish(d.lcm, GD_CH_AXIS, &a);
        d.k.tx_retransmit++;
        sent = now;
      }
      if (pump(&d, 1e-3 * retransmit_ms) < 0) break;
    }
    if (d.resume_req >= 0) { /* a restarted process daemon: back to its checkpoint's stroke */
      if (rollback(&d, &S, rec, &ip, &k, &t0) == -2) {
        rc = 4;
        break;
      }
      continue;
    }
    if (!d.have_force) break;
    if (d.force.status < 0) {
      snprintf(d.message, sizeof d.message, "the process refused step %lld: %s",
               (long long)d.step, grind_strerror(d.force.status));
      rc = 4;
      break;
    }
    grind_output raw;
    grind_output_from_array(d.force.raw, &raw);
    int lrc = grind_loop_end(&d.lm, &d.ld, &raw);
    if (rec) write_row(rec, &d, t0 + (double)k * m->cfg.dt_s, &d.force);
    d.step++;
    if (lrc < 0) {
      snprintf(d.message, sizeof d.message, "the structure diverged at step %lld "
               "(machine.diverge_limit_mm): the coupling went unstable", (long long)d.step - 1);
      rc = 4;
      break;
    }
    if (++k == n) {
      t0 += (double)n * m->cfg.dt_s;
      k = 0;
      ip++;
    }
  }
  if (!d.rt && ip < npasses && (rc != 0 || d.interrupted)) ip++; /* strokes begun */
  snapshots_free(&S);
  if (rc != 0 || d.interrupted) {
    safe_stop(&d, &passes[ip > 0 ? ip - 1 : 0], ip > 0 ? ip - 1 : 0);
    if (rc != 0 && d.state_code != GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP)
      d.state_code = GRINDMSG_DAEMON_STATUS_T_STATE_ERROR;
    if (d.interrupted && rc == 0) {
      snprintf(d.message, sizeof d.message, "interrupted at step %lld: safe stop",
               (long long)d.step);
      rc = 1;
    }
  } else {
    d.state_code = GRINDMSG_DAEMON_STATUS_T_STATE_DONE;
  }
  /* End of the run: tell the process daemon to flush its surface and exit. */
  grindmsg_run_control_t stop = {gd_utime(), d.step - 1, GRINDMSG_RUN_CONTROL_T_CMD_STOP,
                                 (int64_t)d.config_hash, 0};
  grindmsg_run_control_t_publish(d.lcm, GD_CH_CONTROL, &stop);
  gd_notify("STOPPING=1");
  if (rec && fclose(rec) != 0) rc = rc ? rc : 1;
  gd_publish_status(d.lcm, NAME, d.state_code, d.step - 1, &d.k, d.message);
  if (d.rt) gd_rt_json(&rt, rt_json, sizeof rt_json); /* sorts: after the STOP went out */
  if (status_out) {
    grind_dyn_stats ds = {0};
    if (d.dyn) grind_dyn_get_stats(d.dyn, &ds);
    char extra[1600];
    int ne = snprintf(extra, sizeof extra,
             "  \"interrupted\": %s,\n  \"steps\": %lld,\n  \"passes\": %d,\n"
             "  \"dyn_failures\": %lld,\n  \"exit_status\": %d,\n  \"mode\": \"%s\",\n"
             "  \"rollbacks\": %lld,\n  \"steps_redone\": %lld,\n  \"safe_stops\": %lld",
             d.interrupted ? "true" : "false", (long long)d.step, ip, (long long)ds.failures, rc,
             mode, (long long)d.rollbacks, (long long)d.steps_redone, (long long)d.safe_stops);
    if (d.rt && ne > 0 && ne < (int)sizeof extra)
      snprintf(extra + ne, sizeof extra - (size_t)ne,
               ",\n%s,\n  \"rt_steps_per_period\": %lld,\n  \"rt_hold_periods\": %d,\n"
               "  \"rt_detect_periods\": %lld,\n  \"safe_stop\": %s",
               rt_json, (long long)nsub, hold_max, (long long)detect_periods,
               d.state_code == GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP ? "true" : "false");
    if (gd_write_status_json(status_out, NAME, d.state_code, d.step - 1, &d.k, d.message,
                             extra) < 0 && rc == 0)
      rc = 1;
  }
  if (d.message[0]) fprintf(stderr, NAME ": %s\n", d.message);
  lcm_destroy(d.lcm);
  grind_dyn_free(d.dyn);
  free(passes);
  free(pass_start);
  return rc;
}
