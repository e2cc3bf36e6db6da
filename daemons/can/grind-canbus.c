/*
 * grind-canbus -- the userspace virtual CAN bus: a hub on 127.0.0.1 that speaks the
 * socketcand TCP text protocol (rawmode; gd_can_text.h), so that python-can's socketcand
 * interface and gd_can's socketcand backend join the same named bus.  Each frame a member
 * sends goes, in order, to every OTHER member of its bus (not back to the sender, as on a
 * real bus with the controller's own-message reception off).
 *
 * One thread, one poll loop, every socket non-blocking: a member that stops reading fills
 * its own bounded output buffer, after which frames for it are dropped and counted; the
 * others are not held up.  Every input is validated; what is refused is counted.  Bus load
 * (ISO 11898-1 frame bits, gd_can_frame_bits) is reported against --bitrate as one JSON
 * line on stdout on SIGUSR1 and at exit, and on request (`< status >`).  docs/can.md.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <arpa/inet.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "gd_can_text.h"

#define MAX_MEMBERS 64
#define MAX_BUSES 16
#define DEFAULT_PORT 29536 /* socketcand's */

enum { ST_HI, ST_OPEN, ST_RAW };

typedef struct bus {
  char name[GD_CT_NAME_MAX + 1];
  int members;
  uint64_t frames, bits_nominal, bits_worst, dropped_slow;
  int64_t win;                   /* the current window's index */
  uint64_t win_nominal, win_worst; /* its bits so far */
  uint64_t peak_nominal, peak_worst, overload_windows;
} bus;

typedef struct client {
  int fd;
  int state;
  int bus;            /* index in buses, in ST_RAW */
  int64_t hold_until; /* no frames are written before (after the rawmode ok) */
  gd_ct_reader rd;
  char* out;
  size_t ohead, olen;
  uint64_t dropped;
} client;

static struct {
  int port;
  long bitrate;
  int window_us, hold_us;
  size_t outcap;
  int sndbuf; /* SO_SNDBUF of a member's socket (65536); 0: the kernel's */
  bus buses[MAX_BUSES];
  int nbuses;
  client cl[MAX_MEMBERS];
  int ncl;
  int64_t t0;
  FILE* log;          /* --log: every frame, candump -l format */
  uint64_t logged, log_errors;
  uint64_t accepted, refused_full, malformed, garbage, oversize, broken, out_of_state,
      unknown_bus, dropped_slow, status_requests;
} H;

static volatile sig_atomic_t g_stop, g_report;
static void on_signal(int s) {
  if (s == SIGUSR1) g_report = 1;
  else g_stop = 1;
}

static int64_t mono_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (int64_t)ts.tv_sec * 1000000 + ts.tv_nsec / 1000;
}

/* Bits that fit in one window at the bitrate. */
static double window_capacity(void) { return (double)H.bitrate * H.window_us / 1e6; }

static void window_roll(bus* b, int64_t now) {
  int64_t w = (now - H.t0) / H.window_us;
  if (w == b->win) return;
  if (b->win_worst > window_capacity()) b->overload_windows++;
  b->win = w;
  b->win_nominal = b->win_worst = 0;
}

static void count_frame(bus* b, const gd_can_frame* f, int64_t now) {
  window_roll(b, now);
  unsigned bn = gd_can_frame_bits(f, 0), bw = gd_can_frame_bits(f, 1);
  b->frames++;
  b->bits_nominal += bn;
  b->bits_worst += bw;
  b->win_nominal += bn;
  b->win_worst += bw;
  if (b->win_nominal > b->peak_nominal) b->peak_nominal = b->win_nominal;
  if (b->win_worst > b->peak_worst) b->peak_worst = b->win_worst;
}

