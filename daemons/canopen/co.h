/*
 * co.h -- a CANopen drive node (CiA 301 + CiA 402), pure C on CAN frames: nothing here
 * knows the bus.  The caller hands received frames to co_node_rx, calls co_node_tick
 * every millisecond or so, and gets frames to send through the send callback.  Time is
 * the caller's, in microseconds (monotonic), so tests are exact.  docs/canopen.md.
 *
 *   od.c         the object dictionary (od_table.h): lookup, typed access, checked writes
 *   nmt.c        NMT states and commands, boot-up message
 *   sdo.c        SDO server: expedited and segmented upload/download, aborts (CiA 301)
 *   pdo.c        RPDO/TPDO: communication and mapping parameters, SYNC, transmission types
 *   emcy.c       EMCY producer, error register 0x1001, pre-defined error field 0x1003
 *   heartbeat.c  heartbeat producer (0x1017) and consumer (0x1016), SYNC watchdog
 *   cia402.c     the CiA 402 power state machine, CSP/CSV, following error, quick stop
 *   node.c       one node: the frame dispatcher, the tick, the write hooks
 *
 * One node is one axis (X, Y, Z in cyclic synchronous position, the spindle in cyclic
 * synchronous velocity), with its own node id.
 */
#ifndef CO_H
#define CO_H

#include <stddef.h>
#include <stdint.h>

#include "od_table.h"

/* One CAN frame (11-bit identifiers only; no RTR). */
typedef struct co_frame {
  uint32_t id;
  uint8_t dlc;
  uint8_t data[8];
} co_frame;
typedef void (*co_send_fn)(void* ctx, const co_frame* f);

/* ---- od.c ---------------------------------------------------------------------------- */
enum { CO_T_I8 = 0x02, CO_T_I16 = 0x03, CO_T_I32 = 0x04, CO_T_U8 = 0x05, CO_T_U16 = 0x06,
       CO_T_U32 = 0x07, CO_T_VSTR = 0x09 };
enum { CO_A_RO, CO_A_WO, CO_A_RW, CO_A_CONST };
enum { CO_OT_VAR = 7, CO_OT_ARR = 8, CO_OT_REC = 9 };
#define CO_STR_MAX 24

typedef struct co_od_entry {
  uint16_t index;
  uint8_t sub, type, access, pdo, nodeid, has_limits;
  int64_t def, low, high;       /* a VSTR's high: its maximum length */
  const char* sdef;
  const char* name;
} co_od_entry;
typedef struct co_od_object {  /* the header of an ARRAY/RECORD */
  uint16_t index;
  uint8_t type;
  const char* name;
} co_od_object;

#define CO_ROW_(sym, ...) CO_##sym,
#define CO_HDR_(...)
enum { CO_OD_TABLE(CO_ROW_, CO_HDR_) CO_OD_N };
#undef CO_ROW_
#undef CO_HDR_

extern const co_od_entry co_od[CO_OD_N];
extern const co_od_object co_od_objects[];
extern const int co_od_nobjects;

typedef struct co_slot {
  uint32_t u;                   /* a number's bits (sign-extended for I8/I16/I32) */
  uint8_t len;                  /* a VSTR's length */
  char s[CO_STR_MAX];
} co_slot;

/* CiA 301 SDO abort codes. */
#define CO_ABORT_TOGGLE 0x05030000u
#define CO_ABORT_TIMEOUT 0x05040000u
#define CO_ABORT_CMD 0x05040001u
#define CO_ABORT_UNSUPPORTED 0x06010000u
#define CO_ABORT_WRITEONLY 0x06010001u
#define CO_ABORT_READONLY 0x06010002u
#define CO_ABORT_NO_OBJECT 0x06020000u
#define CO_ABORT_NO_MAP 0x06040041u
#define CO_ABORT_MAP_LEN 0x06040042u
#define CO_ABORT_LEN 0x06070010u
#define CO_ABORT_LEN_HIGH 0x06070012u
#define CO_ABORT_LEN_LOW 0x06070013u
#define CO_ABORT_NO_SUB 0x06090011u
#define CO_ABORT_VALUE 0x06090030u
#define CO_ABORT_VALUE_HIGH 0x06090031u
#define CO_ABORT_VALUE_LOW 0x06090032u
#define CO_ABORT_GENERAL 0x08000000u
#define CO_ABORT_STATE 0x08000022u

