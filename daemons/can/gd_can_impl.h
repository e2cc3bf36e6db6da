/*
 * gd_can_impl.h -- what the backends of gd_can.h share (not for the daemons).
 */
#ifndef GD_CAN_IMPL_H
#define GD_CAN_IMPL_H

#include "gd_can.h"
#include "gd_can_text.h"

typedef struct gd_can_ops {
  int (*send)(gd_can* c, const gd_can_frame* f);
  int (*recv)(gd_can* c, gd_can_frame* f, int timeout_us);
} gd_can_ops;

struct gd_can {
  const gd_can_ops* ops;
  int fd;
  gd_can_counters k;
  /* socketcand: the stream read so far and its reader */
  gd_ct_reader rd;
  size_t rlen, rpos;
  char rbuf[4096];
};

/* Each opens c->fd and sets c->ops: 0, or -1 with a message in err. */
int gd_can_socketcan_open(gd_can* c, const char* ifname, char* err, size_t errsz);
int gd_can_socketcand_open(gd_can* c, const char* spec, char* err, size_t errsz);

/* Waits for fd to become readable (events POLLIN) or writable (POLLOUT) up to timeout_us
 * (<0: forever): 1 ready, 0 timed out, <0 -errno.  Restarts after EINTR with the time left. */
int gd_can_poll(int fd, short events, int timeout_us);

#endif /* GD_CAN_IMPL_H */