static int status_json(char* s, size_t n) {
  int64_t now = mono_us();
  double up = (double)(now - H.t0) / 1e6;
  int members = 0;
  for (int i = 0; i < H.ncl; i++) members++;
  int k = snprintf(s, n,
                   "{\"bitrate\": %ld, \"window_ms\": %g, \"uptime_s\": %.6f, \"connections\": %d, "
                   "\"accepted\": %llu, \"refused\": {\"malformed\": %llu, \"garbage\": %llu, "
                   "\"oversize\": %llu, \"broken\": %llu, \"out_of_state\": %llu, "
                   "\"unknown_bus\": %llu, \"too_many_members\": %llu}, \"dropped_slow\": %llu, "
                   "\"logged\": %llu, \"log_errors\": %llu, \"buses\": [",
                   H.bitrate, H.window_us / 1000.0, up, members,
                   (unsigned long long)H.accepted, (unsigned long long)H.malformed,
                   (unsigned long long)H.garbage, (unsigned long long)H.oversize,
                   (unsigned long long)H.broken, (unsigned long long)H.out_of_state,
                   (unsigned long long)H.unknown_bus, (unsigned long long)H.refused_full,
                   (unsigned long long)H.dropped_slow, (unsigned long long)H.logged,
                   (unsigned long long)H.log_errors);
  for (int i = 0; i < H.nbuses && k >= 0 && (size_t)k < n; i++) {
    bus* b = &H.buses[i];
    window_roll(b, now);
    double cap = window_capacity();
    k += snprintf(s + k, n - (size_t)k,
                  "%s{\"name\": \"%s\", \"members\": %d, \"frames\": %llu, \"bits_nominal\": %llu, "
                  "\"bits_worst\": %llu, \"load_avg_nominal\": %.6f, \"load_avg_worst\": %.6f, "
                  "\"load_peak_window_nominal\": %.6f, \"load_peak_window_worst\": %.6f, "
                  "\"overload_windows\": %llu, \"dropped_slow\": %llu}",
                  i ? ", " : "", b->name, b->members, (unsigned long long)b->frames,
                  (unsigned long long)b->bits_nominal, (unsigned long long)b->bits_worst,
                  up > 0 ? (double)b->bits_nominal / ((double)H.bitrate * up) : 0.0,
                  up > 0 ? (double)b->bits_worst / ((double)H.bitrate * up) : 0.0,
                  (double)b->peak_nominal / cap, (double)b->peak_worst / cap,
                  (unsigned long long)(b->overload_windows + (b->win_worst > cap)),
                  (unsigned long long)b->dropped_slow);
  }
  if (k >= 0 && (size_t)k < n) k += snprintf(s + k, n - (size_t)k, "]}");
  return k >= 0 && (size_t)k < n ? k : -1;
}

static void report(void) {
  if (H.log && fflush(H.log) != 0) H.log_errors++;
  char s[8192];
  if (status_json(s, sizeof s) > 0) printf("%s\n", s);
  fflush(stdout);
}

/* Queue n bytes for c: 0, or -1 when its buffer is full (nothing queued). */
static int enqueue(client* c, const char* s, size_t n) {
  if (c->olen + n > H.outcap && c->ohead > 0) {
    memmove(c->out, c->out + c->ohead, c->olen - c->ohead);
    c->olen -= c->ohead;
    c->ohead = 0;
  }
  if (c->olen + n > H.outcap) return -1;
  memcpy(c->out + c->olen, s, n);
  c->olen += n;
  return 0;
}

/* Write what c has queued, as far as the socket takes it: 0, or -1 (the member is gone). */
static int flush_out(client* c, int64_t now) {
  if (c->state == ST_RAW && now < c->hold_until) return 0;
  while (c->ohead < c->olen) {
    ssize_t r = send(c->fd, c->out + c->ohead, c->olen - c->ohead, MSG_DONTWAIT | MSG_NOSIGNAL);
    if (r > 0) {
      c->ohead += (size_t)r;
      continue;
    }
    if (r < 0 && errno == EINTR) continue;
    if (r < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) return 0;
    return -1;
  }
  c->ohead = c->olen = 0;
  return 0;
}

/* A handshake reply: queued and written at once, in its own segment (TCP_NODELAY). */
static void reply(client* c, const char* s, int64_t now) {
  if (enqueue(c, s, strlen(s)) != 0) c->dropped++;
  flush_out(c, now);
}

static void drop_client(int i) {
  client* c = &H.cl[i];
  if (c->state == ST_RAW) H.buses[c->bus].members--;
  close(c->fd);
  free(c->out);
  H.cl[i] = H.cl[H.ncl - 1];
  H.ncl--;
}

