/*
 * test_daemons.c -- the generated LCM decoders under hostile input (the run
 * configuration the daemons read is the library's: tests/c/test_runconf.c).
 *
 * decode: every message type's decoder on random, truncated and corrupted buffers never
 *         crashes and accepts only buffers of exactly the encoded size.
 * udpm_parse: LCM's small-message datagram ("LC02", sequence number, NUL-terminated
 *         channel, payload) taken apart as the format says; issue 12's crafted fragment
 *         and every other malformed datagram refused for its reason (gd_udpm.h).
 * udpm_fuzz: random and mutated datagrams never make the parser read outside them, and
 *         what it accepts is a channel of 1..63 printable bytes ending in its NUL.
 * udpm_url: liblcm's udpm URLs read as liblcm reads them; other providers, unknown
 *         options and bad values refused with a message naming them.
 * log:    a daemon's event log (gd_log.h) read back with liblcm's reader: every event,
 *         in order, numbered 0.., with its time, channel and bytes; with a buffer far
 *         smaller than what is logged (the sender waits, nothing is dropped); and on a
 *         full disk (/dev/full: every event counted as not written, the cause named, the
 *         sender never stuck).
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <lcm/eventlog.h>
#include <unistd.h>

#include "gd_common.h"
#include "gd_log.h"
#include "gd_udpm.h"
#include "grindmsg_axis_state_t.h"
#include "grindmsg_daemon_status_t.h"
#include "grindmsg_process_force_t.h"
#include "grindmsg_run_control_t.h"
#include "grindmsg_surface_snapshot_t.h"

static int failures;
#define CHECK(c)                                                       \
  do {                                                                 \
    if (!(c)) {                                                        \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #c); \
      failures++;                                                      \
    }                                                                  \
  } while (0)

/* Decodes buf[0..len) as every type; returns how many accepted it. */
static int decode_all(const unsigned char* buf, int len) {
  int ok = 0;
  grindmsg_axis_state_t a;
  grindmsg_process_force_t f;
  grindmsg_daemon_status_t s;
  grindmsg_run_control_t r;
  grindmsg_surface_snapshot_t z;
  ok += grindmsg_axis_state_t_decode(buf, 0, len, &a) == len;
  ok += grindmsg_process_force_t_decode(buf, 0, len, &f) == len;
  ok += grindmsg_daemon_status_t_decode(buf, 0, len, &s) == len;
  ok += grindmsg_run_control_t_decode(buf, 0, len, &r) == len;
  ok += grindmsg_surface_snapshot_t_decode(buf, 0, len, &z) == len;
  return ok;
}

static void test_decode(void) {
  static unsigned char buf[4096], good[4096];
  srand(12345);
  for (int i = 0; i < 20000; i++) {
    int len = rand() % (int)sizeof buf;
    for (int j = 0; j < len; j++) buf[j] = (unsigned char)rand();
    CHECK(decode_all(buf, len) == 0);
  }
  grindmsg_axis_state_t a;
  memset(&a, 0, sizeof a);
  a.step = 7;
  a.omega_rad_per_s = 138.4;
  int n = grindmsg_axis_state_t_encode(good, 0, sizeof good, &a);
  CHECK(n == grindmsg_axis_state_t_encoded_size(&a) && decode_all(good, n) == 1);
  for (int len = 0; len < n; len++) CHECK(decode_all(good, len) == 0); /* truncated */
  for (int j = 0; j < 8; j++) {        /* a flipped fingerprint byte */
    memcpy(buf, good, (size_t)n);
    buf[j] ^= 0xFF;
    CHECK(decode_all(buf, n) == 0);
  }
  grindmsg_daemon_status_t s;
  memset(&s, 0, sizeof s);
  n = grindmsg_daemon_status_t_encode(good, 0, sizeof good, &s);
  CHECK(n > 0 && n == grindmsg_daemon_status_t_encoded_size(&s));
  for (int len = 0; len < n; len++) CHECK(decode_all(good, len) == 0);
  for (int i = 0; i < 5000; i++) {     /* corrupted payloads past the fingerprint */
    memcpy(buf, good, (size_t)n);
    buf[8 + rand() % (n - 8)] = (unsigned char)rand();
    (void)decode_all(buf, n);          /* may decode (values are checked later): no crash */
  }
}

