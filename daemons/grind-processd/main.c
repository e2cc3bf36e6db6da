/*
 * grind-processd -- the process daemon: the z-buffer workpiece and the force model.  The
 * modules are listed in procd.h; this file only wires them.
 *
 * It owns a libgrind model and state.  For every axis_state_t it accepts (the pose the
 * process sees, the step's implicit compliance and energy scale, computed by grind-dynamicsd
 * with grind_loop_begin) it runs grind_step_scaled and answers with a process_force_t (the
 * filtered and the raw outputs); it knows nothing of where the setpoints come from.  In
 * lockstep every step is answered (a repeat, sent again after a lost answer, from the
 * stored output without stepping twice); in soft real time (realtime.c) once a period.
 * Surface checkpoints and --resume: checkpoints.c.  Shutdown (SIGINT, SIGTERM or a
 * run_control_t STOP with the run's config hash): the surface is written (--surface-out),
 * the final status too (--status-out), then exit 0.
 */
#define _POSIX_C_SOURCE 200809L
#include <getopt.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "procd.h"

static void usage(FILE* f) {
  fprintf(f,
          "usage: " NAME " --config FILE [options]\n"
          "The process daemon of the libgrind co-simulation: z-buffer and force model.\n"
          "  -c, --config FILE       run configuration (key = value; see docs/cosim.md)\n"
          "  -u, --lcm-url URL       LCM URL (default " GD_DEFAULT_URL ")\n"
          "  -X, --transport T       the per-step messages: " GD_TRANSPORT_HELP "\n"
          "  -s, --surface-out FILE  final z-buffer heights, nx*ny float64 (at exit)\n"
          "  -S, --status-out FILE   final status report, JSON (at exit)\n"
          "  -L, --log FILE          an LCM event log of every message it sends on LCM\n"
          "                          (lcm-logplayer, lcm.EventLog; written by a thread)\n"
          "  -r, --status-hz HZ      status/heartbeat rate on GRIND_STATUS (default 10)\n"
          "  -m, --mode MODE         lockstep (default) or realtime\n"
          "  -p, --period-us N       real-time period (default 1000)\n"
          "      --hold-ms MS        real time: hold the last axis state for at most MS ms\n"
          "                          without a fresh one, then a safe stop (default %g;\n"
          "                          docs/cosim.md)\n"
          "  -H, --hold-periods H    real time: the hold limit in periods instead of --hold-ms\n"
          "      --spin-us N         lockstep: poll for the next axis state N us before\n"
          "                          sleeping (default %g; 0: sleep at once; docs/cosim.md)\n"
          "  -k, --checkpoint-dir DIR  surface checkpoint at each segment start (and every\n"
          "                          checkpoint.every_steps steps), DIR/stroke-NNNN.ckpt\n"
          "  -K, --keep-checkpoints N  keep the newest N (default 2; 0 keeps all)\n"
          "  -R, --resume            load the newest checkpoint in --checkpoint-dir and go on\n"
          "                          from its step (the dynamics daemon rolls back to it)\n"
          "  -h, --help\n", GD_HOLD_MS_DEFAULT, GD_SPIN_US_DEFAULT);
}