static void distribute(int from, const gd_can_frame* f, int64_t now) {
  client* src = &H.cl[from];
  bus* b = &H.buses[src->bus];
  count_frame(b, f, now);
  struct timespec rt;
  clock_gettime(CLOCK_REALTIME, &rt);
  char line[GD_CT_MAX + 1];
  int n = gd_ct_format_frame(line, sizeof line, f, (int64_t)rt.tv_sec, (int32_t)(rt.tv_nsec / 1000));
  if (n < 0) return;
  if (H.log) { /* candump -l: (SEC.USEC) BUS ID#HEX, 3 hex digits standard, 8 extended */
    char hex[17];
    for (int k = 0; k < f->dlc; k++) snprintf(hex + 2 * k, 3, "%02X", f->data[k]);
    hex[2 * f->dlc] = 0;
    if (fprintf(H.log, "(%lld.%06ld) %s %0*X#%s\n", (long long)rt.tv_sec, rt.tv_nsec / 1000,
                b->name, f->ext ? 8 : 3, (unsigned)f->id, hex) < 0)
      H.log_errors++;
    else
      H.logged++;
  }
  for (int i = 0; i < H.ncl; i++) {
    client* c = &H.cl[i];
    if (i == from || c->state != ST_RAW || c->bus != src->bus) continue;
    /* full: hand what it holds to the kernel first (the buffer is the overflow of the
     * socket's own), then drop if it still does not fit */
    if (enqueue(c, line, (size_t)n) != 0 && (flush_out(c, now) != 0 || enqueue(c, line, (size_t)n) != 0)) {
      c->dropped++;
      b->dropped_slow++;
      H.dropped_slow++;
    }
  }
}

static void handle(int i, const char* s, size_t n, int64_t now) {
  client* c = &H.cl[i];
  gd_ct_msg m;
  if (gd_ct_parse(s, n, &m) != 0) {
    H.malformed++;
    return;
  }
  switch (m.kind) {
    case GD_CT_STATUS: {
      char js[8192], line[8300];
      H.status_requests++;
      if (status_json(js, sizeof js) > 0) {
        snprintf(line, sizeof line, "< status %s >", js);
        reply(c, line, now);
      }
      return;
    }
    case GD_CT_ECHO:
      reply(c, "< echo >", now);
      return;
    case GD_CT_OPEN:
      if (c->state != ST_HI) break;
      for (int b = 0; b < H.nbuses; b++)
        if (strcmp(H.buses[b].name, m.name) == 0) {
          c->bus = b;
          c->state = ST_OPEN;
          reply(c, "< ok >", now);
          return;
        }
      H.unknown_bus++;
      reply(c, "< error no such bus >", now);
      return;
    case GD_CT_RAWMODE:
      if (c->state != ST_OPEN) break;
      c->state = ST_RAW;
      H.buses[c->bus].members++;
      reply(c, "< ok >", now);
      c->hold_until = now + H.hold_us;
      return;
    case GD_CT_SEND:
      if (c->state != ST_RAW) break;
      distribute(i, &m.frame, now);
      return;
    default:
      break; /* hi, ok, frame, error: a server's words, not a member's */
  }
  H.out_of_state++;
}

/* Reads what member i sent: 0, or -1 when it has gone. */
static int read_client(int i, int64_t now) {
  char buf[4096];
  ssize_t r = recv(H.cl[i].fd, buf, sizeof buf, MSG_DONTWAIT);
  if (r == 0) return -1;
  if (r < 0) return (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) ? 0 : -1;
  size_t pos = 0, len;
  gd_ct_reader* rd = &H.cl[i].rd;
  uint64_t g0 = rd->garbage, o0 = rd->oversize, b0 = rd->broken;
  while ((len = gd_ct_feed(rd, buf, (size_t)r, &pos)) > 0) handle(i, rd->buf, len, now);
  H.garbage += rd->garbage - g0;
  H.oversize += rd->oversize - o0;
  H.broken += rd->broken - b0;
  return 0;
}

static void accept_one(int lfd, int64_t now) {
  int fd = accept4(lfd, NULL, NULL, SOCK_NONBLOCK | SOCK_CLOEXEC);
  if (fd < 0) return;
  if (H.ncl == MAX_MEMBERS) {
    H.refused_full++;
    close(fd);
    return;
  }
  int one = 1;
  setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  if (H.sndbuf > 0) setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &H.sndbuf, sizeof H.sndbuf);
  client* c = &H.cl[H.ncl];
  memset(c, 0, sizeof *c);
  c->out = malloc(H.outcap);
  if (!c->out) {
    close(fd);
    return;
  }
  c->fd = fd;
  c->state = ST_HI;
  gd_ct_reader_init(&c->rd);
  H.ncl++;
  H.accepted++;
  reply(c, "< hi >", now);
}