/* ---- LCM's small-message datagrams ------------------------------------------------- */

/* A datagram as the format writes it: magic, sequence number (big-endian), then the
 * channel's chlen bytes (its NUL included if the caller put it there), then the payload. */
static size_t datagram(unsigned char* d, uint32_t magic, const char* ch, size_t chlen,
                       const unsigned char* payload, size_t n) {
  unsigned char hdr[8] = {(unsigned char)(magic >> 24), (unsigned char)(magic >> 16),
                          (unsigned char)(magic >> 8), (unsigned char)magic, 0, 0, 1, 2};
  memcpy(d, hdr, 8);
  memcpy(d + 8, ch, chlen);
  memcpy(d + 8 + chlen, payload, n);
  return 8 + chlen + n;
}

static int parse(const unsigned char* d, size_t n, int cut) {
  const char* ch = NULL;
  const unsigned char* p = NULL;
  size_t len = 0;
  return gd_udpm_parse(d, n, cut, &ch, &p, &len);
}

static void test_udpm_parse(void) {
  static unsigned char d[8192], payload[4096];
  for (size_t i = 0; i < sizeof payload; i++) payload[i] = (unsigned char)(i * 7 + 1);
  /* a well-formed one: the channel and the payload where the format puts them */
  size_t n = datagram(d, 0x4c433032u, "GRIND_AXIS_STATE", 17, payload, 201);
  const char* ch = NULL;
  const unsigned char* p = NULL;
  size_t len = 0;
  CHECK(gd_udpm_parse(d, n, 0, &ch, &p, &len) == GD_UDPM_OK);
  CHECK(ch && !strcmp(ch, "GRIND_AXIS_STATE") && ch == (const char*)d + 8);
  CHECK(p == d + 8 + 17 && len == 201 && !memcmp(p, payload, 201));
  n = datagram(d, 0x4c433032u, "C", 2, payload, 0); /* an empty payload is the format's */
  CHECK(gd_udpm_parse(d, n, 0, &ch, &p, &len) == GD_UDPM_OK && len == 0 && !strcmp(ch, "C"));
  /* issue 12's datagram: 20-byte LC03 header (size 1000, offset 0xFFFFFF00, fragment 0
   * of 2), the channel, 400 bytes: 437 bytes on GRIND_AXIS_STATE */
  unsigned char frag[20] = {'L', 'C', '0', '3', 0, 0, 0, 7, 0, 0, 0x03, 0xE8,
                            0xFF, 0xFF, 0xFF, 0x00, 0, 0, 0, 2};
  memcpy(d, frag, 20);
  memcpy(d + 20, "GRIND_AXIS_STATE", 17);
  memcpy(d + 37, payload, 400);
  CHECK(parse(d, 437, 0) == GD_REFUSED_FRAGMENT);
  n = datagram(d, 0x4c433033u, "GRIND_STATUS", 13, payload, 100); /* any LC03 */
  CHECK(parse(d, n, 0) == GD_REFUSED_FRAGMENT);
  /* other magics: LCM's older and future ones, the log's sync word, zeros */
  const uint32_t magics[] = {0x4c433031u, 0x4c433034u, 0x6c633032u, 0xEDA1DA01u, 0};
  for (int i = 0; i < 5; i++) {
    n = datagram(d, magics[i], "GRIND_STATUS", 13, payload, 100);
    CHECK(parse(d, n, 0) == GD_REFUSED_BAD_MAGIC);
  }
  /* cut short inside the header: truncated, whatever the bytes */
  n = datagram(d, 0x4c433032u, "GRIND_STATUS", 13, payload, 100);
  for (size_t k = 0; k < 8; k++) CHECK(parse(d, k, 0) == GD_REFUSED_TRUNCATED);
  CHECK(parse(d, 8, 0) == GD_REFUSED_NO_TERMINATOR); /* the header and nothing more */
  /* no NUL: at the datagram's end, or within the 64 bytes a channel may take */
  n = datagram(d, 0x4c433032u, "GRIND_STATUS", 12, payload, 0);
  CHECK(parse(d, n, 0) == GD_REFUSED_NO_TERMINATOR);
  char ch64[65];
  memset(ch64, 'A', 64);
  ch64[64] = 0;
  n = datagram(d, 0x4c433032u, ch64, 65, payload, 10); /* a 64-byte channel + NUL */
  CHECK(parse(d, n, 0) == GD_REFUSED_NO_TERMINATOR);
  n = datagram(d, 0x4c433032u, ch64 + 1, 64, payload, 10); /* 63 + NUL: LCM's longest */
  CHECK(gd_udpm_parse(d, n, 0, &ch, &p, &len) == GD_UDPM_OK && strlen(ch) == 63 && len == 10);
  /* not a channel's name */
  n = datagram(d, 0x4c433032u, "", 1, payload, 50);
  CHECK(parse(d, n, 0) == GD_REFUSED_BAD_CHANNEL);
  const char* bad[] = {"GRI\x01D", "GRIND\x7f", "GRIND\xff_STATUS", "\n"};
  for (int i = 0; i < 4; i++) {
    n = datagram(d, 0x4c433032u, bad[i], strlen(bad[i]) + 1, payload, 50);
    CHECK(parse(d, n, 0) == GD_REFUSED_BAD_CHANNEL);
  }
  /* oversize: longer than GD_UDPM_MAX_DATAGRAM, or cut by the kernel (MSG_TRUNC) */
  n = datagram(d, 0x4c433032u, "GRIND_SURFACE", 14, payload, GD_UDPM_MAX_PAYLOAD);
  CHECK(n == 8 + 14 + 4096 && parse(d, n, 0) == GD_UDPM_OK);
  CHECK(parse(d, GD_UDPM_MAX_DATAGRAM + 1, 0) == GD_REFUSED_OVERSIZE);
  CHECK(parse(d, 100, 1) == GD_REFUSED_OVERSIZE);
}

