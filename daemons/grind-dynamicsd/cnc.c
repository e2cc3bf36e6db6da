/*
 * cnc.c -- grind-dynamicsd --cnc URL: the setpoints come from a CNC over CAN (dynd.h).
 *
 * The machine's four CiA 402 drives (X traverse, Y table, Z infeed in cyclic synchronous
 * position, the spindle in cyclic synchronous velocity; daemons/canopen/drives.h) are
 * nodes on the bus.  The master's SYNC is the clock: each SYNC begins one interpolation
 * period (0x60C2, a whole number of simulation steps), in which the drives go linearly
 * from the demand of the SYNC before to the demand this SYNC applied (the target the
 * master's RPDO carried, or a stop ramp's point), one step at a time through the closed
 * loop as every other source's setpoints do.  At the period's end the axes' actual values
 * (the feed drives' positions when effects.servo models them, the demand otherwise) are
 * what the next SYNC's TPDOs report, and the drive clock (ramps, following-error
 * time-out) moves on by the period.  docs/canopen.md, "The drives in grind-dynamicsd".
 *
 * The master lost (no SYNC for --cnc-timeout-ms of waiting, or a node's heartbeat
 * consumer or SYNC watchdog fired): every drive's abort-connection reaction (0x6007, quick
 * stop by default), the wheel retracted at GD_CNC_LIFT_M_PER_S by GD_CNC_LIFT_M, the drives
 * running on their own (periods without SYNC) until every ramp has ended and the lift is
 * done; then the run ends in the safe stop (exit 3) and the process daemon keeps its
 * surface.  The run ends normally when no SYNC comes for that time and every drive that
 * was enabled is disabled again.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "dynd.h"

#define INC_M 1e-7                        /* a linear axis's increment: 0.1 um */
#define SPINDLE_INC_PER_REV 65536.0
#define GD_CNC_LIFT_M 1e-3                /* the retract's height */
#define GD_CNC_LIFT_M_PER_S 20e-3         /* and speed */
#define TWO_PI 6.283185307179586
#define MIN_OMEGA 1e-3                    /* rad/s: what a stopped spindle is sent as */
#define CONTACT_OMEGA 1.0                 /* rad/s: in contact below this is a fault */
#define EC_NO_SPINDLE 0xFF10              /* manufacturer EMCY: contact, spindle stopped */

static double clamp_omega(double w) { return w > MIN_OMEGA ? w : MIN_OMEGA; }

/* The drives' demand as a pose (the spindle's velocity in rad/s). */
static void demand_pose(const co_drives* D, grind_pose* p) {
  p->x_m = D->node[CO_AXIS_X].drive.demand_pos * INC_M;
  p->y_m = D->node[CO_AXIS_Y].drive.demand_pos * INC_M;
  p->z_m = D->node[CO_AXIS_Z].drive.demand_pos * INC_M;
  p->omega_rad_per_s = D->node[CO_AXIS_SPINDLE].drive.demand_vel * (TWO_PI / SPINDLE_INC_PER_REV);
}

static int any_enabled(const co_drives* D) {
  for (int i = 0; i < CO_DRIVES_N; i++)
    if (co402_drive_enabled(&D->node[i])) return 1;
  return 0;
}

static int any_ramping_or_lifting(const cnc* c) {
  for (int i = 0; i < CO_DRIVES_N; i++)
    if (c->D.node[i].drive.ramping) return 1;
  return c->lost && c->lift_m < GD_CNC_LIFT_M;
}

static int any_retract(const co_drives* D) {
  for (int i = 0; i < CO_DRIVES_N; i++)
    if (D->node[i].retract) return 1;
  return 0;
}