/* 0, 1 for --help, 2 for a bad option (usage printed). */
static int parse_options(int argc, char** argv, options* o) {
  *o = (options){NULL, GD_DEFAULT_URL, NULL, NULL, "lockstep", NULL, NULL, 10, 1000, -1, 2, 0,
                 "lcm", GD_HOLD_MS_DEFAULT, GD_SPIN_US_DEFAULT};
  static const struct option opts[] = {
      {"config", required_argument, 0, 'c'},      {"lcm-url", required_argument, 0, 'u'},
      {"surface-out", required_argument, 0, 's'}, {"status-out", required_argument, 0, 'S'},
      {"status-hz", required_argument, 0, 'r'},   {"help", no_argument, 0, 'h'},
      {"mode", required_argument, 0, 'm'},        {"period-us", required_argument, 0, 'p'},
      {"hold-periods", required_argument, 0, 'H'}, {"checkpoint-dir", required_argument, 0, 'k'},
      {"keep-checkpoints", required_argument, 0, 'K'}, {"resume", no_argument, 0, 'R'},
      {"transport", required_argument, 0, 'X'}, {"log", required_argument, 0, 'L'},
      {"hold-ms", required_argument, 0, 1005},
      {"spin-us", required_argument, 0, 1006},
      {0, 0, 0, 0}};
  int c;
  while ((c = getopt_long(argc, argv, "c:u:s:S:r:m:p:H:k:K:RX:L:h", opts, NULL)) != -1) {
    switch (c) {
      case 'c': o->conf_path = optarg; break;
      case 'u': o->url = optarg; break;
      case 's': o->surface_out = optarg; break;
      case 'S': o->status_out = optarg; break;
      case 'r': o->status_hz = atof(optarg); break;
      case 'm': o->mode = optarg; break;
      case 'p': o->period_us = atof(optarg); break;
      case 'H': o->hold_max = atoi(optarg); break;
      case 'k': o->ckpt_dir = optarg; break;
      case 'K': o->keep = atoi(optarg); break;
      case 'R': o->resume = 1; break;
      case 'X': o->transport = optarg; break;
      case 'L': o->log = optarg; break;
      case 1005: o->hold_ms = atof(optarg); break;
      case 1006: o->spin_us = atof(optarg); break;
      case 'h': usage(stdout); return 1;
      default: usage(stderr); return 2;
    }
  }
  if (!o->conf_path || !(o->status_hz > 0 && o->status_hz <= 1000) ||
      (strcmp(o->mode, "realtime") != 0 && strcmp(o->mode, "lockstep") != 0) ||
      !(o->period_us >= 10 && o->period_us <= 1e6) || o->hold_max < -1 ||
      !(o->hold_ms >= 0 && o->hold_ms <= 1e6) || o->keep < 0 ||
      !(o->spin_us >= 0 && o->spin_us <= 1e5) ||
      (o->resume && !o->ckpt_dir)) {
    if (o->resume && !o->ckpt_dir) fprintf(stderr, NAME ": error: --resume needs --checkpoint-dir\n");
    usage(stderr);
    return 2;
  }
  return 0;
}

/* The model, the state (initial heights, or the resumed checkpoint); 0 or a GRIND_E*
 * code with the message in err. */
static int setup(procd* d, char* err, size_t errsz) {
  grind_runconf conf;
  int rc = grind_runconf_read(&conf, d->opt.conf_path, err, errsz);
  if (rc < 0) return rc;
  if ((rc = grind_runconf_model(&conf, &d->model, err, errsz)) == 0)
    rc = grind_runconf_checkpoint_every(&conf, &d->checkpoint_every, err, errsz);
  d->config_hash = grind_runconf_hash(&conf);
  const char* init = grind_runconf_get(&conf, "initial_heights");
  char init_path[600] = "";
  if (init) snprintf(init_path, sizeof init_path, "%s", init);
  grind_runconf_free(&conf);
  if (rc < 0) return rc;
  if (!(d->state = grind_state_make(&d->model, err, errsz))) return GRIND_ENOMEM;
  if (init_path[0] && (rc = surf_read_heights(d, init_path, err, errsz)) < 0) return rc;
  d->ck.dir = d->opt.ckpt_dir;
  d->ck.keep = d->opt.keep;
  d->ck.last_index = -1;
  d->seg_start = -1;
  d->seg_index = -1;
  d->session = ((int64_t)getpid() << 32) ^ gd_utime();
  if (d->opt.resume && (rc = ckpt_resume(d, err, errsz)) < 0) return rc;
  d->rt = !strcmp(d->opt.mode, "realtime");
  if (d->rt) {
    d->r.nsub = (int64_t)floor(1e-6 * d->opt.period_us / d->model.cfg.dt_s + 0.5);
    if (d->r.nsub < 1) d->r.nsub = 1;
  }
  if (surf_init(d) < 0) {
    snprintf(err, errsz, "out of memory for the surface profile (%d rows)", d->model.ny);
    return GRIND_ENOMEM;
  }
  return GRIND_OK;
}

