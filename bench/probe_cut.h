/*
 * probe_cut.h -- the compute probe of grind-bench-process: the bare cut of the reference
 * pass as a minimal loop, to show how many cell updates per second this machine allows
 * for the arithmetic the library's cut does per cell (bench/README.md, "The probe").
 */
#ifndef GRIND_PROBE_CUT_H
#define GRIND_PROBE_CUT_H

#include <stdint.h>

typedef struct probe_result {
  double cells;        /* cell updates of one pass: rows x columns of every step's window */
  double engaged;      /* of those, cells that lost height */
  double volume_m3;    /* removed volume of the pass (sum of the clipped heights x dx dy) */
  double checksum;     /* sum of the window totals of every step (keeps the loop honest) */
} probe_result;

typedef struct probe_cut probe_cut;

/* A flat nx x ny z-buffer (column-major floats, dx, dy) and a wheel of radius R,
 * wheel_cols columns wide, at depth a; NULL when out of memory. */
probe_cut* probe_cut_make(int nx, int ny, int wheel_cols, double dx, double dy, double R,
                          double a);
/* Grinds one pass, one row per step, on the workpiece made flat again (untimed); returns
 * the wall seconds of the steps. */
double probe_cut_pass(probe_cut* p, probe_result* r);
void probe_cut_free(probe_cut* p);

#endif