/* The axes' actual values at the end of a period, into the nodes (the next SYNC's TPDOs). */
static void set_actuals(cnc* c) {
  const dynd* d = c->d;
  const double* servo = grind_loop_effect_state(&d->lm, &d->ld, "servo");
  /* servo's state: started, x (Y, Z), v (Y, Z), set_prev (Y, Z) */
  double y = c->to.y_m, z = c->to.z_m, vy = c->vel[1], vz = c->vel[2]; /* z: with the lift */
  if (servo && servo[0] != 0) {
    y = servo[1];
    z = servo[2];
    vy = servo[3];
    vz = servo[4];
  }
  const double pos[3] = {c->to.x_m, y, z}, vel[3] = {c->vel[0], vy, vz};
  for (int i = 0; i < 3; i++)
    co402_set_actual(&c->D.node[i], (int32_t)lrint(pos[i] / INC_M), (int32_t)lrint(vel[i] / INC_M));
  co_node* s = &c->D.node[CO_AXIS_SPINDLE];
  co402_set_actual(s, s->drive.demand_pos, s->drive.demand_vel);
}

/* The next period's line, from the demand now in the nodes. */
static void begin_period(cnc* c, int64_t first) {
  double T = co402_period_s(&c->D.node[CO_AXIS_Y]);
  c->nsub = (int64_t)floor(T / c->d->model.cfg.dt_s + 0.5);
  if (c->nsub < 1) c->nsub = 1;
  c->period_s = (double)c->nsub * c->d->model.cfg.dt_s;
  c->first = first;
  c->from = c->to;
  demand_pose(&c->D, &c->to);
  if (c->lost) {
    c->lift_m += GD_CNC_LIFT_M_PER_S * c->period_s;
    if (c->lift_m > GD_CNC_LIFT_M) c->lift_m = GD_CNC_LIFT_M;
  }
  c->to.z_m += c->lift_m;
  if (c->log) /* the motion, exactly (%.17g round-trips a double) */
    fprintf(c->log, "%lld,%lld,%lld,%.17g,%.17g,%.17g,%.17g,%d\n", (long long)c->periods,
            (long long)first, (long long)c->nsub, c->to.x_m, c->to.y_m, c->to.z_m,
            c->to.omega_rad_per_s, c->lost);
  c->vel[0] = (c->to.x_m - c->from.x_m) / c->period_s;
  c->vel[1] = (c->to.y_m - c->from.y_m) / c->period_s;
  c->vel[2] = (c->to.z_m - c->from.z_m) / c->period_s;
  c->periods++;
}

/* The master is gone: every drive's abort-connection reaction, once. */
static void master_lost(cnc* c, uint16_t code, const char* why) {
  if (c->lost) return;
  c->lost = 1;
  for (int i = 0; i < CO_DRIVES_N; i++) {
    co_node* n = &c->D.node[i];
    if (!n->retract) {
      co_emcy_raise(n, code, CO_ERR_COMM, NULL);
      co402_abort_connection(n, code);
    }
  }
  snprintf(c->d->message, sizeof c->d->message, "the CNC master is lost (%s) at step %lld: "
           "quick stop, wheel retracted %g mm", why, (long long)c->d->step, GD_CNC_LIFT_M * 1e3);
  c->d->source_exit = 3;
}

/* Waits for the next SYNC, serving LCM meanwhile; 1 a period begins, 0 the run is over,
 * or a negative code (the message says why). */
