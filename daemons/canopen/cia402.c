/*
 * cia402.c -- the CiA 402 power drive system state machine and the cyclic synchronous
 * modes (docs/canopen.md, "State machine").
 *
 * Controlword 0x6040 commands (bits 7 fault reset, 3 enable operation, 2 quick stop
 * (low active), 1 enable voltage, 0 switch on):
 *   shutdown 0bx110 -> 2, 6, 8      switch on 0b0111 -> 3 (and 5: disable operation)
 *   enable operation 0b1111 -> 4, 16 (and 3+4 from Ready to switch on)
 *   disable voltage 0bxx0x -> 7, 9, 10, 12      quick stop 0bx01x -> 7, 10, 11
 *   fault reset: a 0 -> 1 edge of bit 7 -> 15
 * Statusword 0x6041 (masked values per CiA 402): Not ready 0x00/0x4F, Switch on disabled
 * 0x40/0x4F, Ready 0x21/0x6F, Switched on 0x23/0x6F, Operation enabled 0x27/0x6F,
 * Quick stop active 0x07/0x6F, Fault reaction active 0x0F/0x4F, Fault 0x08/0x4F; plus
 * bit 4 voltage enabled (Ready .. Fault reaction), bit 7 warning (communication lost),
 * bit 9 remote (always), bit 10 target reached (a stop ramp is done), bit 11 internal
 * limit (a target clamped to 0x607D), bit 12 drive follows the command value (Operation
 * enabled in CSP/CSV), bit 13 following error (CSP).
 *
 * Setpoints take effect at SYNC (co402_sync, after the synchronous RPDOs were applied):
 * CSP demand position := 0x607A clamped to 0x607D; CSV demand velocity := 0x60FF, the
 * demand position integrated over the interpolation period 0x60C2.  Quick stop and the
 * fault reaction ramp the demand velocity down at 0x6085.
 */
#include <math.h>
#include <stdlib.h>

#include "co.h"

double co402_period_s(const co_node* n) {
  double v = co_u(n, CO_IP_VALUE);
  return v * pow(10.0, co_i(n, CO_IP_INDEX));
}

/* The servo's time: ramps and the following-error time-out run on it (co.h). */
static uint64_t drive_now(const co_node* n) { return n->drive_clock ? n->drive_us : n->now_us; }

static void update(co_node* n) {
  co402* d = &n->drive;
  if (n->ideal_plant) {
    n->act_pos = d->demand_pos;
    n->act_vel = d->demand_vel;
  }
  co_set(n, CO_POS_ACTUAL, (uint32_t)n->act_pos);
  co_set(n, CO_VEL_ACTUAL, (uint32_t)n->act_vel);
  co_set(n, CO_FE_ACTUAL, (uint32_t)(int32_t)((int64_t)d->demand_pos - n->act_pos));
  co_set(n, CO_STATUSWORD, co402_statusword(n));
}

uint16_t co402_statusword(const co_node* n) {
  const co402* d = &n->drive;
  static const uint16_t base[] = {
      [CO402_NOT_READY] = 0x0000,      [CO402_SWITCH_ON_DISABLED] = 0x0040,
      [CO402_READY] = 0x0031,          [CO402_SWITCHED_ON] = 0x0033,
      [CO402_OP_ENABLED] = 0x0037,     [CO402_QUICK_STOP] = 0x0017,
      [CO402_FAULT_REACTION] = 0x001F, [CO402_FAULT] = 0x0008,
  };
  uint16_t sw = (uint16_t)(base[d->state] | 0x0200);
  if (n->retract) sw |= 0x0080;
  if (d->target_reached) sw |= 0x0400;
  if (d->limit_active) sw |= 0x0800;
  int mode = co_i(n, CO_MODES_DISPLAY);
  if (d->state == CO402_OP_ENABLED && (mode == CO402_MODE_CSP || mode == CO402_MODE_CSV))
    sw |= 0x1000;
  if (d->fe_active && mode == CO402_MODE_CSP) sw |= 0x2000;
  return sw;
}

int co402_drive_enabled(const co_node* n) {
  co402_state s = n->drive.state;
  return s == CO402_OP_ENABLED || s == CO402_QUICK_STOP ||
         (s == CO402_FAULT_REACTION && n->drive.ramping);
}

void co402_init(co_node* n) {
  co402* d = &n->drive;
  *d = (co402){0};
  d->state = CO402_NOT_READY;             /* transition 0 */
  co_set(n, CO_MODES_DISPLAY, co_u(n, CO_MODES));
  d->state = CO402_SWITCH_ON_DISABLED;    /* transition 1: nothing to initialise */
  update(n);
}

