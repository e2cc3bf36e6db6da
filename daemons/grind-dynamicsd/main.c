/*
 * grind-dynamicsd -- the machine-dynamics daemon: the setpoint source, the structure and
 * the effects.  The modules are listed in dynd.h; this file only wires them.
 *
 * For each step it takes the source's setpoint (the programme of the run configuration,
 * or a table of poses; grind/source.h), runs grind_loop_begin (the effects, the
 * structure's free response and known feedthrough, the implicit compliance), sends the
 * result to grind-processd as an axis_state_t, and with that step's process_force_t runs
 * grind_loop_end.  These are the calls grind_loop_run_pass makes in one process, with the
 * same numbers in the same order, so a lockstep run reproduces the offline simulator bit
 * for bit.  Lockstep (lockstep.c) or soft real time (realtime.c); snapshots for the
 * rollback after a process-daemon restart (snapshots.c); per-step records (recorder.c).
 * At the end: a run_control_t STOP (so that the process daemon writes its surface and
 * exits) and the final status (--status-out).
 */
#define _POSIX_C_SOURCE 200809L
#include <getopt.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "dynd.h"

#define SNAPSHOTS 8

static void usage(FILE* f) {
  fprintf(f,
          "usage: " NAME " --config FILE [options]\n"
          "The machine-dynamics daemon of the libgrind co-simulation (lockstep or soft real time).\n"
          "  -c, --config FILE        run configuration (key = value; see docs/cosim.md)\n"
          "  -u, --lcm-url URL        LCM URL (default " GD_DEFAULT_URL ")\n"
          "  -X, --transport T        the per-step messages: " GD_TRANSPORT_HELP "\n"
          "  -o, --record FILE        per-step records, GRIND_REC_NCOLS float64 a row\n"
          "  -S, --status-out FILE    final status report, JSON\n"
          "  -L, --log FILE           an LCM event log of every message it sends on LCM\n"
          "                           (lcm-logplayer, lcm.EventLog; written by a thread)\n"
          "  -r, --status-hz HZ       status/heartbeat rate (default 10)\n"
          "  -t, --retransmit-ms MS   re-send a step's axis state after MS (default 50)\n"
          "  -T, --peer-timeout-s S   no answer for S seconds: peer dead, safe stop (default 5)\n"
          "  -w, --wait-peer-s S      wait up to S seconds for grind-processd (default 10)\n"
          "  -m, --mode MODE          lockstep (default) or realtime\n"
          "  -p, --period-us N        real-time period (default 1000)\n"
          "      --hold-ms MS         real time: hold the last force for at most MS ms without\n"
          "                           a fresh one, then a safe stop (default %g; docs/cosim.md)\n"
          "  -H, --hold-periods H     real time: the hold limit in periods instead of --hold-ms\n"
          "      --spin-us N          lockstep: poll for the answer N us before sleeping\n"
          "                           (default %g; 0: sleep at once; docs/cosim.md)\n"
          "  -A, --await-resume-s S   real time: after a safe stop for a lost process daemon,\n"
          "                           keep the wheel retracted and wait up to S s for a\n"
          "                           restarted one (--resume); 0 (default): exit 3\n"
          "  -C, --cnc URL            the setpoints from a CNC over CAN: the drives are CiA 402\n"
          "                           nodes X 1, Y 2, Z 3, spindle 4 on URL (can:BUS for the\n"
          "                           userspace bus on its default port, socketcand:HOST:PORT/BUS,\n"
          "                           socketcan:IFNAME); lockstep only; docs/canopen.md\n"
          "      --cnc-home-mm X,Y,Z  the axes at power-up (default: the programme's first\n"
          "                           stroke's X and start Y, Z 1 mm above the top face)\n"
          "      --cnc-wait-s S       wait up to S s for the CNC's first SYNC (default 60)\n"
          "      --cnc-timeout-ms MS  no SYNC for MS ms of waiting: the end of the programme\n"
          "                           when every drive is disabled, else the master is lost\n"
          "                           (quick stop, retract, safe stop) (default 500)\n"
          "      --cnc-log FILE       the drives' demand at the end of every period (CSV):\n"
          "                           the motion, for an offline run of it (./grind sim --motion)\n"
          "  -h, --help\n", GD_HOLD_MS_DEFAULT, GD_SPIN_US_DEFAULT);
}

