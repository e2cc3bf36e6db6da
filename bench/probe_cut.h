/*
 * probe_cut.h -- the compute probe of grind-bench-process: the bare cut of the reference
 * pass as a minimal loop, to show how many cell updates per second this machine allows
 * for the arithmetic the library's cut does per cell (bench/README.md, "The probe").
 */
#ifndef GRIND_PROBE_CUT_H
#define GRIND_PROBE_CUT_H

#include <stdint.h>

typedef struct probe_result {
  double seconds;      /* wall time of the pass's steps (best of the repeats) */
  double cells;        /* cell updates of one pass: rows x columns of every step's window */
  double engaged;      /* of those, cells that lost height */
  double volume_m3;    /* removed volume of the pass (sum of the clipped heights x dx dy) */
  double checksum;     /* sum of the window totals of every step (keeps the loop honest) */
} probe_result;

/* Grinds one pass over a flat nx x ny z-buffer (column-major floats, dx, dy) with a
 * wheel of radius R, wheel_cols columns wide, at depth a, one row per step; repeats it
 * `repeat` times on a fresh workpiece and reports the best.  Returns 0, or -1 when out of
 * memory. */
int probe_cut_run(int nx, int ny, int wheel_cols, double dx, double dy, double R, double a,
                  int repeat, probe_result* r);

#endif
