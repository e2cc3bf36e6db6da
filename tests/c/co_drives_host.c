/*
 * co_drives_host.c -- grind-co-drives URL [QUANTUM_US]: the four drive nodes of drives.h
 * on a bus with an ideal plant (the actual values are the demands) and no simulation:
 * each SYNC advances the drive clock by the interpolation period.  For tests of the nodes
 * against a stock master (tests/py/test_cnc*.py) without the co-simulation.  Prints
 * "ready" when the nodes have booted; on SIGTERM/SIGINT prints one JSON line of counters
 * and exits 0.
 */
#define _POSIX_C_SOURCE 200809L
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>

#include "drives.h"

static volatile sig_atomic_t stop;
static void on_signal(int s) { (void)s; stop = 1; }

int main(int argc, char** argv) {
  if (argc < 2 || argc > 3) {
    fprintf(stderr, "usage: grind-co-drives URL [QUANTUM_US]\n");
    return 2;
  }
  double quantum_s = argc == 3 ? atof(argv[2]) * 1e-6 : 0;
  struct sigaction sa = {0};
  sa.sa_handler = on_signal;
  sigaction(SIGTERM, &sa, NULL);
  sigaction(SIGINT, &sa, NULL);
  static co_drives D;
  char err[512];
  const int32_t home[CO_DRIVES_N] = {0, 0, 10000, 0};  /* Z 1 mm up */
  if (co_drives_open(&D, argv[1], NULL, home, quantum_s, err, sizeof err) < 0) {
    fprintf(stderr, "grind-co-drives: %s\n", err);
    return 3;
  }
  for (int i = 0; i < CO_DRIVES_N; i++) D.node[i].ideal_plant = 1;
  printf("ready\n");
  fflush(stdout);
  uint64_t drive_us = 0;
  while (!stop) {
    int r = co_drives_wait(&D, 20000);
    if (r < 0) break;
    if (r == 1) {
      drive_us += (uint64_t)(co402_period_s(&D.node[0]) * 1e6 + 0.5);
      co_drives_set_drive_time(&D, drive_us);
    }
  }
  co_counters k = {0};
  for (int i = 0; i < CO_DRIVES_N; i++) {
    const co_counters* c = &D.node[i].k;
    k.rx_unknown += c->rx_unknown; k.rx_bad_dlc += c->rx_bad_dlc; k.sdo_aborts += c->sdo_aborts;
    k.rpdo_bad += c->rpdo_bad; k.emcy += c->emcy;
  }
  printf("{\"unknown\": %llu, \"syncs\": %llu, \"frames_rx\": %llu, \"frames_tx\": %llu, \"rx_unknown\": %u, "
         "\"rx_bad_dlc\": %u, \"sdo_aborts\": %u, \"rpdo_bad\": %u, \"emcy\": %u}\n",
         (unsigned long long)D.k.unknown, (unsigned long long)D.k.syncs, (unsigned long long)D.k.frames_rx,
         (unsigned long long)D.k.frames_tx, k.rx_unknown, k.rx_bad_dlc, k.sdo_aborts,
         k.rpdo_bad, k.emcy);
  co_drives_close(&D);
  return 0;
}