struct co_node;
int co_od_find(uint16_t index, uint8_t sub);          /* the row, -1 none */
int co_od_has_index(uint16_t index);
int co_od_size(int row, const co_slot* s);             /* bytes: a VSTR's current length */
void co_od_defaults(struct co_node* n, uint16_t lo, uint16_t hi); /* rows in [lo, hi] */
/* Reads row into out (up to `cap` bytes, little-endian); returns its size or -1. */
int co_od_read(const struct co_node* n, int row, uint8_t* out, int cap);
/* A checked write of len bytes (access when from_sdo, size, range, the row's hook);
 * 0 or the abort code. */
uint32_t co_od_write(struct co_node* n, int row, const uint8_t* data, int len, int from_sdo);
/* Unchecked typed access for the modules. */
static inline uint32_t co_u(const struct co_node* n, int row);
static inline int32_t co_i(const struct co_node* n, int row);
void co_set(struct co_node* n, int row, uint32_t v);

/* ---- nmt.c --------------------------------------------------------------------------- */
typedef enum { CO_NMT_INIT = 0x00, CO_NMT_STOPPED = 0x04, CO_NMT_OPERATIONAL = 0x05,
               CO_NMT_PREOP = 0x7F } co_nmt_state;
void co_nmt_boot(struct co_node* n, int reset_app);   /* (re)initialise, boot-up, pre-op */
int co_nmt_rx(struct co_node* n, const co_frame* f);  /* 1 used, 0 refused */

/* ---- sdo.c --------------------------------------------------------------------------- */
#define CO_SDO_TIMEOUT_US 1000000u
typedef struct co_sdo {
  int active;                   /* 0 idle, 1 segmented download, 2 segmented upload */
  int row;
  uint16_t index;
  uint8_t sub, toggle;
  uint8_t buf[CO_STR_MAX + 8];
  uint32_t size, pos;
  uint64_t t_last_us;
} co_sdo;
int co_sdo_rx(struct co_node* n, const co_frame* f);
void co_sdo_tick(struct co_node* n);

/* ---- pdo.c --------------------------------------------------------------------------- */
typedef struct co_pdo_rt {
  uint8_t pending, len;         /* RPDO: data waiting for SYNC */
  uint8_t buf[8];
  uint8_t last[8], last_len;    /* TPDO: what was last sent (events) */
  uint32_t syncs;               /* TPDO: SYNCs since the last transmission */
  uint64_t t_last_us;
  int sent;
} co_pdo_rt;
int co_pdo_rx(struct co_node* n, const co_frame* f); /* 1 used, 0 refused, -1 not an RPDO */

void co_pdo_apply_sync_rpdos(struct co_node* n);
void co_pdo_send_sync_tpdos(struct co_node* n);
void co_pdo_tick(struct co_node* n);                 /* event-driven TPDOs */
uint32_t co_pdo_check_write(struct co_node* n, int row, uint32_t v);

/* ---- emcy.c -------------------------------------------------------------------------- */
/* error register bits (0x1001) */
#define CO_ERR_GENERIC 0x01
#define CO_ERR_COMM 0x10
#define CO_ERR_PROFILE 0x20
#define CO_ERR_MANUF 0x80
/* error codes used */
#define CO_EC_NONE 0x0000
#define CO_EC_COMM 0x8100            /* communication, generic: SYNC lost (msef[0] = 1) */
#define CO_EC_HEARTBEAT 0x8130       /* life guard or heartbeat error */
#define CO_EC_PDO_LEN 0x8210         /* PDO not processed due to length error */
#define CO_EC_PDO_LEN_HIGH 0x8220    /* PDO length exceeded */
#define CO_EC_SYNC_LEN 0x8240        /* unexpected SYNC data length */
#define CO_EC_FOLLOWING 0x8611       /* CiA 402: following error */
void co_emcy_raise(struct co_node* n, uint16_t code, uint8_t reg_bits, const uint8_t msef[5]);
void co_emcy_clear(struct co_node* n); /* all errors gone: register 0, EMCY 0x0000 */

/* ---- heartbeat.c --------------------------------------------------------------------- */
typedef struct co_hb {
  uint64_t next_tx_us;
  int cons_seen;                /* the consumed heartbeat has arrived once */
  int cons_lost;
  uint64_t cons_last_us;
  uint8_t cons_state;
  int sync_seen, sync_lost;
  uint64_t sync_last_us;
} co_hb;
void co_hb_restart(struct co_node* n);              /* producer (after 0x1017 write/boot) */
int co_hb_rx(struct co_node* n, const co_frame* f); /* a heartbeat; 1 consumed */
void co_hb_sync_seen(struct co_node* n);
void co_hb_tick(struct co_node* n);