static void test_udpm_fuzz(void) {
  static unsigned char good[512];
  srand(4242);
  size_t ngood = datagram(good, 0x4c433032u, "GRIND_PROCESS_FORCE", 20, good, 0);
  for (int i = 0; i < 8; i++) good[ngood++] = (unsigned char)i;
  int ok = 0;
  for (int it = 0; it < 200000; it++) {
    size_t n = (size_t)(rand() % 300);
    /* exactly n bytes of heap: reading past them is what a sanitizer build would catch */
    unsigned char* d = malloc(n ? n : 1);
    if (it % 2) {
      for (size_t j = 0; j < n; j++) d[j] = (unsigned char)rand();
      if (n >= 4 && rand() % 2) memcpy(d, "LC02", 4);
    } else {
      if (n > ngood) n = ngood;
      memcpy(d, good, n);
      for (int k = rand() % 4; k > 0 && n; k--) d[rand() % n] = (unsigned char)rand();
    }
    const char* ch = NULL;
    const unsigned char* p = NULL;
    size_t len = 0;
    int r = gd_udpm_parse(d, n, 0, &ch, &p, &len);
    CHECK(r == GD_UDPM_OK || (r >= 0 && r < GD_REFUSED_N));
    if (r == GD_UDPM_OK) {
      ok++;
      size_t clen = strlen(ch); /* must stop at a NUL inside d */
      CHECK((const unsigned char*)ch == d + 8 && clen >= 1 && clen <= 63);
      CHECK(p == d + 8 + clen + 1 && p + len == d + n && !memcmp(d, "LC02", 4));
      for (size_t j = 0; j < clen; j++) CHECK(ch[j] >= 0x20 && ch[j] <= 0x7e);
    }
    free(d);
  }
  CHECK(ok > 1000); /* the mutations of the good one are often still good */
}

