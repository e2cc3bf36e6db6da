/*
 * gd_udpm.h -- LCM's UDP multicast wire (udpm://), the part the daemons use, on their own
 * sockets: small messages only, sent and received without liblcm's receive path.
 *
 * Why: liblcm reassembles fragmented messages ("LC03") in its receive thread, and 1.3.1
 * (and later releases, upstream pull request #628 being open) checks a fragment's offset
 * with a uint32 sum that wraps: one 437-byte datagram (message size 1000, fragment offset
 * 0xFFFFFF00) writes out of bounds of the heap and kills whichever process subscribed to
 * the group (grind-processd, grind-dynamicsd, lcm-logger).  The daemons' messages are all
 * of one fixed size each and far below LCM's small-message limit (65,499 bytes on
 * Linux), so liblcm never fragments them; a fragment on the group is never theirs.  So
 * the daemons read the group themselves and take only what LCM's small-message format
 * allows:
 *
 *     "LC02" (uint32, big-endian) | sequence number (uint32) | channel, NUL-terminated
 *     (1..63 bytes of printable ASCII) | payload (the lcm-gen encoding, fingerprint first)
 *
 * and refuse, by reason (GD_REFUSED_*, gd_common.h), every datagram that is not exactly
 * that: oversize (longer than GD_UDPM_MAX_DATAGRAM), truncated (shorter than the header),
 * a fragment, another magic, a channel without its NUL or not a channel's name.  What is
 * sent is what liblcm's lcm_publish sends for a small message (the same header, the same
 * group, port and TTL, multicast loop on), so every LCM tool on the group (lcm-spy,
 * lcm-logger, Python's lcm) still reads the daemons, and the daemons read any LCM sender's
 * small messages.  The payload is decoded by the lcm-gen decoders (gd_transport_lcm.c).
 *
 * The URL is liblcm's: udpm://GROUP:PORT?ttl=T&recv_buf_size=B (an empty URL: then
 * $LCM_DEFAULT_URL, then GD_DEFAULT_URL); GROUP an IPv4 multicast address (default
 * 239.255.76.67), PORT 1..65535 (7667), ttl 0..255 (0: no datagram leaves the host),
 * recv_buf_size the SO_RCVBUF asked for (0: the kernel's default).  Anything else (another
 * provider, an unknown option, a bad value) is refused with a message naming it.
 */
#ifndef GD_UDPM_H
#define GD_UDPM_H

#include <netinet/in.h>
#include <stddef.h>
#include <stdint.h>

#include "gd_common.h"

#define GD_DEFAULT_URL "udpm://239.255.76.67:7667?ttl=0" /* liblcm's LCM_DEFAULT_URL */
#define GD_UDPM_HEADER 8          /* magic, sequence number */
#define GD_UDPM_MAX_CHANNEL 63    /* LCM_MAX_CHANNEL_NAME_LENGTH */
/* The largest payload the daemons exchange is a surface_snapshot_t (2,100 bytes); a
 * datagram longer than this is refused as oversize. */
#define GD_UDPM_MAX_PAYLOAD 4096
#define GD_UDPM_MAX_DATAGRAM (GD_UDPM_HEADER + GD_UDPM_MAX_CHANNEL + 1 + GD_UDPM_MAX_PAYLOAD)
#define GD_UDPM_MAGIC_SHORT 0x4c433032u /* "LC02" */
#define GD_UDPM_MAGIC_LONG 0x4c433033u  /* "LC03" */

typedef struct gd_udpm_url {
  struct in_addr group;         /* network byte order */
  uint16_t port;                /* host byte order */
  int ttl;
  int recv_buf_size;            /* 0: the kernel's default */
} gd_udpm_url;

/* Parses an LCM udpm URL (above); 0, or GRIND_EINVAL with a message naming the URL and
 * what is wrong. */
int gd_udpm_parse_url(const char* url, gd_udpm_url* u, char* err, size_t errsz);

/* One datagram of n bytes (cut: the kernel truncated it, MSG_TRUNC): GD_UDPM_OK with the
 * channel (NUL-terminated, inside buf) and the payload, or the GD_REFUSED_* reason.
 * Reads nothing outside buf[0..n). */
#define GD_UDPM_OK (-1)
int gd_udpm_parse(const unsigned char* buf, size_t n, int cut, const char** channel,
                  const unsigned char** payload, size_t* payload_len);

/* One datagram as it arrived, counted (k->udpm_datagrams, and by reason when refused):
 * 1 with its channel and payload (gd_udpm_parse), 0 refused.  What gd_udpm_recv does with
 * each datagram it reads; tests/fuzz/fuzz_lcm_datagram.c feeds it directly. */
int gd_udpm_take(gd_counters* k, const unsigned char* buf, size_t n, int cut,
                 const char** channel, const unsigned char** payload, size_t* payload_len);

/* The sockets: one joined to the group and bound to GROUP:PORT (only datagrams sent to
 * the group arrive), non-blocking; one to send from. */
typedef struct gd_udpm {
  int rx, tx;
  struct sockaddr_in dest;
  gd_udpm_url url;
  uint32_t seqno;
  uint32_t kernel_dropped;      /* the last SO_RXQ_OVFL count seen */
  unsigned char rxbuf[GD_UDPM_MAX_DATAGRAM];
  unsigned char txbuf[GD_UDPM_MAX_DATAGRAM];
} gd_udpm;

/* Opens both sockets for url; 0 or GRIND_EINVAL / GRIND_EIO with a message.  k->udpm is
 * set and k->udpm_rcvbuf filled. */
int gd_udpm_open(gd_udpm* u, const char* url, gd_counters* k, char* err, size_t errsz);
void gd_udpm_close(gd_udpm* u);
/* Sends one small message (channel and payload as lcm_publish would); 0, or -1 counted in
 * k->udpm_tx_errors. */
int gd_udpm_send(gd_udpm* u, gd_counters* k, const char* channel, const void* data,
                 size_t n);
/* Reads one waiting datagram, without blocking, and counts it: 1 with a well-formed small
 * message's channel and payload (valid until the next call), 0 one refused (counted by
 * reason in k and in k->rx_bad_decode), -1 nothing waiting (or a receive error, counted). */
int gd_udpm_recv(gd_udpm* u, gd_counters* k, const char** channel,
                 const unsigned char** payload, size_t* payload_len);

#endif /* GD_UDPM_H */