static void start_ramp(co_node* n) {
  co402* d = &n->drive;
  d->ramping = 1;
  d->target_reached = 0;
  d->ramp_t0_us = drive_now(n);
  d->ramp_p0 = d->demand_pos;
  d->ramp_v0 = d->demand_vel;
}

/* The drive takes over where the axis is: no jump to a stale target. */
static void hold_here(co_node* n) {
  co402* d = &n->drive;
  d->demand_pos = n->act_pos;
  d->demand_vel = 0;
  d->fe_since_us = 0;
  co_set(n, CO_TARGET_POS, (uint32_t)n->act_pos);
  if (co_i(n, CO_MODES_DISPLAY) == CO402_MODE_CSV) co_set(n, CO_TARGET_VEL, 0);
}

static void disable(co_node* n) {       /* to Switch on disabled: power stage off */
  n->drive.state = CO402_SWITCH_ON_DISABLED;
  n->drive.ramping = 0;
  n->drive.demand_vel = 0;
}

static void quick_stop(co_node* n) {     /* transition 11 */
  co402* d = &n->drive;
  int opt = co_i(n, CO_QUICKSTOP_OPT);
  if (opt == 0) { disable(n); return; }
  d->state = CO402_QUICK_STOP;
  start_ramp(n);
}

static void enter_fault(co_node* n, uint16_t code) {
  co402* d = &n->drive;
  if (d->state == CO402_FAULT || d->state == CO402_FAULT_REACTION) return;
  co_set(n, CO_ERROR_CODE, code);
  int ramp = co402_drive_enabled(n) && co_i(n, CO_FAULT_REACT_OPT) != 0;
  d->state = CO402_FAULT_REACTION;        /* transition 13 */
  if (ramp) {
    start_ramp(n);
  } else {
    d->ramping = 0;
    d->demand_vel = 0;
    d->state = CO402_FAULT;               /* transition 14: nothing to stop */
  }
}

void co402_fault(co_node* n, uint16_t code, uint8_t reg_bits) {
  co402_state s = n->drive.state;
  if (s == CO402_FAULT || s == CO402_FAULT_REACTION) return;
  co_emcy_raise(n, code, reg_bits, NULL);
  enter_fault(n, code);
  update(n);
}

void co402_controlword(co_node* n, uint16_t cw) {
  co402* d = &n->drive;
  int edge = (cw & 0x80) && !(d->last_cw & 0x80);
  d->last_cw = cw;
  if (edge) {
    if (d->state == CO402_FAULT) {        /* transition 15 */
      d->state = CO402_SWITCH_ON_DISABLED;
      d->fe_active = 0;
      d->fe_since_us = 0;
      co_set(n, CO_ERROR_CODE, 0);
      n->retract = 0;
      co_emcy_clear(n);
    }
    update(n);
    return;
  }
  int disable_voltage = !(cw & 0x02);
  int qs = (cw & 0x06) == 0x02;
  int shutdown = (cw & 0x07) == 0x06;
  int switch_on = (cw & 0x0F) == 0x07;
  int enable = (cw & 0x0F) == 0x0F;
  switch (d->state) {
    case CO402_SWITCH_ON_DISABLED:
      if (shutdown) {                     /* 2 */
        d->state = CO402_READY;
        n->retract = 0;                   /* the master has taken over again */
      }
      break;
    case CO402_READY:
      if (switch_on) d->state = CO402_SWITCHED_ON;              /* 3 */
      else if (enable) { d->state = CO402_OP_ENABLED; hold_here(n); } /* 3 + 4 */
      else if (disable_voltage || qs) disable(n);              /* 7 */
      break;
    case CO402_SWITCHED_ON:
      if (enable) { d->state = CO402_OP_ENABLED; hold_here(n); }  /* 4 */
      else if (shutdown) d->state = CO402_READY;                  /* 6 */
      else if (disable_voltage || qs) disable(n);                 /* 10 */
      break;
    case CO402_OP_ENABLED:
      if (switch_on) { d->state = CO402_SWITCHED_ON; d->demand_vel = 0; } /* 5 */
      else if (shutdown) { d->state = CO402_READY; d->demand_vel = 0; }   /* 8 */
      else if (disable_voltage) disable(n);                               /* 9 */
      else if (qs) quick_stop(n);                                         /* 11 */
      break;
    case CO402_QUICK_STOP:
      if (disable_voltage) disable(n);                                    /* 12 */
      else if (enable && co_i(n, CO_QUICKSTOP_OPT) >= 5 && !d->ramping) { /* 16 */
        d->state = CO402_OP_ENABLED;
        d->target_reached = 0;
        hold_here(n);
      }
      break;
    default: break;                       /* Not ready, Fault reaction, Fault: no command */
  }
  update(n);
}