/* 0, 1 for --help, 2 for a bad option (usage printed). */
static int parse_options(int argc, char** argv, options* o) {
  *o = (options){NULL, GD_DEFAULT_URL, NULL, NULL, "lockstep", NULL, 10, 50, 5, 10, 1000, 0, -1,
                 NULL, NULL, NULL, {0, 0, 0}, 60, 500, "lcm", GD_HOLD_MS_DEFAULT, GD_SPIN_US_DEFAULT};
  static const struct option opts[] = {
      {"config", required_argument, 0, 'c'},        {"lcm-url", required_argument, 0, 'u'},
      {"record", required_argument, 0, 'o'},        {"status-out", required_argument, 0, 'S'},
      {"status-hz", required_argument, 0, 'r'},     {"retransmit-ms", required_argument, 0, 't'},
      {"peer-timeout-s", required_argument, 0, 'T'}, {"wait-peer-s", required_argument, 0, 'w'},
      {"help", no_argument, 0, 'h'},                {"mode", required_argument, 0, 'm'},
      {"period-us", required_argument, 0, 'p'},     {"hold-periods", required_argument, 0, 'H'},
      {"await-resume-s", required_argument, 0, 'A'}, {"cnc", required_argument, 0, 'C'},
      {"cnc-home-mm", required_argument, 0, 1001}, {"cnc-wait-s", required_argument, 0, 1002},
      {"cnc-timeout-ms", required_argument, 0, 1003}, {"cnc-log", required_argument, 0, 1004},
      {"hold-ms", required_argument, 0, 1005},
      {"spin-us", required_argument, 0, 1006},
      {"transport", required_argument, 0, 'X'},  {"log", required_argument, 0, 'L'},
      {0, 0, 0, 0}};
  int c;
  while ((c = getopt_long(argc, argv, "c:u:o:S:r:t:T:w:m:p:H:A:C:X:L:h", opts, NULL)) != -1) {
    switch (c) {
      case 'c': o->conf_path = optarg; break;
      case 'u': o->url = optarg; break;
      case 'o': o->record = optarg; break;
      case 'S': o->status_out = optarg; break;
      case 'r': o->status_hz = atof(optarg); break;
      case 't': o->retransmit_ms = atof(optarg); break;
      case 'T': o->peer_timeout_s = atof(optarg); break;
      case 'w': o->wait_peer_s = atof(optarg); break;
      case 'm': o->mode = optarg; break;
      case 'p': o->period_us = atof(optarg); break;
      case 'H': o->hold_max = atoi(optarg); break;
      case 'A': o->await_s = atof(optarg); break;
      case 'C': o->cnc = optarg; break;
      case 1001: o->cnc_home = optarg; break;
      case 1002: o->cnc_wait_s = atof(optarg); break;
      case 1003: o->cnc_timeout_ms = atof(optarg); break;
      case 1004: o->cnc_log = optarg; break;
      case 1005: o->hold_ms = atof(optarg); break;
      case 1006: o->spin_us = atof(optarg); break;
      case 'X': o->transport = optarg; break;
      case 'L': o->log = optarg; break;
      case 'h': usage(stdout); return 1;
      default: usage(stderr); return 2;
    }
  }
  if (!o->conf_path || !(o->status_hz > 0 && o->status_hz <= 1000) || !(o->retransmit_ms > 0) ||
      !(o->peer_timeout_s > 0) || !(o->wait_peer_s >= 0) ||
      (strcmp(o->mode, "realtime") != 0 && strcmp(o->mode, "lockstep") != 0) ||
      !(o->period_us >= 10 && o->period_us <= 1e6) || o->hold_max < -1 ||
      !(o->hold_ms >= 0 && o->hold_ms <= 1e6) || !(o->await_s >= 0) ||
      !(o->spin_us >= 0 && o->spin_us <= 1e5)) {
    usage(stderr);
    return 2;
  }
  if (o->cnc_home) {
    double h[3];
    char tail;
    if (sscanf(o->cnc_home, "%lf,%lf,%lf%c", &h[0], &h[1], &h[2], &tail) != 3 ||
        !isfinite(h[0]) || !isfinite(h[1]) || !isfinite(h[2]) || fabs(h[0]) > 1e3 ||
        fabs(h[1]) > 1e3 || fabs(h[2]) > 1e3) {
      fprintf(stderr, NAME ": --cnc-home-mm %s: want X,Y,Z in mm, each within +-1000 (the "
              "drives' software limits)\n", o->cnc_home);
      return 2;
    }
    for (int i = 0; i < 3; i++) o->cnc_home_m[i] = 1e-3 * h[i];
  }
  if (o->cnc && (strcmp(o->mode, "lockstep") != 0 || !(o->cnc_wait_s > 0) ||
                 !(o->cnc_timeout_ms >= 10))) {
    fprintf(stderr, NAME ": --cnc runs in lockstep (the master's SYNC is the clock), with "
            "--cnc-wait-s > 0 and --cnc-timeout-ms >= 10\n");
    return 2;
  }
  return 0;
}

/* The model, the loop and the source from the run configuration; 0 or a GRIND_E* code
 * with the message in err. */