static void test_udpm_url(void) {
  gd_udpm_url u;
  char err[300];
  CHECK(gd_udpm_parse_url("udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4194304", &u, err,
                          sizeof err) == 0);
  CHECK(u.group.s_addr == htonl(0xEFFF4C43u) && u.port == 7667 && u.ttl == 0 &&
        u.recv_buf_size == 4194304);
  CHECK(gd_udpm_parse_url("udpm://239.1.2.3:9000?ttl=1", &u, err, sizeof err) == 0);
  CHECK(u.group.s_addr == htonl(0xEF010203u) && u.port == 9000 && u.ttl == 1 &&
        u.recv_buf_size == 0);
  CHECK(gd_udpm_parse_url("udpm://", &u, err, sizeof err) == 0); /* liblcm's defaults */
  CHECK(u.group.s_addr == htonl(0xEFFF4C43u) && u.port == 7667 && u.ttl == 0);
  CHECK(gd_udpm_parse_url("udpm://239.255.76.67:7667?ttl=0?recv_buf_size=0x1000", &u, err,
                          sizeof err) == 0 && u.recv_buf_size == 4096); /* liblcm: ? or & */
  unsetenv("LCM_DEFAULT_URL");
  CHECK(gd_udpm_parse_url("", &u, err, sizeof err) == 0 && u.port == 7667);
  setenv("LCM_DEFAULT_URL", "udpm://239.9.9.9:7000?ttl=0", 1);
  CHECK(gd_udpm_parse_url(NULL, &u, err, sizeof err) == 0 && u.port == 7000 &&
        u.group.s_addr == htonl(0xEF090909u));
  unsetenv("LCM_DEFAULT_URL");
  struct { const char* url; const char* says; } bad[] = {
      {"memq://", "UDP multicast only"},
      {"file:///tmp/x.lcmlog?speed=1", "not file://"},
      {"239.255.76.67:7667", "expected udpm://"},
      {"udpm://10.0.0.1:7667", "not an IPv4 multicast address"},
      {"udpm://239.255.76:7667", "not an IPv4 multicast address"},
      {"udpm://239.255.76.67:0", "port 0"},
      {"udpm://239.255.76.67:70000", "port 70000"},
      {"udpm://239.255.76.67:76x", "port 76x"},
      {"udpm://239.255.76.67:7667?ttl=256", "ttl=256"},
      {"udpm://239.255.76.67:7667?ttl=", "ttl="},
      {"udpm://239.255.76.67:7667?tll=0", "unknown option tll"},
      {"udpm://239.255.76.67:7667?recv_buf_size=-1", "recv_buf_size=-1"},
  };
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    err[0] = 0;
    int rc = gd_udpm_parse_url(bad[i].url, &u, err, sizeof err);
    CHECK(rc == GRIND_EINVAL && strstr(err, bad[i].says) && strstr(err, bad[i].url));
    if (rc != GRIND_EINVAL || !strstr(err, bad[i].says))
      fprintf(stderr, "  %s -> %d \"%s\"\n", bad[i].url, rc, err);
  }
}

/* ---- the daemons' event log ------------------------------------------------------- */

/* Event i's payload: its length and bytes from i alone. */
static size_t fixed_bytes = 0; /* non-zero: every event this long (log_roundtrip) */

static size_t event_bytes(int i, unsigned char* b) {
  size_t n = fixed_bytes ? fixed_bytes : (size_t)((i * 2654435761u) % 2100u) + 1;
  for (size_t j = 0; j < n; j++) b[j] = (unsigned char)(i + 31 * j);
  return n;
}

