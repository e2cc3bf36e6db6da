/*
 * gd_can_socketcan.c -- the socketcan backend: a Linux AF_CAN raw socket (socketcan:IFNAME).
 * Frames sent on the socket are seen by every other socket on the interface (the kernel's
 * loopback, on by default) but not by this one (CAN_RAW_RECV_OWN_MSGS off: the default), as
 * on the userspace bus.  RTR and error frames received are dropped and counted; CAN FD
 * frames are never delivered (CAN_RAW_FD_FRAMES off).  Elsewhere than Linux, opening fails.
 */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

#include "gd_can_impl.h"

#define USERSPACE_HINT \
  "; this kernel has no SocketCAN: use the userspace bus instead (./grind canbus NAME, then the URL socketcand:127.0.0.1:29536/NAME)"

#ifdef __linux__
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/ioctl.h>
#include <sys/socket.h>

static int sc_send(gd_can* c, const gd_can_frame* f) {
  struct can_frame cf;
  memset(&cf, 0, sizeof cf);
  cf.can_id = f->ext ? (f->id | CAN_EFF_FLAG) : f->id;
  cf.can_dlc = f->dlc;
  memcpy(cf.data, f->data, f->dlc);
  for (;;) {
    ssize_t r = send(c->fd, &cf, sizeof cf, MSG_DONTWAIT);
    if (r == (ssize_t)sizeof cf) return 0;
    if (r < 0 && errno == EINTR) continue;
    if (r < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS)) return -EAGAIN;
    return r < 0 ? -errno : -EIO;
  }
}

static int sc_recv(gd_can* c, gd_can_frame* f, int timeout_us) {
  for (;;) {
    struct can_frame cf;
    ssize_t r = recv(c->fd, &cf, sizeof cf, MSG_DONTWAIT);
    if (r < 0 && errno == EINTR) continue;
    if (r < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      if (timeout_us == 0) return 0;
      int w = gd_can_poll(c->fd, POLLIN, timeout_us);
      if (w <= 0) return w;
      timeout_us = 0; /* readable now: one more try, then no more waiting */
      continue;
    }
    if (r < 0) return -errno;
    if (r != (ssize_t)sizeof cf || (cf.can_id & (CAN_RTR_FLAG | CAN_ERR_FLAG)) || cf.can_dlc > 8) {
      c->k.dropped++;
      continue;
    }
    f->ext = (cf.can_id & CAN_EFF_FLAG) ? 1 : 0;
    f->id = cf.can_id & (f->ext ? CAN_EFF_MASK : CAN_SFF_MASK);
    f->dlc = cf.can_dlc;
    memset(f->data, 0, sizeof f->data);
    memcpy(f->data, cf.data, cf.can_dlc);
    return 1;
  }
}

static const gd_can_ops sc_ops = {sc_send, sc_recv};

int gd_can_socketcan_open(gd_can* c, const char* ifname, char* err, size_t errsz) {
  if (!*ifname || strlen(ifname) >= IFNAMSIZ) {
    snprintf(err, errsz, "socketcan:%s: expected socketcan:IFNAME (1..%d characters)", ifname,
             IFNAMSIZ - 1);
    return -1;
  }
  int fd = socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC | SOCK_NONBLOCK, CAN_RAW);
  if (fd < 0) {
    int e = errno;
    snprintf(err, errsz, "socketcan:%s: socket(AF_CAN, SOCK_RAW, CAN_RAW): %s (errno %d)%s",
             ifname, strerror(e), e, e == EAFNOSUPPORT ? USERSPACE_HINT : "");
    return -1;
  }
  c->fd = fd;
  struct ifreq ifr;
  memset(&ifr, 0, sizeof ifr);
  strncpy(ifr.ifr_name, ifname, IFNAMSIZ - 1);
  if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
    int e = errno;
    snprintf(err, errsz, "socketcan:%s: no such CAN interface: %s (errno %d)", ifname, strerror(e), e);
    return -1;
  }
  struct sockaddr_can addr;
  memset(&addr, 0, sizeof addr);
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifr.ifr_ifindex;
  if (bind(fd, (struct sockaddr*)&addr, sizeof addr) < 0) {
    int e = errno;
    snprintf(err, errsz, "socketcan:%s: bind: %s (errno %d)", ifname, strerror(e), e);
    return -1;
  }
  c->ops = &sc_ops;
  return 0;
}

#else /* not Linux */

int gd_can_socketcan_open(gd_can* c, const char* ifname, char* err, size_t errsz) {
  snprintf(err, errsz, "socketcan:%s: SocketCAN exists only on Linux%s", ifname, USERSPACE_HINT);
  return -1;
}

#endif