static int next_period(cnc* c, int64_t first) {
  dynd* d = c->d;
  if (c->started) { /* the period is done: the axes are there, the drive clock moves on */
    set_actuals(c);
    c->drive_us += (uint64_t)llrint(c->period_s * 1e6);
    co_drives_set_drive_time(&c->D, c->drive_us);
    uint64_t now = co_drives_comm_us(&c->D);
    for (int i = 0; i < CO_DRIVES_N; i++) co_node_tick(&c->D.node[i], now); /* following error, ramps */
  }
  double idle0 = gd_mono_s();
  for (;;) {
    if (c->lost) {             /* on their own until the stop and the lift are done */
      if (!any_ramping_or_lifting(c)) return 0;
      c->free_periods++;
      begin_period(c, first);
      return 1;
    }
    int r = co_drives_wait(&c->D, 2000);
    if (r < 0) {
      snprintf(d->message, sizeof d->message, "the CAN bus %s failed", d->opt.cnc);
      master_lost(c, CO_EC_COMM, "the bus failed");
      continue;
    }
    if (r == 1) {
      if (!c->started) c->started = 1;
      if (any_enabled(&c->D)) c->was_enabled = 1;
      if (any_retract(&c->D)) { master_lost(c, CO_EC_HEARTBEAT, "a drive's watchdog"); }
      begin_period(c, first);
      return 1;
    }
    if (any_retract(&c->D) && any_enabled(&c->D)) {
      master_lost(c, CO_EC_HEARTBEAT, "heartbeat or SYNC watchdog");
      continue;
    }
    dyn_status_if_due(d);
    if (gd_transport_drain(&d->t) < 0) return 0;      /* a signal: finish says so */
    double idle = gd_mono_s() - idle0;
    if (!c->started) {
      if (idle > d->opt.cnc_wait_s) {
        snprintf(d->message, sizeof d->message, "no SYNC from a CNC on %s within %g s",
                 d->opt.cnc, d->opt.cnc_wait_s);
        return GRIND_EIO;
      }
    } else if (idle > 1e-3 * d->opt.cnc_timeout_ms) {
      if (!any_enabled(&c->D) && c->was_enabled) return 0;   /* the programme's end */
      if (any_enabled(&c->D)) master_lost(c, CO_EC_COMM, "no SYNC");
    }
  }
}

static int cnc_next(void* self, int64_t step, grind_setpoint* sp) {
  cnc* c = self;
  if (step < c->first) {
    snprintf(c->d->message, sizeof c->d->message, "the CNC source cannot go back to step "
             "%lld (a restarted process daemon cannot roll back a run under a CNC)",
             (long long)step);
    return GRIND_EINVAL;
  }
  if (step >= c->first + c->nsub || !c->started) {
    int r = next_period(c, step);
    if (r <= 0) return r;
  }
  /* contact with a stopped wheel: the spindle drive faults, everything stops */
  const dynd* d = c->d;
  if (!c->lost && d->step > 0 && d->force.raw[GRIND_OUT_CELLS] > 0 &&
      c->to.omega_rad_per_s < CONTACT_OMEGA &&
      c->D.node[CO_AXIS_SPINDLE].drive.state != CO402_FAULT) {
    co402_fault(&c->D.node[CO_AXIS_SPINDLE], EC_NO_SPINDLE, CO_ERR_MANUF);
    master_lost(c, EC_NO_SPINDLE, "the wheel touched the work with the spindle stopped");
  }
  double j = (double)(step - c->first + 1), f = j / (double)c->nsub, n = (double)c->nsub;
  grind_pose p;
  p.x_m = c->from.x_m + (c->to.x_m - c->from.x_m) * f;
  p.y_m = c->from.y_m + (c->to.y_m - c->from.y_m) * f;
  p.z_m = c->from.z_m + (c->to.z_m - c->from.z_m) * f;
  p.omega_rad_per_s = clamp_omega(c->from.omega_rad_per_s +
                                  (c->to.omega_rad_per_s - c->from.omega_rad_per_s) * f);
  *sp = (grind_setpoint){0};
  sp->cmd = p;
  sp->t_s = (double)step * d->model.cfg.dt_s;
  sp->segment_start = 0;
  sp->segment_end = -1;
  sp->datum_z_m = 0;
  sp->ref_step = step;
  sp->ref_y_m = p.y_m;
  sp->ref_z_m = p.z_m;
  sp->dref_y_m = (c->to.y_m - c->from.y_m) / n;
  sp->dref_z_m = (c->to.z_m - c->from.z_m) / n;
  return 1;
}

