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
#include <sys/select.h>
#include <unistd.h>

#include "gd_common.h"
#include "grindmsg_axis_state_t.h"
#include "grindmsg_daemon_status_t.h"
#include "grindmsg_process_force_t.h"
#include "grindmsg_run_control_t.h"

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
  int state_code;
  gd_counters k;
  char message[200];
} procd;

static void publish_force(procd* d) {
  d->last.utime = gd_utime();
  grindmsg_process_force_t_publish(d->lcm, GD_CH_FORCE, &d->last);
}

static void output_array(const grind_output* o, double* v) {
  v[0] = o->fn_N;
  v[1] = o->ft_N;
  v[2] = o->fx_N;
  v[3] = o->fy_N;
  v[4] = o->fz_N;
  v[5] = o->torque_Nm;
  v[6] = o->mrr_m3_per_s;
  v[7] = o->contact_deflection_m;
  v[8] = o->engaged_cells;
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

static void on_axis(const lcm_recv_buf_t* rb, const char* ch, void* user) {
  procd* d = user;
  grindmsg_axis_state_t a;
  int n = grindmsg_axis_state_t_decode(rb->data, 0, (int)rb->data_size, &a);
  if (n < 0 || (uint32_t)n != rb->data_size) {
    d->k.rx_bad_decode++;
    return;
  }
  if (axis_valid(&a) < 0) {
    d->k.rx_bad_value++;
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
  if (a.pass_index != d->cur_pass) { /* a new stroke: sim.py's proc.rebase(p.z_m) */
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
    output_array(&d->state->out, f->out);
    output_array(&d->state->raw, f->raw);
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
  int n = grindmsg_run_control_t_decode(rb->data, 0, (int)rb->data_size, &c);
  if (n < 0 || (uint32_t)n != rb->data_size) {
    d->k.rx_bad_decode++;
    return;
  }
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
  int n = grindmsg_daemon_status_t_decode(rb->data, 0, (int)rb->data_size, &s);
  if (n < 0 || (uint32_t)n != rb->data_size) {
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

static void usage(FILE* f) {
  fprintf(f,
          "usage: " NAME " --config FILE [options]\n"
          "The process daemon of the libgrind co-simulation: z-buffer and force model.\n"
          "  -c, --config FILE       run configuration (key = value; see docs/cosim.md)\n"
          "  -u, --lcm-url URL       LCM URL (default " GD_DEFAULT_URL ")\n"
          "  -s, --surface-out FILE  final z-buffer heights, nx*ny float64 (at exit)\n"
          "  -S, --status-out FILE   final status report, JSON (at exit)\n"
          "  -r, --status-hz HZ      status/heartbeat rate on GRIND_STATUS (default 10)\n"
          "  -h, --help\n");
}

int main(int argc, char** argv) {
  const char *conf_path = NULL, *url = GD_DEFAULT_URL, *surface_out = NULL, *status_out = NULL;
  double status_hz = 10;
  static const struct option opts[] = {
      {"config", required_argument, 0, 'c'},      {"lcm-url", required_argument, 0, 'u'},
      {"surface-out", required_argument, 0, 's'}, {"status-out", required_argument, 0, 'S'},
      {"status-hz", required_argument, 0, 'r'},   {"help", no_argument, 0, 'h'},
      {0, 0, 0, 0}};
  int o;
  while ((o = getopt_long(argc, argv, "c:u:s:S:r:h", opts, NULL)) != -1) {
    switch (o) {
      case 'c': conf_path = optarg; break;
      case 'u': url = optarg; break;
      case 's': surface_out = optarg; break;
      case 'S': status_out = optarg; break;
      case 'r': status_hz = atof(optarg); break;
      case 'h': usage(stdout); return 0;
      default: usage(stderr); return 2;
    }
  }
  if (!conf_path || !(status_hz > 0 && status_hz <= 1000)) {
    usage(stderr);
    return 2;
  }
  char err[600];
  gd_conf conf;
  static procd d;
  if (gd_conf_read(&conf, conf_path, err, sizeof err) < 0 ||
      gd_conf_model(&conf, &d.model, err, sizeof err) < 0) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 2;
  }
  d.config_hash = conf.hash;
  d.state = grind_state_make(&d.model, err, sizeof err);
  if (!d.state) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 2;
  }
  const char* init = gd_conf_get(&conf, "initial_heights");
  if (init && read_heights(&d, init, err, sizeof err) < 0) {
    fprintf(stderr, NAME ": error: %s\n", err);
    return 2;
  }
  gd_conf_free(&conf);
  d.cur_pass = -1;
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
  while (!d.stop) {
    double now = gd_mono_s();
    if (now >= next_status) {
      d.k.process_warnings = d.state->warnings[0] + d.state->warnings[1];
      gd_publish_status(d.lcm, NAME, d.state_code, d.next_step - 1, &d.k, d.message);
      gd_notify("WATCHDOG=1");
      next_status = now + period;
    }
    double wait = next_status - now;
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
  if (d.state_code != GRINDMSG_DAEMON_STATUS_T_STATE_ERROR)
    d.state_code = GRINDMSG_DAEMON_STATUS_T_STATE_DONE;
  int rc = 0;
  if (surface_out && write_surface(&d, surface_out) < 0) {
    fprintf(stderr, NAME ": error: cannot write %s: %s\n", surface_out, strerror(errno));
    rc = 1;
  }
  d.k.process_warnings = d.state->warnings[0] + d.state->warnings[1];
  gd_publish_status(d.lcm, NAME, d.state_code, d.next_step - 1, &d.k, d.message);
  if (status_out) {
    char extra[400];
    snprintf(extra, sizeof extra,
             "  \"interrupted\": %s,\n  \"removed_m3\": %.17g,\n"
             "  \"removed_volume_m3\": %.17g,\n  \"nx\": %d,\n  \"ny\": %d,\n"
             "  \"warnings\": [%lld, %lld]",
             interrupted ? "true" : "false", d.state->removed_m3,
             grind_zbuffer_removed_volume(&d.model, d.state), d.model.nx, d.model.ny,
             (long long)d.state->warnings[0], (long long)d.state->warnings[1]);
    if (gd_write_status_json(status_out, NAME, d.state_code, d.next_step - 1, &d.k, d.message,
                             extra) < 0)
      rc = 1;
  }
  lcm_destroy(d.lcm);
  grind_state_free(d.state);
  return rc;
}
