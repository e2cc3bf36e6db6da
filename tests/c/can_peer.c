/*
 * can_peer.c -- grind-can-peer URL: a member of a CAN bus through gd_can.h, driven line by
 * line on stdin, for tests/py/test_canbus.py (the C backend beside stock python-can):
 *   send ID EXT HEX|-    -> "sent RC"               (RC: gd_can_send's return)
 *   recv TIMEOUT_US      -> "frame ID EXT HEX|-", "timeout" or "error RC"
 *   counters             -> "counters TX RX DROPPED ERRORS"
 * It prints "open ok" first, or "open failed: MESSAGE" on stderr and exits 3.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gd_can.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: grind-can-peer URL\n");
    return 2;
  }
  char err[512];
  gd_can* c = gd_can_open(argv[1], err, sizeof err);
  if (!c) {
    fprintf(stderr, "open failed: %s\n", err);
    return 3;
  }
  printf("open ok\n");
  fflush(stdout);
  char line[256];
  while (fgets(line, sizeof line, stdin)) {
    char cmd[16], hex[64];
    unsigned long id, ext;
    long t;
    if (sscanf(line, "send %lx %lu %63s", &id, &ext, hex) == 3) {
      gd_can_frame f = {(uint32_t)id, (uint8_t)ext, 0, {0}};
      size_t n = strcmp(hex, "-") == 0 ? 0 : strlen(hex) / 2;
      f.dlc = (uint8_t)n;
      for (size_t i = 0; i < n && i < 8; i++) {
        unsigned b;
        sscanf(hex + 2 * i, "%2x", &b);
        f.data[i] = (uint8_t)b;
      }
      printf("sent %d\n", gd_can_send(c, &f));
    } else if (sscanf(line, "recv %ld", &t) == 1) {
      gd_can_frame f;
      int r = gd_can_recv(c, &f, (int)t);
      if (r == 1) {
        printf("frame %X %u ", (unsigned)f.id, (unsigned)f.ext);
        if (!f.dlc) printf("-");
        for (unsigned i = 0; i < f.dlc; i++) printf("%02X", (unsigned)f.data[i]);
        printf("\n");
      } else if (r == 0) {
        printf("timeout\n");
      } else {
        printf("error %d\n", r);
      }
    } else if (sscanf(line, "%15s", cmd) == 1 && strcmp(cmd, "counters") == 0) {
      gd_can_counters k = gd_can_counters_get(c);
      printf("counters %llu %llu %llu %llu\n", (unsigned long long)k.tx,
             (unsigned long long)k.rx, (unsigned long long)k.dropped,
             (unsigned long long)k.errors);
    } else if (sscanf(line, "%15s", cmd) == 1 && strcmp(cmd, "quit") == 0) {
      break;
    } else {
      printf("? %s", line);
    }
    fflush(stdout);
  }
  gd_can_close(c);
  return 0;
}
