/*
 * gd_can_socketcand.c -- the socketcand backend: a client of the socketcand TCP text
 * protocol in rawmode (socketcand:HOST:PORT/BUS).  The handshake is socketcand's:
 * `< hi >`, then `< open BUS >` and `< rawmode >`, each answered by `< ok >`; then frames
 * go out as `< send ... >` and come in as `< frame ... >` (gd_can_text.h).  Every other
 * element received after the handshake, and every malformed one, is dropped and counted.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "gd_can_impl.h"

#define HANDSHAKE_US 3000000   /* each step of the handshake, and the connect */
#define SEND_FINISH_US 100000  /* finishing a partly written element */

static int64_t now_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (int64_t)ts.tv_sec * 1000000 + ts.tv_nsec / 1000;
}

/* The next element: 1 parsed into *m, 2 malformed (counted by the caller), 0 timed out,
 * <0 -errno (-EPIPE: closed by the peer). */
static int read_elem(gd_can* c, gd_ct_msg* m, int timeout_us) {
  int64_t end = timeout_us < 0 ? 0 : now_us() + timeout_us;
  for (;;) {
    if (c->rpos < c->rlen) {
      size_t n = gd_ct_feed(&c->rd, c->rbuf, c->rlen, &c->rpos);
      if (n) return gd_ct_parse(c->rd.buf, n, m) == 0 ? 1 : 2;
      continue;
    }
    c->rpos = c->rlen = 0;
    int left = -1;
    if (timeout_us >= 0) {
      int64_t l = end - now_us();
      left = l < 0 ? 0 : (int)l;
    }
    int w = gd_can_poll(c->fd, POLLIN, left);
    if (w <= 0) return w;
    ssize_t r = recv(c->fd, c->rbuf, sizeof c->rbuf, MSG_DONTWAIT);
    if (r == 0) return -EPIPE;
    if (r < 0) {
      if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
        if (left == 0) return 0;
        continue;
      }
      return -errno;
    }
    c->rlen = (size_t)r;
  }
}

static int write_all(gd_can* c, const char* s, size_t n, int first_may_fail) {
  size_t done = 0;
  int64_t end = now_us() + SEND_FINISH_US;
  while (done < n) {
    ssize_t r = send(c->fd, s + done, n - done, MSG_DONTWAIT | MSG_NOSIGNAL);
    if (r > 0) {
      done += (size_t)r;
      continue;
    }
    if (r < 0 && errno == EINTR) continue;
    if (r < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      if (done == 0 && first_may_fail) return -EAGAIN; /* nothing written: the stream is intact */
      int64_t left = end - now_us();
      if (left <= 0) return -ETIMEDOUT;
      int w = gd_can_poll(c->fd, POLLOUT, (int)left);
      if (w < 0) return w;
      continue;
    }
    return r < 0 ? -errno : -EIO;
  }
  return 0;
}

static int scd_send(gd_can* c, const gd_can_frame* f) {
  char line[GD_CT_MAX + 1];
  int n = gd_ct_format_send(line, sizeof line, f);
  if (n < 0) return -EINVAL;
  return write_all(c, line, (size_t)n, 1);
}

static int scd_recv(gd_can* c, gd_can_frame* f, int timeout_us) {
  int64_t end = timeout_us < 0 ? 0 : now_us() + timeout_us;
  for (;;) {
    int left = -1;
    if (timeout_us >= 0) {
      int64_t l = end - now_us();
      left = l < 0 ? 0 : (int)l;
    }
    gd_ct_msg m;
    int r = read_elem(c, &m, left);
    if (r <= 0) return r;
    if (r == 1 && m.kind == GD_CT_FRAME) {
      *f = m.frame;
      return 1;
    }
    c->k.dropped++; /* malformed, or not a frame */
  }
}

static const gd_can_ops scd_ops = {scd_send, scd_recv};

static int expect(gd_can* c, gd_ct_kind kind, const char* what, const char* url, char* err,
                  size_t errsz) {
  gd_ct_msg m;
  int r = read_elem(c, &m, HANDSHAKE_US);
  if (r == 1 && m.kind == kind) return 0;
  if (r == 0) snprintf(err, errsz, "socketcand:%s: no %s from the server in %d s", url, what, HANDSHAKE_US / 1000000);
  else if (r < 0) snprintf(err, errsz, "socketcand:%s: waiting for %s: %s", url, what, strerror(-r));
  else snprintf(err, errsz, "socketcand:%s: expected %s, got '%s'", url, what, c->rd.buf);
  return -1;
}

