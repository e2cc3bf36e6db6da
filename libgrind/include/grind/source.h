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
#include "grind/loop.h"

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

/* The return between two strokes, as a measured campaign has it: after a stroke the
 * wheel is lifted clear of the workpiece, the table goes back to where the next stroke
 * starts, and the wheel comes down to the next stroke's depth, in a stated time; the
 * loop keeps stepping (the effects' states and the structure evolve) and nothing is cut.
 * Its n = grind_return_steps steps, from the step after a stroke's last one, are three
 * straight lines (grind_return_pose):
 *   lift      the first n/10 steps (integer division): X and Y of the stroke's last pose,
 *             Z up from the stroke's depth to clear_z_m, reached at the phase's last step;
 *   traverse  the n - 2 (n/10) steps between: the next stroke's X, Z = clear_z_m, Y from
 *             the stroke's last Y to the next stroke's first Y, reached at its last step;
 *   lower     the last n/10 steps: the next stroke's X and first Y, Z down along the line
 *             that reaches the next stroke's depth at the next stroke's first step.
 * So the drives (effects.servo) follow a lift, a traverse and a descent, each at a speed
 * the return time sets, and the wheel is above clear_z_m whenever the table moves.  A
 * reciprocating programme (strokes of alternating direction) gets the same: a dwell at
 * the reversal with the wheel lifted (the traverse only covers the change of overrun). */
typedef struct grind_return {
  double time_s;                /* >= 0 (finite): 0 is no return, each stroke follows the
                                 * one before at once, as without one */
  double clear_z_m;             /* > 0 (finite): the Z of the wheel's lowest point while the
                                 * table moves, above the top face (z = 0) and whatever
                                 * stands above it (an initial waviness) */
} grind_return;

/* The most a return's line may move in one step (1 cm, what the co-simulation's messages
 * allow a commanded path): a return too short for its travel is refused. */
#define GRIND_RETURN_MAX_STEP_M 1e-2

/* Steps of a return: ceil(time_s / dt), a ratio within 1e-9 of a whole number taken as
 * that number; 0 for time_s = 0.  The return lasts steps * dt (>= time_s, < time_s + dt). */
GRIND_API int64_t grind_return_steps(const grind_model* m, const grind_return* r);
/* The commanded pose at step j (0 <= j < grind_return_steps) of the return from stroke
 * `from` (ended) to stroke `to` (next), and the straight line it lies on (the setpoint's
 * path: ref_step, ref and dref, with ref_step relative to the return's first step, -1 the
 * stroke's last step), computed from j, never accumulated.  line may be NULL. */
GRIND_API void grind_return_pose(const grind_model* m, const grind_return* r,
                                 const grind_pass* from, const grind_pass* to, int64_t j,
                                 grind_pose* p, grind_setpoint* line);
/* 0 when r is a return the programme can run between these strokes (time finite and
 * >= 0; when > 0, clear_z_m finite, > 0 and above every stroke's depth, and no line of it
 * moving more than GRIND_RETURN_MAX_STEP_M a step), else GRIND_EINVAL with a message
 * naming return.time_s or return.clear_z_m, the value and what is allowed. */
GRIND_API int grind_return_check(const grind_model* m, const grind_return* r,
                                 const grind_pass* passes, int npasses, char* err,
                                 size_t errsz);

/* The pass programme: its strokes one after another, each a segment; with a return, a
 * stroke's segment also holds the return after it (all but the last stroke's), so that
 * checkpoints, rollbacks and the per-stroke results stay per stroke.  Made once (it
 * allocates the strokes' first steps and start times), then stepped without allocation. */
typedef struct grind_programme_source {
  const grind_model* model;     /* borrowed */
  grind_pass* passes;           /* owned copy */
  int npasses;
  int64_t* first;               /* [npasses + 1]: global first step of each stroke's segment;
                                 * the last entry is the total */
  double* t0;                   /* [npasses + 1]: each stroke's start time, accumulated
                                 * stroke by stroke as the offline simulator does (+ n dt,
                                 * then + the return's steps * dt) */
  int cursor;                   /* state: the stroke of the last step asked for */
  grind_return ret;             /* the return between strokes ({0, 0}: none) */
  int64_t return_steps;         /* grind_return_steps of ret */
  int64_t* return_first;        /* [npasses]: global first step of the return after each
                                 * stroke (= first[i + 1] when it has none) */
  double* return_t0;            /* [npasses]: its start time: t0[i] + the stroke's steps * dt */
} grind_programme_source;

GRIND_API int grind_programme_source_make(grind_programme_source* ps, const grind_model* m,
                                          const grind_pass* passes, int npasses, char* err,
                                          size_t errsz);
/* As grind_programme_source_make, with ret (NULL or time_s = 0: none, the same source)
 * between strokes, checked by grind_return_check. */
GRIND_API int grind_programme_source_make_returns(grind_programme_source* ps,
                                                  const grind_model* m,
                                                  const grind_pass* passes, int npasses,
                                                  const grind_return* ret, char* err,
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

/* ---- running a source offline ---------------------------------------------------- */

/* Steps k0..k1 (exclusive) of src through the closed loop in one process, as the two
 * daemons run them split (grind-dynamicsd: the source's setpoint, grind_loop_begin,
 * grind_loop_end and the record row at the setpoint's time; grind-processd: a rebase to
 * the datum at a segment's first step, then grind_step_compliant): the same calls in the
 * same order, so the records are the lockstep co-simulation's bit for bit.  Writes one row
 * of GRIND_REC_NCOLS doubles per step into rec (may be NULL).  Returns the steps taken
 * (fewer when the source ends), or a negative code at the first failing step (the
 * source's, or the loop's GRIND_ENUMERIC). */
GRIND_API int64_t grind_source_run(const grind_loop_model* lm, grind_loop_data* ld,
                                   grind_state* s, const grind_source* src, int64_t k0,
                                   int64_t k1, double* rec);

/* The changing state of the loop's first effect called name (its descriptor's state, e.g.
 * thermal's delta_m first), NULL when the loop has none: for tests and tools that read
 * an effect's state between steps. */
GRIND_API const double* grind_loop_effect_state(const grind_loop_model* lm,
                                                const grind_loop_data* ld, const char* name);

#ifdef __cplusplus
}
#endif
#endif /* GRIND_SOURCE_H */
