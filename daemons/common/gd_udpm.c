/*
 * gd_udpm.c -- LCM's small-message UDP multicast wire on the daemons' own sockets (see
 * gd_udpm.h for why, and for the URL and the datagram format).
 */
#define _DEFAULT_SOURCE /* SO_RXQ_OVFL, struct ip_mreq */
#include "gd_udpm.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <unistd.h>

#ifndef SO_RXQ_OVFL
#define SO_RXQ_OVFL 40 /* Linux's value */
#endif

/* ---- the URL ----------------------------------------------------------------------- */

/* A whole decimal (or 0x) number in [lo, hi]; 0 or -1. */
static int whole_number(const char* s, long lo, long hi, long* out) {
  if (!*s) return -1;
  char* end;
  errno = 0;
  long v = strtol(s, &end, 0);
  if (errno || *end || v < lo || v > hi) return -1;
  *out = v;
  return 0;
}

int gd_udpm_parse_url(const char* url, gd_udpm_url* u, char* err, size_t errsz) {
  if (!url || !*url) url = getenv("LCM_DEFAULT_URL");
  if (!url || !*url) url = GD_DEFAULT_URL;
  memset(u, 0, sizeof *u);
  char buf[512];
  if (strlen(url) >= sizeof buf) {
    snprintf(err, errsz, "LCM URL too long (%zu characters)", strlen(url));
    return GRIND_EINVAL;
  }
  snprintf(buf, sizeof buf, "%s", url);
  char* sep = strstr(buf, "://");
  if (!sep) {
    snprintf(err, errsz, "LCM URL %s: expected udpm://GROUP:PORT?OPTIONS", url);
    return GRIND_EINVAL;
  }
  *sep = 0;
  if (strcmp(buf, "udpm") != 0) {
    snprintf(err, errsz, "LCM URL %s: the daemons speak LCM's UDP multicast only "
             "(udpm://GROUP:PORT?ttl=0), not %s://", url, buf);
    return GRIND_EINVAL;
  }
  char* net = sep + 3;
  char* opts = strchr(net, '?');
  if (opts) *opts++ = 0;
  char host[64] = "239.255.76.67";
  long port = 7667;
  if (*net) {
    char* colon = strchr(net, ':');
    if (colon) {
      *colon = 0;
      if (whole_number(colon + 1, 1, 65535, &port) < 0) {
        snprintf(err, errsz, "LCM URL %s: port %s: expected 1..65535", url, colon + 1);
        return GRIND_EINVAL;
      }
    }
    if (strlen(net) >= sizeof host) {
      snprintf(err, errsz, "LCM URL %s: the group address is too long", url);
      return GRIND_EINVAL;
    }
    snprintf(host, sizeof host, "%s", net);
  }
  /* dotted quad only (liblcm's inet_aton also takes "239.255.76", i.e. 239.255.0.76) */
  if (inet_pton(AF_INET, host, &u->group) != 1 || !IN_MULTICAST(ntohl(u->group.s_addr))) {
    snprintf(err, errsz, "LCM URL %s: %s is not an IPv4 multicast address (a dotted quad "
             "in 224.0.0.0/4)", url, host);
    return GRIND_EINVAL;
  }
  u->port = (uint16_t)port;
  /* liblcm splits the options at '?' and '&' alike */
  char* save = NULL;
  for (char* kv = opts ? strtok_r(opts, "&?", &save) : NULL; kv;
       kv = strtok_r(NULL, "&?", &save)) {
    char* eq = strchr(kv, '=');
    const char* val = eq ? eq + 1 : "";
    if (eq) *eq = 0;
    long v;
    if (!strcmp(kv, "ttl")) {
      if (whole_number(val, 0, 255, &v) < 0) {
        snprintf(err, errsz, "LCM URL %s: ttl=%s: expected 0..255", url, val);
        return GRIND_EINVAL;
      }
      u->ttl = (int)v;
    } else if (!strcmp(kv, "recv_buf_size")) {
      if (whole_number(val, 0, INT_MAX, &v) < 0) {
        snprintf(err, errsz, "LCM URL %s: recv_buf_size=%s: expected 0..%d bytes", url, val,
                 INT_MAX);
        return GRIND_EINVAL;
      }
      u->recv_buf_size = (int)v;
    } else if (!strcmp(kv, "transmit_only")) {
      /* obsolete in liblcm too (a warning there); nothing to do */
    } else {
      snprintf(err, errsz, "LCM URL %s: unknown option %s (ttl and recv_buf_size are "
               "known)", url, kv);
      return GRIND_EINVAL;
    }
  }
  return 0;
}