void co402_mode_changed(co_node* n) {
  co_set(n, CO_MODES_DISPLAY, co_u(n, CO_MODES));
  if (n->drive.state == CO402_OP_ENABLED) hold_here(n);
  update(n);
}

static void check_following(co_node* n) {
  co402* d = &n->drive;
  if (d->state != CO402_OP_ENABLED || co_i(n, CO_MODES_DISPLAY) != CO402_MODE_CSP) {
    d->fe_since_us = 0;
    return;
  }
  uint32_t win = co_u(n, CO_FE_WINDOW);
  int64_t fe = (int64_t)d->demand_pos - n->act_pos;
  if (win == 0xFFFFFFFFu || llabs(fe) <= (int64_t)win) { d->fe_since_us = 0; return; }
  uint64_t t1 = drive_now(n) + 1;  /* fe_since_us is the time + 1: 0 means within */
  if (!d->fe_since_us) { d->fe_since_us = t1; return; }
  if (t1 - d->fe_since_us > (uint64_t)co_u(n, CO_FE_TIMEOUT) * 1000u) {
    d->fe_active = 1;
    uint8_t msef[5] = {0};
    co_emcy_raise(n, CO_EC_FOLLOWING, CO_ERR_PROFILE, msef);
    enter_fault(n, CO_EC_FOLLOWING);
  }
}

void co402_sync(co_node* n) {
  co402* d = &n->drive;
  if (d->state == CO402_OP_ENABLED) {
    int mode = co_i(n, CO_MODES_DISPLAY);
    double T = co402_period_s(n);
    if (mode == CO402_MODE_CSP) {
      int32_t t = co_i(n, CO_TARGET_POS), lo = co_i(n, CO_SWLIM_MIN), hi = co_i(n, CO_SWLIM_MAX);
      d->limit_active = 0;
      if (lo < hi) {
        if (t < lo) { t = lo; d->limit_active = 1; }
        if (t > hi) { t = hi; d->limit_active = 1; }
      }
      if (T > 0) d->demand_vel = (int32_t)lrint(((double)t - d->demand_pos) / T);
      d->demand_pos = t;
    } else if (mode == CO402_MODE_CSV) {
      d->demand_vel = co_i(n, CO_TARGET_VEL);
      d->demand_pos = (int32_t)(uint32_t)((int64_t)d->demand_pos + llrint(d->demand_vel * T));
    }
  }
  /* No following-error check here: the actual value is the period's start, the demand
   * its end (the drive interpolates between them); co402_tick checks once the axis has
   * moved (after co402_set_actual). */
  update(n);
}

void co402_tick(co_node* n) {
  co402* d = &n->drive;
  if (d->ramping) {
    double a = co_u(n, CO_QS_DECEL), v0 = d->ramp_v0;
    double t = (double)(drive_now(n) - d->ramp_t0_us) * 1e-6, ts = fabs(v0) / a;
    double sg = v0 > 0 ? 1.0 : -1.0;
    if (t >= ts) {
      d->demand_pos = (int32_t)lrint(d->ramp_p0 + v0 * ts / 2);
      d->demand_vel = 0;
      d->ramping = 0;
      d->target_reached = 1;
      if (d->state == CO402_QUICK_STOP && co_i(n, CO_QUICKSTOP_OPT) < 5) disable(n); /* 12 */
      else if (d->state == CO402_FAULT_REACTION) d->state = CO402_FAULT;           /* 14 */
    } else {
      d->demand_pos = (int32_t)lrint(d->ramp_p0 + v0 * t - sg * a * t * t / 2);
      d->demand_vel = (int32_t)lrint(v0 - sg * a * t);
    }
  }
  update(n);
  check_following(n);
  update(n);
}

void co402_abort_connection(co_node* n, uint16_t code) {
  co402* d = &n->drive;
  n->retract = 1;
  switch (co_i(n, CO_ABORT_CONN_OPT)) {
    case 1: enter_fault(n, code); break;                    /* fault signal */
    case 2:                                                 /* disable voltage */
      if (d->state >= CO402_READY && d->state <= CO402_QUICK_STOP) disable(n);
      break;
    case 3:                                                 /* quick stop */
      if (d->state == CO402_OP_ENABLED) quick_stop(n);
      else if (d->state == CO402_READY || d->state == CO402_SWITCHED_ON) disable(n);
      break;
    default: break;
  }
  update(n);
}

void co402_set_actual(co_node* n, int32_t pos_inc, int32_t vel_inc_s) {
  n->act_pos = pos_inc;
  n->act_vel = vel_inc_s;
  update(n);
}
