/*
 * source.h -- where the axis setpoints come from.
 *
 * The closed loop (grind/loop.h) steps at a commanded pose; a setpoint source says what
 * that pose is at each step.  Today's pass programme is one source (its strokes one after
 * another, grind_programme_source), a table of poses another (grind_table_source: a
 * recorded trajectory, a test); an external CNC (over CAN or LCM) will be a third.  A
 * source says when a segment (a stroke) starts, so that the process can rebase its
 * z-buffer and the co-simulation can checkpoint there, and it describes the commanded path
 * around each step as a straight line, so that a receiver that gets one message per period
 * (the process daemon in real time) can step between messages without knowing where the
 * setpoints come from.  A source's changing state is saved and restored with the loop's.
 */
#ifndef GRIND_SOURCE_H
#define GRIND_SOURCE_H

#include "grind/grind.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The setpoint of one step. */
typedef struct grind_setpoint {
  grind_pose cmd;               /* the commanded pose (X, Y, Z, wheel speed) */
  double t_s;                   /* the source's time of the step (records) */
  /* The segment the step belongs to: its first step (a change is a new segment: rebase
   * to datum_z_m, a checkpoint) and the step after its last (-1: not known ahead). */
  int64_t segment_start, segment_end;
  double datum_z_m;
  /* The commanded path around the step: cmd(j) = ref + dref (j - ref_step) in Y and Z
   * (X and the wheel speed held).  The programme gives its stroke's exact line, so that
   * every step of it comes out bit for bit as grind_pass_pose computes it. */
  int64_t ref_step;
  double ref_y_m, ref_z_m, dref_y_m, dref_z_m;
} grind_setpoint;

/* The commanded pose at step j from a setpoint's path (see grind_setpoint). */
GRIND_API void grind_setpoint_path(const grind_setpoint* sp, int64_t j, grind_pose* cmd);

/* A source: next() gives the setpoint of `step` (steps asked for in order from 0, or from
 * where a restored state left off); 1 when sp is filled, 0 when the source has ended (the
 * run is over), or a negative GRIND_E* code.  It must not allocate (real time). */
typedef struct grind_source {
  const char* name;
  void* self;
  int (*next)(void* self, int64_t step, grind_setpoint* sp);
  size_t state_bytes;           /* its changing state, copied by save/restore (0: none) */
  void (*save)(const void* self, void* buf);
  void (*restore)(void* self, const void* buf);
} grind_source;

/* The pass programme: its strokes one after another, each a segment.  Made once (it
 * allocates the strokes' first steps and start times), then stepped without allocation. */
typedef struct grind_programme_source {
  const grind_model* model;     /* borrowed */
  grind_pass* passes;           /* owned copy */
  int npasses;
  int64_t* first;               /* [npasses + 1]: global first step of each stroke; the last
                                 * entry is the total */
  double* t0;                   /* [npasses + 1]: each stroke's start time, accumulated
                                 * stroke by stroke as the offline simulator does */
  int cursor;                   /* state: the stroke of the last step asked for */
} grind_programme_source;

GRIND_API int grind_programme_source_make(grind_programme_source* ps, const grind_model* m,
                                          const grind_pass* passes, int npasses, char* err,
                                          size_t errsz);
GRIND_API void grind_programme_source_free(grind_programme_source* ps);
GRIND_API grind_source grind_programme_source_as_source(grind_programme_source* ps);

/* A table of commanded poses, one per step from step 0 (borrowed), as one segment at
 * datum_z_m; the path around a step is the line to the next pose. */
typedef struct grind_table_source {
  const grind_model* model;     /* borrowed: its dt gives the times */
  const grind_pose* poses;      /* borrowed, [n] */
  int64_t n;
  double datum_z_m;
} grind_table_source;

GRIND_API grind_source grind_table_source_as_source(grind_table_source* ts);

#ifdef __cplusplus
}
#endif
#endif /* GRIND_SOURCE_H */