/* Lockstep: the handlers do the work; this loop sends the status and the RESUME
 * announcements.  1 on a signal. */
static int run_lockstep(procd* d) {
  double period = 1.0 / d->opt.status_hz, next_status = gd_mono_s(), next_resume = 0;
  while (!d->stop) {
    double now = gd_mono_s();
    if (d->resuming && now >= next_resume) {
      proc_announce_resume(d);
      next_resume = now + 0.05;
    }
    if (now >= next_status) {
      d->k.process_warnings = d->state->warnings[0] + d->state->warnings[1];
      gd_send_status(&d->t, NAME, d->state_code, d->next_step - 1, d->message);
      gd_watchdog_tick();
      next_status = now + period;
    }
    double wait = next_status - now;
    if (d->resuming && next_resume - now < wait) wait = next_resume - now;
    if (gd_transport_wait(&d->t, wait) < 0) return 1;
  }
  return 0;
}

static int run_realtime(procd* d, gd_rt* rt, char* rt_json, size_t n) {
  int64_t cap = 600000;
  if (gd_rt_init(rt, (int64_t)(d->opt.period_us * 1e3), cap) < 0) return GRIND_ENOMEM;
  gd_hold_init(&d->r.hold, d->opt.hold_max >= 0 ? -1 : d->opt.hold_ms, d->opt.hold_max,
               1e-6 * d->opt.period_us);
  gd_rt_setup(NAME, 60);
  gd_rt_start(rt, rt->period_ns / 2);
  int interrupted = proc_realtime(d, rt);
  d->k.deadline_misses = rt->misses;
  gd_rt_json(rt, rt_json, n);
  return interrupted;
}

