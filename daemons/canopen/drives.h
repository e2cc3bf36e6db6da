/*
 * drives.h -- the machine's four CiA 402 drives on one CAN bus: the nodes of co.h joined
 * to a gd_can.h connection.  X traverse, Y table and Z infeed (cyclic synchronous
 * position) and the spindle (cyclic synchronous velocity), each a node with its own id.
 * docs/canopen.md ("The drives on a bus").
 *
 * Frames are handled one at a time, in the order they arrived, and a SYNC ends the
 * handling: the caller runs the interpolation period it starts (the simulation), sets the
 * axes' actual values, and waits again.  So a setpoint sent before its SYNC is used at
 * that SYNC even when the caller is slow and several periods' frames are queued.
 *
 * Two clocks (co.h): the nodes' communication clock is the wall clock less the time
 * the caller spent outside co_drives_wait (simulating), so that a slow simulation is not
 * mistaken for a silent master; the drive clock (ramps, following error) is the caller's
 * simulated time, set with co_drives_set_drive_time.
 */
#ifndef CO_DRIVES_H
#define CO_DRIVES_H

#include "co.h"
#include "gd_can.h"

#define CO_DRIVES_N 4           /* X, Y, Z, spindle: the co_axis order */

typedef struct co_drives_counters {
  uint64_t frames_rx, frames_tx, tx_failed, syncs;
  uint64_t refused_ext;         /* 29-bit frames (CANopen here is 11-bit) */
  uint64_t unknown;             /* frames no node knows (each node's rx_unknown: one of
                                 * the others' frames is not counted there) */
  uint64_t syncs_queued;        /* SYNCs already waiting when the caller came back: in a
                                 * master clocked by the wall, the caller was late */
} co_drives_counters;

typedef struct co_drives {
  gd_can* bus;
  co_node node[CO_DRIVES_N];
  uint64_t wall0_us, busy_us, left_us;  /* busy: outside co_drives_wait since wall0 */
  int inside;
  co_drives_counters k;
} co_drives;

/* The node ids by default: X 1, Y 2, Z 3, spindle 4. */
extern const uint8_t co_drives_default_ids[CO_DRIVES_N];

/* Opens the bus, boots the four nodes (boot-up messages) with their actual values at
 * home (increments; the spindle's home is its velocity, inc/s), the period quantum of
 * co_node.period_quantum_s (0: none).  0, or -1 with a message in err. */
int co_drives_open(co_drives* D, const char* url, const uint8_t ids[CO_DRIVES_N],
                   const int32_t home[CO_DRIVES_N], double quantum_s, char* err, size_t errsz);
/* Handles received frames and ticks the nodes until a SYNC has been handled by every
 * node (1: a period begins; the TPDOs with the actual values set before went out), or
 * timeout_us of waiting passed with no SYNC (0), or the bus failed (-1). */
int co_drives_wait(co_drives* D, int64_t timeout_us);
/* The communication clock (us): wall time spent inside co_drives_wait. */
uint64_t co_drives_comm_us(const co_drives* D);
void co_drives_set_drive_time(co_drives* D, uint64_t drive_us);
/* The bus's counters and the nodes' summed. */
gd_can_counters co_drives_bus_counters(const co_drives* D);
void co_drives_close(co_drives* D);

#endif /* CO_DRIVES_H */