int cnc_open(cnc* c, dynd* d, char* err, size_t errsz) {
  memset(c, 0, sizeof *c);
  c->d = d;
  char url[300];
  const char* u = d->opt.cnc;
  if (!strncmp(u, "can:", 4)) /* the userspace bus's default port (docs/can.md) */
    snprintf(url, sizeof url, "socketcand:127.0.0.1:29536/%s", u + 4);
  else
    snprintf(url, sizeof url, "%s", u);
  const double* h = d->opt.cnc_home_m;
  int32_t home[CO_DRIVES_N] = {(int32_t)lrint(h[0] / INC_M), (int32_t)lrint(h[1] / INC_M),
                               (int32_t)lrint(h[2] / INC_M), 0};
  if (co_drives_open(&c->D, url, NULL, home, d->model.cfg.dt_s, err, errsz) < 0) return GRIND_EIO;
  demand_pose(&c->D, &c->to);
  c->to.omega_rad_per_s = 0;
  c->from = c->to;
  if (d->opt.cnc_log) {
    if (!(c->log = fopen(d->opt.cnc_log, "w"))) {
      snprintf(err, errsz, "--cnc-log %s: cannot write it", d->opt.cnc_log);
      co_drives_close(&c->D);
      return GRIND_EIO;
    }
    fprintf(c->log, "# grind-dynamicsd --cnc: the drives' demand at the end of each interpolation "
                    "period (docs/canopen.md); period -1 is the power-up pose\n"
                    "period,first_step,steps,x_m,y_m,z_m,omega_rad_per_s,master_lost\n"
                    "-1,0,0,%.17g,%.17g,%.17g,%.17g,0\n", c->to.x_m, c->to.y_m, c->to.z_m,
            c->to.omega_rad_per_s);
  }
  return 0;
}

grind_source cnc_as_source(cnc* c) {
  return (grind_source){"cnc", c, cnc_next, 0, NULL, NULL};
}

int cnc_close(cnc* c) {
  co_drives_close(&c->D);
  int bad = c->log && (ferror(c->log) | (fclose(c->log) != 0));
  c->log = NULL;
  return bad ? GRIND_EIO : 0;
}

int cnc_json(const cnc* c, char* out, size_t cap) {
  const co_drives* D = &c->D;
  uint64_t emcy = 0, rx_unknown = 0, bad_dlc = 0, aborts = 0, rpdo_bad = 0, overrun = 0;
  char states[120] = "";
  size_t sl = 0;
  for (int i = 0; i < CO_DRIVES_N; i++) {
    const co_counters* k = &D->node[i].k;
    emcy += k->emcy; rx_unknown += k->rx_unknown; bad_dlc += k->rx_bad_dlc;
    aborts += k->sdo_aborts; rpdo_bad += k->rpdo_bad; overrun += k->rpdo_overrun;
    int w = snprintf(states + sl, sizeof states - sl, "%s%d", i ? ", " : "", (int)D->node[i].drive.state);
    if (w > 0 && (size_t)w < sizeof states - sl) sl += (size_t)w;
  }
  gd_can_counters b = co_drives_bus_counters(D);
  return snprintf(out, cap,
                  "  \"cnc\": {\"bus\": \"%s\", \"syncs\": %llu, \"syncs_queued\": %llu, "
                  "\"periods\": %lld, \"free_periods\": %lld, \"steps_per_period\": %lld, "
                  "\"master_lost\": %s, \"lift_mm\": %.6g, \"frames_rx\": %llu, "
                  "\"frames_tx\": %llu, \"tx_failed\": %llu, \"unknown\": %llu, "
                  "\"refused_ext\": %llu, \"bus_dropped\": %llu, \"rx_unknown\": %llu, "
                  "\"rx_bad_dlc\": %llu, \"sdo_aborts\": %llu, \"rpdo_bad\": %llu, "
                  "\"rpdo_overrun\": %llu, \"emcy\": %llu, \"drive_states\": [%s]}",
                  c->d->opt.cnc, (unsigned long long)D->k.syncs,
                  (unsigned long long)D->k.syncs_queued, (long long)c->periods,
                  (long long)c->free_periods, (long long)c->nsub, c->lost ? "true" : "false",
                  c->lift_m * 1e3, (unsigned long long)D->k.frames_rx,
                  (unsigned long long)D->k.frames_tx, (unsigned long long)D->k.tx_failed,
                  (unsigned long long)D->k.unknown, (unsigned long long)D->k.refused_ext,
                  (unsigned long long)b.dropped, (unsigned long long)rx_unknown,
                  (unsigned long long)bad_dlc, (unsigned long long)aborts,
                  (unsigned long long)rpdo_bad, (unsigned long long)overrun,
                  (unsigned long long)emcy, states);
}