/* The surface file, the final status and its JSON report; the exit status. */
static int finish(procd* d, int interrupted, const char* rt_json) {
  gd_notify("STOPPING=1");
  ckpt_reap(d, 1);
  int rc = 0;
  if (d->state_code == GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP) {
    rc = 3;
    fprintf(stderr, NAME ": %s\n", d->message);
  } else if (d->state_code != GRINDMSG_DAEMON_STATUS_T_STATE_ERROR) {
    d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_DONE;
  }
  if (d->seg_index >= 0 && d->state_code == GRINDMSG_DAEMON_STATUS_T_STATE_DONE) {
    surf_take(d, d->next_step - 1); /* the last segment's profile */
    surf_pump(d, 0);
  }
  if (d->opt.surface_out && surf_write(d, d->opt.surface_out) < 0) {
    fprintf(stderr, NAME ": error: cannot write %s\n", d->opt.surface_out);
    rc = 1;
  }
  d->k.process_warnings = d->state->warnings[0] + d->state->warnings[1];
  gd_send_status(&d->t, NAME, d->state_code, d->next_step - 1, d->message);
  /* the last event sent: the counts are final.  An incomplete log is said here and in
   * the status (log.failed, log.error), not in the exit status: the run's own outputs
   * (surface, status) are whole, and whoever reads the log checks it (./grind cosim) */
  if (gd_transport_log_close(&d->t) < 0)
    fprintf(stderr, NAME ": warning: the log %s is incomplete: %lld of %lld events not "
            "written (%s)\n", d->opt.log, (long long)d->k.log_failed,
            (long long)d->k.log_events, d->k.log_error);
  if (!d->opt.status_out) return rc;
  const ckpts* c = &d->ck;
  const rt_state* r = &d->r;
  char extra[6000], hold_json[700] = "";
  if (d->rt) gd_hold_json(&d->r.hold, hold_json, sizeof hold_json);
  int ne = snprintf(extra, sizeof extra,
           "  \"interrupted\": %s,\n  \"removed_m3\": %.17g,\n"
           "  \"removed_volume_m3\": %.17g,\n  \"nx\": %d,\n  \"ny\": %d,\n"
           "  \"warnings\": [%lld, %lld],\n  \"mode\": \"%s\",\n  \"segments\": %d",
           interrupted ? "true" : "false", d->state->removed_m3,
           grind_zbuffer_removed_volume(&d->model, d->state), d->model.nx, d->model.ny,
           (long long)d->state->warnings[0], (long long)d->state->warnings[1], d->opt.mode,
           d->seg_index + 1);
  if (ne > 0 && ne < (int)sizeof extra)
    ne += snprintf(extra + ne, sizeof extra - (size_t)ne,
                   ",\n  \"checkpoint_dir\": \"%s\",\n  \"checkpoints_written\": %lld,\n"
                   "  \"checkpoints_failed\": %lld,\n  \"checkpoints_skipped\": %lld,\n"
                   "  \"checkpoint_last_stroke\": %d,\n  \"checkpoint_fork_us_max\": %.1f,\n"
                   "  \"resumed_from\": \"%s\",\n  \"resumed_stroke\": %d,\n"
                   "  \"resumed_step\": %lld,\n  \"surface_snapshots_sent\": %lld",
                   c->dir ? c->dir : "", (long long)c->written, (long long)c->failed,
                   (long long)c->skipped, c->last_index, 1e-3 * (double)c->fork_ns_max,
                   d->resumed_from, d->resumed_from[0] ? d->resume_index : -1,
                   (long long)d->resume_step, (long long)d->sp.sent);
  if (d->rt && ne > 0 && ne < (int)sizeof extra)
    snprintf(extra + ne, sizeof extra - (size_t)ne,
             ",\n%s,\n  \"rt_steps_per_period\": %lld,\n%s,\n"
             "  \"rt_steps_cut\": %lld,\n  \"rt_steps_caught_up\": %lld,\n"
             "  \"rt_forces_sent\": %lld,\n"
             "  \"rt_detect_periods\": %lld,\n  \"safe_stop_reason\": \"%s\"",
             rt_json, (long long)r->nsub, hold_json, (long long)r->steps_cut,
             (long long)r->steps_caught_up, (long long)r->forces_sent,
             (long long)r->detect_periods, r->stop_reason);
  if (gd_write_status_json(d->opt.status_out, NAME, d->state_code, d->next_step - 1, &d->k,
                           d->message, extra) < 0)
    rc = 1;
  return rc;
}

int main(int argc, char** argv) {
  static procd d;
  int rc = parse_options(argc, argv, &d.opt);
  if (rc) return rc == 1 ? 0 : 2;
  char err[1000];
  if (setup(&d, err, sizeof err) < 0) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 2;
  }
  if (gd_transport_start(&d.t, d.opt.url, d.opt.transport, &d.k, &proc_handlers, &d, err,
                         sizeof err) < 0 ||
      (d.opt.log && gd_transport_log(&d.t, d.opt.log, err, sizeof err) < 0)) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 3;
  }
  if (!d.rt) d.t.spin_s = 1e-6 * d.opt.spin_us;
  d.state_code = GRINDMSG_DAEMON_STATUS_T_STATE_READY;
  gd_notify("READY=1");
  static gd_rt rt;
  char rt_json[1400] = "";
  int interrupted = d.rt ? run_realtime(&d, &rt, rt_json, sizeof rt_json) : run_lockstep(&d);
  if (interrupted < 0) {
    fprintf(stderr, NAME ": error: out of memory\n");
    return 3;
  }
  rc = finish(&d, interrupted, rt_json);
  gd_transport_close(&d.t);
  grind_state_free(d.state);
  gd_rt_free(&rt);
  free(d.sp.z);
  return rc;
}