/* ---- cia402.c ------------------------------------------------------------------------ */
typedef enum { CO402_NOT_READY, CO402_SWITCH_ON_DISABLED, CO402_READY, CO402_SWITCHED_ON,
               CO402_OP_ENABLED, CO402_QUICK_STOP, CO402_FAULT_REACTION, CO402_FAULT
} co402_state;
#define CO402_MODE_CSP 8
#define CO402_MODE_CSV 9
typedef struct co402 {
  co402_state state;
  uint16_t last_cw;
  int32_t demand_pos, demand_vel; /* what the axis is told to follow (inc, inc/s) */
  /* a stop ramp (quick stop or fault reaction) */
  int ramping;
  uint64_t ramp_t0_us;
  double ramp_p0, ramp_v0;
  uint64_t fe_since_us;         /* following error beyond the window since; 0 within */
  int fe_active;
  int limit_active;
  int target_reached;
} co402;
void co402_init(struct co_node* n);
void co402_controlword(struct co_node* n, uint16_t cw);
void co402_mode_changed(struct co_node* n);
void co402_sync(struct co_node* n);           /* setpoints applied at SYNC */
void co402_tick(struct co_node* n);           /* ramps, following error time-out */
void co402_fault(struct co_node* n, uint16_t code, uint8_t reg_bits);
/* The communication is gone (0x6007's reaction): heartbeat, SYNC, NMT stop. */
void co402_abort_connection(struct co_node* n, uint16_t code);
uint16_t co402_statusword(const struct co_node* n);
/* The axis's actual position and velocity, from the servo model (the daemon). */
void co402_set_actual(struct co_node* n, int32_t pos_inc, int32_t vel_inc_s);
/* The power stage is on (Operation enabled, or a stop ramp under way). */
int co402_drive_enabled(const struct co_node* n);

/* ---- node.c -------------------------------------------------------------------------- */
typedef enum { CO_AXIS_X, CO_AXIS_Y, CO_AXIS_Z, CO_AXIS_SPINDLE } co_axis;
typedef struct co_counters {
  uint32_t rx, rx_unknown, rx_bad_dlc, rx_bad_sdo, rx_wrong_state, sdo_aborts, nmt, sync,
      rpdo, rpdo_bad, rpdo_overrun, tx, emcy, hb_rx,
      hb_other;                 /* heartbeats and boot-ups of nodes not watched: not unknown */
} co_counters;

typedef struct co_node {
  uint8_t id;
  co_axis axis;
  co_send_fn send;
  void* send_ctx;
  uint64_t now_us;
  co_nmt_state nmt;
  co_slot od[CO_OD_N];
  co_sdo sdo;
  co_pdo_rt rpdo[4], tpdo[4];
  co_hb hb;
  co402 drive;
  uint64_t emcy_last_us;
  int emcy_sent;
  int retract;                  /* the wheel must retract (communication lost); latched */
  int ideal_plant;              /* actual := demand (tests and the bridge without a servo) */
  /* Two clocks: now_us is the communication's (heartbeats, SYNC watchdog, SDO and event
   * timers: the bus's time), drive_us the servo's (stop ramps, following-error time-out:
   * the simulated time of the axis).  Until co_node_set_drive_time is called the drive
   * runs on now_us. */
  int drive_clock;
  uint64_t drive_us;
  /* > 0: the interpolation period (0x60C2) must be a whole multiple of it (the
   * simulator's step); other values are refused with 0x06090030. */
  double period_quantum_s;
  int32_t act_pos, act_vel;
  co_counters k;
} co_node;

/* Initialises node `id` (1..127) for an axis and boots it (boot-up message, pre-op).
 * Returns 0, or -1 for a bad id. */
int co_node_init(co_node* n, uint8_t id, co_axis axis, co_send_fn send, void* ctx,
                 uint64_t now_us);
/* A received frame; 1 used, 0 refused or not for this node (counted). Never crashes. */
int co_node_rx(co_node* n, const co_frame* f, uint64_t now_us);
void co_node_tick(co_node* n, uint64_t now_us);
/* The drive's own (servo) time from now on, in microseconds (see drive_us). */
void co_node_set_drive_time(co_node* n, uint64_t drive_us);
/* The interpolation period 0x60C2 in seconds (value * 10^index). */
double co402_period_s(const co_node* n);
/* internal: send a frame (counted) */
void co_node_send(co_node* n, uint32_t id, uint8_t dlc, const uint8_t* data);
/* internal: the hooks od.c calls before and after a write */
uint32_t co_node_check_write(co_node* n, int row, uint32_t v, int from_sdo);
void co_node_app_defaults(co_node* n);  /* the axis role's application values */
void co_node_after_write(co_node* n, int row);

static inline uint32_t co_u(const struct co_node* n, int row) { return n->od[row].u; }
static inline int32_t co_i(const struct co_node* n, int row) { return (int32_t)n->od[row].u; }

#endif /* CO_H */