static int setup(dynd* d, char* err, size_t errsz) {
  grind_runconf conf;
  int rc = grind_runconf_read(&conf, d->opt.conf_path, err, errsz);
  if (rc < 0) return rc;
  if ((rc = grind_runconf_model(&conf, &d->model, err, errsz)) == 0 &&
      (rc = grind_runconf_loop(&conf, &d->model, &d->lm, &d->dyn, err, errsz)) == 0 &&
      (rc = grind_runconf_source_make(&conf, &d->model, &d->source, err, errsz)) == 0)
    rc = grind_runconf_checkpoint_every(&conf, &d->checkpoint_every, err, errsz);
  d->config_hash = grind_runconf_hash(&conf);
  grind_runconf_free(&conf);
  if (rc < 0) return rc;
  grind_loop_reset(&d->lm, &d->ld);
  const grind_source* src = &d->source.src;
  if ((rc = src->next(src->self, 0, &d->sp)) <= 0) { /* the safe stop's pose before step 0 */
    snprintf(err, errsz, "%s: the setpoint source (%s) has no setpoint", d->opt.conf_path,
             src->name);
    return GRIND_EINVAL;
  }
  if (d->opt.cnc) {
    if (!d->opt.cnc_home) { /* the first stroke's X and start Y, the wheel 1 mm up */
      const grind_programme_source* ps = &d->source.programme;
      if (ps->npasses > 0) {
        d->opt.cnc_home_m[0] = ps->passes[0].x_m;
        d->opt.cnc_home_m[1] = grind_pass_y_start(&d->model, &ps->passes[0]);
      }
      d->opt.cnc_home_m[2] = 1e-3;
    }
    static cnc c;
    if ((rc = cnc_open(&c, d, err, errsz)) < 0) return rc;
    d->cnc = &c;
    d->source.src = cnc_as_source(&c);
    d->sp.cmd = (grind_pose){d->opt.cnc_home_m[0], d->opt.cnc_home_m[1], d->opt.cnc_home_m[2],
                             0};
  }
  if (snaps_make(&d->snaps, d, SNAPSHOTS) < 0) {
    snprintf(err, errsz, "out of memory for the snapshots");
    return GRIND_ENOMEM;
  }
  return rec_open(&d->rec, d->opt.record, err, errsz);
}

/* Waits for grind-processd's status; 0, 3 when it did not come, 1 on a signal. */
static int wait_for_peer(dynd* d) {
  double t0 = gd_mono_s();
  while (!d->peer_seen) {
    dyn_status_if_due(d);
    if (gd_transport_wait(&d->t, 0.02) < 0) return 1;
    if (gd_mono_s() - t0 > d->opt.wait_peer_s) {
      snprintf(d->message, sizeof d->message, "no grind-processd status within %g s",
               d->opt.wait_peer_s);
      d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_ERROR;
      return 3;
    }
  }
  d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_RUNNING;
  return 0;
}

static int run_realtime(dynd* d, gd_rt* rt, char* err, size_t errsz) {
  d->nsub = (int64_t)floor(1e-6 * d->opt.period_us / d->model.cfg.dt_s + 0.5);
  if (d->nsub < 1) d->nsub = 1;
  int64_t total = d->source.table.n ? d->source.table.n
                                    : d->source.programme.first[d->source.programme.npasses];
  if (gd_rt_init(rt, (int64_t)(d->opt.period_us * 1e3), total / d->nsub + 10000) < 0) {
    snprintf(err, errsz, "out of memory for the latency samples");
    return GRIND_ENOMEM;
  }
  gd_hold_init(&d->hold, d->opt.hold_max >= 0 ? -1 : d->opt.hold_ms, d->opt.hold_max,
               1e-6 * d->opt.period_us);
  gd_rt_setup(NAME, 70);
  gd_rt_start(rt, 0);
  int rc = dyn_realtime(d, rt);
  d->k.deadline_misses = rt->misses;
  return rc;
}