static void usage(FILE* f) {
  fprintf(f,
          "usage: grind-canbus NAME [NAME...] [--port P] [--bitrate B] [--window-ms W]\n"
          "                    [--outbuf BYTES] [--sndbuf BYTES] [--join-hold-ms H] [--log FILE]\n"
          "The userspace virtual CAN bus: a socketcand-protocol hub on 127.0.0.1:P (29536;\n"
          "0: any free port) carrying the buses NAME...  Each frame goes in order to every\n"
          "other member of its bus.  Bus load against B bit/s (1000000), peak over windows of\n"
          "W ms (10); a member's output buffer holds BYTES (65536), then its frames are\n"
          "dropped and counted; before it, the kernel's socket buffer (SO_SNDBUF) of --sndbuf\n"
          "BYTES (65536; 0: the kernel's own, which grows to MBs); a new member gets frames\n"
          "H ms (20) after its rawmode ok.  --log FILE: every frame of every bus, as the hub\n"
          "routes it, in candump -l format (python-can's can.LogReader reads it).\n"
          "SIGUSR1: one JSON status line on stdout (also at exit, SIGINT/SIGTERM).  docs/can.md\n");
}

static int num_arg(const char* s, long lo, long hi, long* v) {
  char* end;
  errno = 0;
  long x = strtol(s, &end, 10);
  if (errno || end == s || *end || x < lo || x > hi) return -1;
  *v = x;
  return 0;
}