/* Logs n events through a ring of ring bytes, reads the file back: the checks. */
static void log_roundtrip(int n, size_t ring, gd_counters* k) {
  char path[] = "/tmp/test_daemons_log_XXXXXX";
  int fd = mkstemp(path);
  CHECK(fd >= 0);
  close(fd);
  char err[300] = "";
  memset(k, 0, sizeof *k);
  gd_log* L = gd_log_open(path, ring, k, err, sizeof err);
  CHECK(L != NULL && k->log == 1);
  if (!L) {
    fprintf(stderr, "  %s\n", err);
    return;
  }
  static unsigned char b[4096];
  for (int i = 0; i < n; i++) {
    size_t m = event_bytes(i, b);
    gd_log_event(L, 1000000 + i, i % GD_CHANNELS, b, m);
  }
  CHECK(gd_log_close(L) == 0);
  CHECK(k->log_events == n && k->log_written == n && k->log_failed == 0 && !k->log_error[0]);
  int64_t per[GD_CHANNELS] = {0};
  for (int i = 0; i < n; i++) per[i % GD_CHANNELS]++;
  for (int c = 0; c < GD_CHANNELS; c++) CHECK(k->log_channel[c] == per[c]);
  lcm_eventlog_t* r = lcm_eventlog_create(path, "r");
  CHECK(r != NULL);
  int got = 0, bad = 0;
  lcm_eventlog_event_t* e;
  while (r && (e = lcm_eventlog_read_next_event(r)) != NULL) {
    size_t m = event_bytes(got, b);
    bad += e->eventnum != got || e->timestamp != 1000000 + got ||
           strcmp(e->channel, gd_channel_names[got % GD_CHANNELS]) != 0 ||
           e->datalen != (int32_t)m || memcmp(e->data, b, m) != 0;
    lcm_eventlog_free_event(e);
    got++;
  }
  if (r) lcm_eventlog_destroy(r);
  CHECK(got == n && bad == 0);
  unlink(path);
}

static void test_log(void) {
  gd_counters k;
  log_roundtrip(5000, GD_LOG_RING_BYTES, &k);
  CHECK(k.log_waits == 0); /* 5,000 events of ~1 kB fit the daemons' buffer */
  /* 60,000 events (~63 MB) through a 64 KiB ring: the sender waits for the writer
   * again and again, and still nothing is missing or out of order */
  log_roundtrip(60000, 64 << 10, &k);
  CHECK(k.log_waits > 0 && k.log_wait_max_ns > 0);
  /* records of 1,024 bytes (1,000 of payload) in a ring of 9 of them and 8 bytes: the
   * record after the ninth finds 8 bytes before the end and leaves its skip marker there,
   * shorter than a record header, which the writer must not read past (the sanitized
   * build reports a read beyond the ring) */
  fixed_bytes = 1000;
  log_roundtrip(20000, 9 * 1024 + 8, &k);
  fixed_bytes = 0;
  /* a full disk: every event counted as not written, the cause named; 20,000 events
   * through a small ring must not block on a writer that cannot write */
  char err[300] = "";
  memset(&k, 0, sizeof k);
  gd_log* L = gd_log_open("/dev/full", 64 << 10, &k, err, sizeof err);
  CHECK(L != NULL);
  static unsigned char b[4096];
  for (int i = 0; L && i < 20000; i++) gd_log_event(L, i, GD_CH_AXIS, b, event_bytes(i, b));
  CHECK(gd_log_close(L) == GRIND_EIO);
  CHECK(k.log_events == 20000 && k.log_written == 0 && k.log_failed == 20000);
  CHECK(strstr(k.log_error, "No space left on device") != NULL);
  /* a path that cannot be created: refused at open, naming it */
  CHECK(gd_log_open("/nonexistent/dir/x.lcmlog", 1 << 16, &k, err, sizeof err) == NULL);
  CHECK(strstr(err, "/nonexistent/dir/x.lcmlog") && strstr(err, "No such file"));
}

int main(int argc, char** argv) {
  const char* which = argc > 1 ? argv[1] : "all";
  if (!strcmp(which, "decode") || !strcmp(which, "all")) test_decode();
  if (!strcmp(which, "udpm_parse") || !strcmp(which, "all")) test_udpm_parse();
  if (!strcmp(which, "udpm_fuzz") || !strcmp(which, "all")) test_udpm_fuzz();
  if (!strcmp(which, "udpm_url") || !strcmp(which, "all")) test_udpm_url();
  if (!strcmp(which, "log") || !strcmp(which, "all")) test_log();
  if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
  return failures ? 1 : 0;
}
