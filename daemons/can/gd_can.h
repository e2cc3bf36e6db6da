/*
 * gd_can.h -- a CAN bus for the daemons: one small interface, backends chosen by URL.
 *
 *   socketcan:IFNAME              a Linux AF_CAN raw socket on IFNAME (can0, vcan0)
 *   socketcand:HOST:PORT/BUS      a client of the socketcand TCP text protocol: a real
 *                                 socketcand, or grind-canbus, the userspace bus (docs/can.md)
 *
 * Classical CAN data frames only: 11-bit (standard) and 29-bit (extended) identifiers,
 * DLC 0..8.  RTR (remote) frames, error frames and CAN FD are NOT supported: gd_can_frame
 * cannot express one, and a backend that receives one drops it and counts it in `dropped`.
 *
 * A gd_can is used by one thread.  No call allocates after gd_can_open.
 */
#ifndef GD_CAN_H
#define GD_CAN_H

#include <stddef.h>
#include <stdint.h>

#define GD_CAN_SFF_MAX 0x7FFu       /* the largest 11-bit identifier */
#define GD_CAN_EFF_MAX 0x1FFFFFFFu  /* the largest 29-bit identifier */

typedef struct gd_can_frame {
  uint32_t id;      /* <= GD_CAN_SFF_MAX, or <= GD_CAN_EFF_MAX when ext */
  uint8_t ext;      /* 1: a 29-bit identifier */
  uint8_t dlc;      /* 0..8: how many of data[] are the frame's */
  uint8_t data[8];
} gd_can_frame;

typedef struct gd_can_counters {
  uint64_t tx;       /* frames sent */
  uint64_t rx;       /* frames received and handed to the caller */
  uint64_t dropped;  /* received and refused: malformed text, RTR/error/FD frames, unexpected lines */
  uint64_t errors;   /* send/recv failures and frames refused by gd_can_send */
} gd_can_counters;

typedef struct gd_can gd_can;

/* Opens the bus named by url; NULL with a message in err (naming the URL and the cause). */
gd_can* gd_can_open(const char* url, char* err, size_t errsz);
/* Sends one frame: 0, or a negative errno (-EINVAL: id or dlc out of range; -EAGAIN: the
 * socket's buffer is full and the frame was not sent; others: the connection failed). */
int gd_can_send(gd_can* c, const gd_can_frame* f);
/* Waits up to timeout_us (0: poll, <0: forever) for one frame: 1 received into *f, 0 none
 * came in time, <0 a negative errno (-EPIPE: the peer closed the connection). */
int gd_can_recv(gd_can* c, gd_can_frame* f, int timeout_us);
void gd_can_close(gd_can* c);
/* The counters so far. */
gd_can_counters gd_can_counters_get(const gd_can* c);
/* The descriptor to poll for input (readable: gd_can_recv may have a frame; it can also
 * have one buffered when the descriptor is not readable: call it with 0 first). */
int gd_can_fd(const gd_can* c);

#endif /* GD_CAN_H */