int main(int argc, char** argv) {
  H.port = DEFAULT_PORT;
  H.bitrate = 1000000;
  H.window_us = 10000;
  H.hold_us = 20000;
  H.outcap = 65536;
  H.sndbuf = 65536;
  for (int i = 1; i < argc; i++) {
    const char* a = argv[i];
    long v;
    if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
      usage(stdout);
      return 0;
    }
    if (a[0] == '-') {
      if (i + 1 >= argc) {
        fprintf(stderr, "grind-canbus: %s needs a value\n", a);
        return 2;
      }
      const char* val = argv[++i];
      int bad = 0;
      if (!strcmp(a, "--port")) bad = num_arg(val, 0, 65535, &v), H.port = (int)v;
      else if (!strcmp(a, "--bitrate")) bad = num_arg(val, 1000, 1000000, &v), H.bitrate = v;
      else if (!strcmp(a, "--window-ms")) bad = num_arg(val, 1, 10000, &v), H.window_us = (int)v * 1000;
      else if (!strcmp(a, "--outbuf")) bad = num_arg(val, 256, 1 << 24, &v), H.outcap = (size_t)v;
      else if (!strcmp(a, "--sndbuf")) bad = num_arg(val, 0, 1 << 24, &v), H.sndbuf = (int)v;
      else if (!strcmp(a, "--join-hold-ms")) bad = num_arg(val, 0, 1000, &v), H.hold_us = (int)v * 1000;
      else if (!strcmp(a, "--log")) {
        if (H.log) fclose(H.log);
        if (!(H.log = fopen(val, "w"))) {
          fprintf(stderr, "grind-canbus: --log %s: %s\n", val, strerror(errno));
          return 2;
        }
        setvbuf(H.log, NULL, _IOFBF, 1 << 16);
      }
      else {
        fprintf(stderr, "grind-canbus: unknown option %s\n", a);
        usage(stderr);
        return 2;
      }
      if (bad) {
        fprintf(stderr, "grind-canbus: bad value for %s: '%s' (port 0..65535, bitrate 1000..1000000 bit/s, "
                        "window 1..10000 ms, outbuf 256..16777216 bytes, sndbuf 0..16777216, join hold 0..1000 ms)\n", a, val);
        return 2;
      }
      continue;
    }
    char probe[64];
    gd_ct_msg m;
    snprintf(probe, sizeof probe, "< open %s >", a);
    if (strlen(a) > GD_CT_NAME_MAX || gd_ct_parse(probe, strlen(probe), &m) != 0) {
      fprintf(stderr, "grind-canbus: bad bus name '%s' (1..%d of A-Z a-z 0-9 _ . -)\n", a, GD_CT_NAME_MAX);
      return 2;
    }
    if (H.nbuses == MAX_BUSES) {
      fprintf(stderr, "grind-canbus: at most %d buses\n", MAX_BUSES);
      return 2;
    }
    snprintf(H.buses[H.nbuses++].name, sizeof H.buses[0].name, "%s", a);
  }
  if (H.nbuses == 0) {
    usage(stderr);
    return 2;
  }

  int lfd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  int one = 1;
  setsockopt(lfd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  struct sockaddr_in sa;
  memset(&sa, 0, sizeof sa);
  sa.sin_family = AF_INET;
  sa.sin_port = htons((uint16_t)H.port);
  sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (lfd < 0 || bind(lfd, (struct sockaddr*)&sa, sizeof sa) != 0 || listen(lfd, 16) != 0) {
    fprintf(stderr, "grind-canbus: cannot listen on 127.0.0.1:%d: %s\n", H.port, strerror(errno));
    return 1;
  }
  socklen_t sl = sizeof sa;
  getsockname(lfd, (struct sockaddr*)&sa, &sl);
  H.port = ntohs(sa.sin_port);

  sigset_t block, orig;
  sigemptyset(&block);
  sigaddset(&block, SIGUSR1);
  sigaddset(&block, SIGINT);
  sigaddset(&block, SIGTERM);
  sigprocmask(SIG_BLOCK, &block, &orig);
  struct sigaction act;
  memset(&act, 0, sizeof act);
  act.sa_handler = on_signal;
  sigaction(SIGUSR1, &act, NULL);
  sigaction(SIGINT, &act, NULL);
  sigaction(SIGTERM, &act, NULL);
  signal(SIGPIPE, SIG_IGN);

  H.t0 = mono_us();
  for (int b = 0; b < H.nbuses; b++) {
    printf("grind-canbus: bus %s at socketcand:127.0.0.1:%d/%s (python-can: interface='socketcand', "
           "host='127.0.0.1', port=%d, channel='%s'); bitrate %ld bit/s\n",
           H.buses[b].name, H.port, H.buses[b].name, H.port, H.buses[b].name, H.bitrate);
  }
  fflush(stdout);

  struct pollfd pfd[MAX_MEMBERS + 1];
  while (!g_stop) {
    if (g_report) {
      g_report = 0;
      report();
    }
    int64_t now = mono_us();
    int64_t wake = -1; /* the earliest end of a join hold with output waiting */
    pfd[0] = (struct pollfd){lfd, POLLIN, 0};
    for (int i = 0; i < H.ncl; i++) {
      client* c = &H.cl[i];
      short ev = POLLIN;
      if (c->olen > c->ohead) {
        if (c->state == ST_RAW && now < c->hold_until) {
          if (wake < 0 || c->hold_until < wake) wake = c->hold_until;
        } else {
          ev |= POLLOUT;
        }
      }
      pfd[1 + i] = (struct pollfd){c->fd, ev, 0};
    }
    struct timespec ts, *tsp = NULL;
    if (wake >= 0) {
      int64_t d = wake - now;
      if (d < 0) d = 0;
      ts.tv_sec = (time_t)(d / 1000000);
      ts.tv_nsec = (long)(d % 1000000) * 1000;
      tsp = &ts;
    }
    int n = ppoll(pfd, (nfds_t)(1 + H.ncl), tsp, &orig);
    if (n < 0) {
      if (errno == EINTR) continue;
      perror("grind-canbus: ppoll");
      break;
    }
    now = mono_us();
    int ncl = H.ncl; /* members accepted below are polled next round */
    /* walk backwards: drop_client moves the last member into the dropped one's slot */
    for (int i = ncl - 1; i >= 0; i--) {
      short re = pfd[1 + i].revents;
      int gone = 0;
      if (re & (POLLIN | POLLHUP | POLLERR)) gone = read_client(i, now) != 0;
      if (!gone) gone = flush_out(&H.cl[i], now) != 0;
      if (gone) drop_client(i);
    }
    /* frames queued by a later member for an earlier one: write them now */
    for (int i = 0; i < H.ncl; i++)
      if (H.cl[i].olen > H.cl[i].ohead && flush_out(&H.cl[i], now) != 0) drop_client(i--);
    if (pfd[0].revents & POLLIN) accept_one(lfd, now);
  }
  int rc = 0;
  if (H.log && (fclose(H.log) != 0 || H.log_errors)) {
    fprintf(stderr, "grind-canbus: the log is incomplete: %llu frames not written (disk full?)\n",
            (unsigned long long)H.log_errors);
    rc = 1;
  }
  H.log = NULL;
  report();
  for (int i = H.ncl - 1; i >= 0; i--) drop_client(i);
  close(lfd);
  return rc;
}