/* The STOP, the final status and its JSON report; the exit status. */
static int finish(dynd* d, int rc, gd_rt* rt) {
  int interrupted = d->t.interrupted;
  if (rc == 1) rc = 0; /* a signal: reported as an interruption below */
  if (rc != 0 || interrupted) {
    dyn_safe_stop(d);
    if (rc != 0 && d->state_code != GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP)
      d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_ERROR;
    if (interrupted && rc == 0) {
      snprintf(d->message, sizeof d->message, "interrupted at step %lld: safe stop",
               (long long)d->step);
      rc = 1;
    }
  } else {
    d->state_code = GRINDMSG_DAEMON_STATUS_T_STATE_DONE;
  }
  /* End of the run: tell the process daemon to flush its surface and exit. */
  grindmsg_run_control_t stop = {0, d->step - 1, GRINDMSG_RUN_CONTROL_T_CMD_STOP,
                                 (int64_t)d->config_hash, 0};
  gd_send_control(&d->t, &stop);
  gd_notify("STOPPING=1");
  if (rec_close(&d->rec) != 0) {
    snprintf(d->message, sizeof d->message, "the record %s is incomplete: a write failed "
             "(disk full?)", d->opt.record);
    if (rc == 0) rc = 1;
  }
  gd_send_status(&d->t, NAME, d->state_code, d->step - 1, d->message);
  /* the last event sent: the counts are final; an incomplete log is said, and in the
   * status, not in the exit status (the records are whole; ./grind cosim checks the log) */
  if (gd_transport_log_close(&d->t) < 0)
    fprintf(stderr, NAME ": warning: the log %s is incomplete: %lld of %lld events not "
            "written (%s)\n", d->opt.log, (long long)d->k.log_failed,
            (long long)d->k.log_events, d->k.log_error);
  char rt_json[1400] = "", hold_json[700] = "";
  if (d->rt) gd_rt_json(rt, rt_json, sizeof rt_json); /* sorts: after the STOP went out */
  if (d->rt) gd_hold_json(&d->hold, hold_json, sizeof hold_json);
  if (d->opt.status_out) {
    grind_dyn_stats ds = {0};
    if (d->dyn) grind_dyn_get_stats(d->dyn, &ds);
    char extra[4096];
    int ne = snprintf(extra, sizeof extra,
             "  \"interrupted\": %s,\n  \"steps\": %lld,\n  \"passes\": %lld,\n"
             "  \"source\": \"%s\",\n  \"dyn_failures\": %lld,\n  \"exit_status\": %d,\n"
             "  \"mode\": \"%s\",\n  \"rollbacks\": %lld,\n  \"steps_redone\": %lld,\n"
             "  \"safe_stops\": %lld,\n",
             interrupted ? "true" : "false", (long long)d->step, (long long)d->segments,
             d->source.src.name, (long long)ds.failures, rc, d->opt.mode,
             (long long)d->rollbacks, (long long)d->steps_redone, (long long)d->safe_stops);
    if (ne > 0 && ne < (int)sizeof extra) {
      if (d->cnc) ne += cnc_json(d->cnc, extra + ne, sizeof extra - (size_t)ne);
      else ne += snprintf(extra + ne, sizeof extra - (size_t)ne, "  \"cnc\": null");
    }
    if (d->rt && ne > 0 && ne < (int)sizeof extra)
      snprintf(extra + ne, sizeof extra - (size_t)ne,
               ",\n%s,\n  \"rt_steps_per_period\": %lld,\n%s,\n"
               "  \"rt_detect_periods\": %lld,\n  \"safe_stop\": %s",
               rt_json, (long long)d->nsub, hold_json, (long long)d->detect_periods,
               d->state_code == GRINDMSG_DAEMON_STATUS_T_STATE_SAFE_STOP ? "true" : "false");
    if (gd_write_status_json(d->opt.status_out, NAME, d->state_code, d->step - 1, &d->k,
                             d->message, extra) < 0 && rc == 0)
      rc = 1;
  }
  if (d->message[0]) fprintf(stderr, NAME ": %s\n", d->message);
  return rc;
}

int main(int argc, char** argv) {
  static dynd d;
  int rc = parse_options(argc, argv, &d.opt);
  if (rc) return rc == 1 ? 0 : 2;
  char err[800];
  if (setup(&d, err, sizeof err) < 0) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 2;
  }
  d.resume_req = -1;
  d.rt = !strcmp(d.opt.mode, "realtime");
  if (gd_transport_start(&d.t, d.opt.url, d.opt.transport, &d.k, &dyn_handlers, &d, err,
                         sizeof err) < 0 ||
      (d.opt.log && gd_transport_log(&d.t, d.opt.log, err, sizeof err) < 0)) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 3;
  }
  if (!d.rt) d.t.spin_s = 1e-6 * d.opt.spin_us;
  d.status_period = 1.0 / d.opt.status_hz;
  d.next_status = gd_mono_s();
  d.state_code = GRINDMSG_DAEMON_STATUS_T_STATE_READY;
  gd_notify("READY=1");
  static gd_rt rt;
  rc = wait_for_peer(&d);
  if (rc == 0) rc = d.rt ? run_realtime(&d, &rt, err, sizeof err) : dyn_lockstep(&d);
  if (rc < 0) {
    fprintf(stderr, NAME ": error: %s\n", err);
    rc = 3;
  }
  rc = finish(&d, rc, &rt);
  gd_transport_close(&d.t);
  snaps_free(&d.snaps);
  if (d.cnc && cnc_close(d.cnc) < 0) {
    fprintf(stderr, NAME ": the --cnc-log %s is incomplete: a write failed (disk full?)\n",
            d.opt.cnc_log);
    if (rc == 0) rc = 1;
  }
  grind_runconf_source_free(&d.source);
  grind_dyn_free(d.dyn);
  gd_rt_free(&rt);
  return rc;
}