int gd_can_socketcand_open(gd_can* c, const char* spec, char* err, size_t errsz) {
  /* HOST:PORT/BUS */
  const char* slash = strchr(spec, '/');
  const char* colon = NULL;
  for (const char* p = spec; slash && p < slash; p++)
    if (*p == ':') colon = p;
  char host[256], port[16], bus[GD_CT_NAME_MAX + 1];
  size_t hn = colon ? (size_t)(colon - spec) : 0, pn = colon ? (size_t)(slash - colon - 1) : 0;
  size_t bn = slash ? strlen(slash + 1) : 0;
  if (!slash || !colon || hn == 0 || hn >= sizeof host || pn == 0 || pn >= sizeof port ||
      bn == 0 || bn > GD_CT_NAME_MAX) {
    snprintf(err, errsz, "socketcand:%s: expected socketcand:HOST:PORT/BUS (BUS: 1..%d characters)",
             spec, GD_CT_NAME_MAX);
    return -1;
  }
  memcpy(host, spec, hn);
  host[hn] = '\0';
  memcpy(port, colon + 1, pn);
  port[pn] = '\0';
  memcpy(bus, slash + 1, bn);
  bus[bn] = '\0';
  char probe[64];
  snprintf(probe, sizeof probe, "< open %s >", bus);
  gd_ct_msg m;
  if (gd_ct_parse(probe, strlen(probe), &m) != 0) {
    snprintf(err, errsz, "socketcand:%s: a bus name is 1..%d of A-Z a-z 0-9 _ . -", spec, GD_CT_NAME_MAX);
    return -1;
  }

  struct addrinfo hints = {0}, *ai = NULL;
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  int g = getaddrinfo(host, port, &hints, &ai);
  if (g != 0) {
    snprintf(err, errsz, "socketcand:%s: cannot resolve %s:%s: %s", spec, host, port, gai_strerror(g));
    return -1;
  }
  int fd = socket(ai->ai_family, ai->ai_socktype | SOCK_CLOEXEC | SOCK_NONBLOCK, ai->ai_protocol);
  if (fd < 0) {
    snprintf(err, errsz, "socketcand:%s: socket: %s", spec, strerror(errno));
    freeaddrinfo(ai);
    return -1;
  }
  c->fd = fd;
  int one = 1;
  setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  int r = connect(fd, ai->ai_addr, ai->ai_addrlen);
  freeaddrinfo(ai);
  if (r != 0 && errno != EINPROGRESS) {
    snprintf(err, errsz, "socketcand:%s: connect: %s (is the bus running? ./grind canbus %s)", spec,
             strerror(errno), bus);
    return -1;
  }
  if (r != 0) {
    int w = gd_can_poll(fd, POLLOUT, HANDSHAKE_US);
    int e = 0;
    socklen_t el = sizeof e;
    if (w > 0) getsockopt(fd, SOL_SOCKET, SO_ERROR, &e, &el);
    if (w <= 0 || e != 0) {
      snprintf(err, errsz, "socketcand:%s: connect: %s (is the bus running? ./grind canbus %s)",
               spec, w == 0 ? "timed out" : strerror(w < 0 ? -w : e), bus);
      return -1;
    }
  }
  if (expect(c, GD_CT_HI, "'< hi >'", spec, err, errsz) != 0) return -1;
  if (write_all(c, probe, strlen(probe), 0) != 0) {
    snprintf(err, errsz, "socketcand:%s: cannot send the open", spec);
    return -1;
  }
  if (expect(c, GD_CT_OK, "'< ok >' to the open", spec, err, errsz) != 0) return -1;
  if (write_all(c, "< rawmode >", 11, 0) != 0) {
    snprintf(err, errsz, "socketcand:%s: cannot send rawmode", spec);
    return -1;
  }
  if (expect(c, GD_CT_OK, "'< ok >' to rawmode", spec, err, errsz) != 0) return -1;
  c->ops = &scd_ops;
  return 0;
}