/* ---- one datagram ------------------------------------------------------------------ */

static uint32_t be32(const unsigned char* p) {
  return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

int gd_udpm_parse(const unsigned char* buf, size_t n, int cut, const char** channel,
                  const unsigned char** payload, size_t* payload_len) {
  if (cut || n > GD_UDPM_MAX_DATAGRAM) return GD_REFUSED_OVERSIZE;
  if (n < GD_UDPM_HEADER) return GD_REFUSED_TRUNCATED;
  uint32_t magic = be32(buf);
  if (magic == GD_UDPM_MAGIC_LONG) return GD_REFUSED_FRAGMENT;
  if (magic != GD_UDPM_MAGIC_SHORT) return GD_REFUSED_BAD_MAGIC;
  const unsigned char* ch = buf + GD_UDPM_HEADER;
  size_t room = n - GD_UDPM_HEADER;
  if (room > GD_UDPM_MAX_CHANNEL + 1) room = GD_UDPM_MAX_CHANNEL + 1;
  const unsigned char* nul = memchr(ch, 0, room);
  if (!nul) return GD_REFUSED_NO_TERMINATOR;
  if (nul == ch) return GD_REFUSED_BAD_CHANNEL;
  for (const unsigned char* c = ch; c < nul; c++)
    if (*c < 0x20 || *c > 0x7e) return GD_REFUSED_BAD_CHANNEL;
  *channel = (const char*)ch;
  *payload = nul + 1;
  *payload_len = n - (size_t)(nul + 1 - buf);
  return GD_UDPM_OK;
}

/* ---- the sockets ------------------------------------------------------------------- */

int gd_udpm_open(gd_udpm* u, const char* url, gd_counters* k, char* err, size_t errsz) {
  u->rx = u->tx = -1;
  int rc = gd_udpm_parse_url(url, &u->url, err, errsz);
  if (rc < 0) return rc;
  const char* step = "";
  memset(&u->dest, 0, sizeof u->dest);
  u->dest.sin_family = AF_INET;
  u->dest.sin_addr = u->url.group;
  u->dest.sin_port = htons(u->url.port);
  char group[INET_ADDRSTRLEN];
  inet_ntop(AF_INET, &u->url.group, group, sizeof group);

  /* A route to the group (as liblcm checks): without one nothing can be sent. */
  int probe = socket(AF_INET, SOCK_DGRAM, 0);
  if (probe < 0 || connect(probe, (struct sockaddr*)&u->dest, sizeof u->dest) < 0) {
    snprintf(err, errsz, "LCM URL %s: no route to %s (%s): add a multicast route, e.g. "
             "ip route add 239.255.76.0/24 dev lo", url, group, strerror(errno));
    if (probe >= 0) close(probe);
    return GRIND_EIO;
  }
  close(probe);

  unsigned char ttl = (unsigned char)u->url.ttl, loop = 1;
  int one = 1;
#define TRY(call, what)  \
  if ((call) < 0) {      \
    step = what;         \
    goto fail;           \
  }
  TRY(u->tx = socket(AF_INET, SOCK_DGRAM, 0), "socket (send)");
  TRY(setsockopt(u->tx, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl), "IP_MULTICAST_TTL");
  TRY(setsockopt(u->tx, IPPROTO_IP, IP_MULTICAST_LOOP, &loop, sizeof loop), "IP_MULTICAST_LOOP");
  TRY(fcntl(u->tx, F_SETFD, FD_CLOEXEC), "FD_CLOEXEC");

  TRY(u->rx = socket(AF_INET, SOCK_DGRAM, 0), "socket (receive)");
  TRY(fcntl(u->rx, F_SETFD, FD_CLOEXEC), "FD_CLOEXEC");
  TRY(setsockopt(u->rx, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one), "SO_REUSEADDR");
  if (u->url.recv_buf_size > 0)
    TRY(setsockopt(u->rx, SOL_SOCKET, SO_RCVBUF, &u->url.recv_buf_size,
                   sizeof u->url.recv_buf_size), "SO_RCVBUF");
  socklen_t len = sizeof k->udpm_rcvbuf;
  getsockopt(u->rx, SOL_SOCKET, SO_RCVBUF, &k->udpm_rcvbuf, &len);
  /* the kernel's count of datagrams dropped for want of buffer, with every datagram */
  setsockopt(u->rx, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one);
  /* bound to the group, not INADDR_ANY: a unicast datagram to the port never arrives */
  TRY(bind(u->rx, (const struct sockaddr*)&u->dest, sizeof u->dest), "bind");
  struct ip_mreq mreq;
  mreq.imr_multiaddr = u->url.group;
  mreq.imr_interface.s_addr = htonl(INADDR_ANY);
  TRY(setsockopt(u->rx, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mreq, sizeof mreq), "IP_ADD_MEMBERSHIP");
  TRY(fcntl(u->rx, F_SETFL, fcntl(u->rx, F_GETFL) | O_NONBLOCK), "O_NONBLOCK");
#undef TRY
  k->udpm = 1;
  return 0;
fail:
  snprintf(err, errsz, "LCM URL %s: %s failed: %s", url, step, strerror(errno));
  gd_udpm_close(u);
  return GRIND_EIO;
}

void gd_udpm_close(gd_udpm* u) {
  if (u->rx >= 0) close(u->rx);
  if (u->tx >= 0) close(u->tx);
  u->rx = u->tx = -1;
}

int gd_udpm_send(gd_udpm* u, gd_counters* k, const char* channel, const void* data,
                 size_t n) {
  size_t clen = strlen(channel);
  if (clen == 0 || clen > GD_UDPM_MAX_CHANNEL || n > GD_UDPM_MAX_PAYLOAD) {
    k->udpm_tx_errors++;
    return -1;
  }
  unsigned char hdr[GD_UDPM_HEADER];
  uint32_t v[2] = {htonl(GD_UDPM_MAGIC_SHORT), htonl(u->seqno++)};
  memcpy(hdr, v, sizeof hdr);
  struct iovec iov[3] = {{hdr, sizeof hdr}, {(void*)channel, clen + 1}, {(void*)data, n}};
  struct msghdr msg;
  memset(&msg, 0, sizeof msg);
  msg.msg_name = &u->dest;
  msg.msg_namelen = sizeof u->dest;
  msg.msg_iov = iov;
  msg.msg_iovlen = 3;
  ssize_t r;
  do r = sendmsg(u->tx, &msg, 0);
  while (r < 0 && errno == EINTR);
  if (r != (ssize_t)(sizeof hdr + clen + 1 + n)) {
    k->udpm_tx_errors++;
    return -1;
  }
  return 0;
}

int gd_udpm_recv(gd_udpm* u, gd_counters* k, const char** channel,
                 const unsigned char** payload, size_t* payload_len) {
  struct iovec iov = {u->rxbuf, sizeof u->rxbuf};
  union {
    struct cmsghdr align;
    char buf[CMSG_SPACE(sizeof(uint32_t))];
  } ctl;
  struct msghdr msg;
  memset(&msg, 0, sizeof msg);
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = ctl.buf;
  msg.msg_controllen = sizeof ctl.buf;
  ssize_t r;
  do r = recvmsg(u->rx, &msg, 0);
  while (r < 0 && errno == EINTR);
  if (r < 0) {
    if (errno != EAGAIN && errno != EWOULDBLOCK) k->udpm_recv_errors++;
    return -1;
  }
  for (struct cmsghdr* c = CMSG_FIRSTHDR(&msg); c; c = CMSG_NXTHDR(&msg, c))
    if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL &&
        c->cmsg_len >= CMSG_LEN(sizeof(uint32_t))) {
      uint32_t dropped;
      memcpy(&dropped, CMSG_DATA(c), sizeof dropped);
      k->udpm_kernel_dropped += (uint32_t)(dropped - u->kernel_dropped);
      u->kernel_dropped = dropped;
    }
  return gd_udpm_take(k, u->rxbuf, (size_t)r, (msg.msg_flags & MSG_TRUNC) != 0, channel,
                      payload, payload_len);
}

int gd_udpm_take(gd_counters* k, const unsigned char* buf, size_t n, int cut,
                 const char** channel, const unsigned char** payload, size_t* payload_len) {
  k->udpm_datagrams++;
  int why = gd_udpm_parse(buf, n, cut, channel, payload, payload_len);
  if (why != GD_UDPM_OK) {
    k->udpm_refused[why]++;
    k->rx_bad_decode++;
    return 0;
  }
  return 1;
}
