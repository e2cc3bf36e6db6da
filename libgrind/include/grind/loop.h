/*
 * loop.h -- the closed loop: process, machine dynamics and optional model effects.
 *
 * The paper's dynamic model (§2.5, §4) couples the z-buffer process to a MIMO model of
 * the machine-workpiece relative compliance: the structure's displacement changes the
 * wheel's pose, the pose changes the cut, the cut's force loads the structure.  One step:
 *
 *   1. the commanded pose (programme or CNC) is altered by the effects' pose hooks
 *      (wheel run-out, thermal growth, wheel wear, spindle droop ...);
 *   2. the structure's free displacement C x_k (known before the step) is added;
 *   3. the process steps with the structure's direct compliance D (and the effects'
 *      compliance hooks) solved implicitly within the step (grind_step_compliant): an
 *      explicit, one-step-late coupling of a stiff feedthrough diverges, because the
 *      z-buffer reacts to a lift with thousands of N/um within one step;
 *   4. the process force plus the effects' forces (wheel unbalance ...) advance the
 *      structure (x_{k+1}), and the wheel turns by omega dt.
 *
 * Effects are a table of optional hooks (grind_effect), registered at set-up; adding one
 * never touches this step.  For the split daemons, grind_loop_begin (dynamics side: steps
 * 1-2) and grind_loop_end (dynamics side: step 4) bracket the process step (3) that runs
 * in the other daemon; grind_loop_step runs all three in one process, in the same order
 * and with the same arithmetic, so both give the same numbers bit for bit.
 */
#ifndef GRIND_LOOP_H
#define GRIND_LOOP_H

#include "grind/dynamics.h"
#include "grind/grind.h"

#ifdef __cplusplus
extern "C" {
#endif

/* What an effect sees at a step. */
typedef struct grind_loop_ctx {
  const grind_model* model;
  int64_t step;                 /* loop steps since init or reset */
  double t_s;                   /* time at the start of the step */
  double wheel_angle_rad;       /* wheel angle at the start of the step */
  const grind_pose* cmd;        /* the commanded pose of the step */
} grind_loop_ctx;

/* An optional model term.  self points to the effect's parameters and state, owned by the
 * caller; every hook may be NULL.  Hooks must not allocate and must be deterministic. */
typedef struct grind_effect {
  const char* name;
  void* self;
  /* Alters the pose the process will see (before the structure's displacement). */
  void (*pose)(void* self, const grind_loop_ctx* c, grind_pose* p);
  /* Adds a normal compliance (m/N) in series with the contact, solved implicitly. */
  void (*compliance)(void* self, const grind_loop_ctx* c, const grind_pose* p, double* c_zz);
  /* Adds a force [Fy, Fz] (N) on the wheel's structure, outside the process. */
  void (*force)(void* self, const grind_loop_ctx* c, double u[2]);
  /* Back to the initial state (grind_loop_reset). */
  void (*reset)(void* self);
  /* A stateful effect (wheel wear, thermal growth) has state_bytes > 0 and both hooks:
   * they copy its changing state out and back (memcpy: buf may be unaligned) for
   * grind_loop_save / grind_loop_restore (the co-simulation's rollback after a restart);
   * they must not allocate.  A stateless one: 0 and NULL. */
  size_t state_bytes;
  void (*save)(const void* self, void* buf);
  void (*restore)(void* self, const void* buf);
} grind_effect;

#define GRIND_LOOP_MAX_EFFECTS 16

/* Per-step outputs of the loop besides the process's (state->out). */
typedef struct grind_loop_out {
  grind_pose pose;              /* the pose the process saw (commanded + effects + structure) */
  double disp_y_m, disp_z_m;    /* structural relative displacement at the step: C x_k + D u_k */
  double force_y_N, force_z_N;  /* total force on the structure: process + effects */
  double extra_compliance_m_per_N; /* the implicit compliance of the step (D and effects) */
} grind_loop_out;

typedef struct grind_loop {
  const grind_model* model;     /* borrowed */
  grind_state* state;           /* borrowed: the process state */
  grind_dyn* dyn;               /* borrowed; NULL: a rigid machine */
  double D[4];                  /* the structure's feedthrough, row-major (0 when rigid) */
  int neffects;
  grind_effect effects[GRIND_LOOP_MAX_EFFECTS];
  double diverge_limit_m;       /* |displacement| above this stops the run (default 1 mm) */

  /* Changing part. */
  int64_t step;
  double t_s;
  double wheel_angle_rad;
  double u_prev[2];             /* process force of the previous step (explicit Y feedthrough) */
  double u_effects[2];          /* effects' force of the current step */
  grind_loop_out out;
} grind_loop;

/* Sets up L for the model, process state and (optional) structure; allocates nothing. */
GRIND_API int grind_loop_init(grind_loop* L, const grind_model* m, grind_state* s,
                              grind_dyn* dyn, char* err, size_t errsz);
/* Registers an effect (copied); GRIND_ERANGE when GRIND_LOOP_MAX_EFFECTS are in,
 * GRIND_EINVAL for state_bytes > 0 without both save and restore. */
GRIND_API int grind_loop_add_effect(grind_loop* L, const grind_effect* e);
/* Loop counters, wheel angle and effects back to the start; also resets the structure
 * (but not the process state, which has its own reset). */
GRIND_API void grind_loop_reset(grind_loop* L);

/* Snapshots of the loop's changing part: its counters, wheel angle and pending forces,
 * the structure's state and every effect's state (the process state has its own,
 * grind_checkpoint_write).  grind_loop_save_bytes tells the size; save and restore
 * allocate nothing (real-time safe).  Restoring a snapshot and stepping on gives the same
 * numbers, bit for bit, as the run that took it.  restore returns GRIND_EINVAL (and
 * changes nothing of the structure) if the saved structure state is not finite. */
GRIND_API size_t grind_loop_save_bytes(const grind_loop* L);
GRIND_API void grind_loop_save(const grind_loop* L, void* buf);
GRIND_API int grind_loop_restore(grind_loop* L, const void* buf);

/* One closed-loop step at the commanded pose.  Returns 0; GRIND_ENUMERIC when the
 * process refused the pose, the structure's advance failed, or the displacement left
 * diverge_limit_m (the coupling went unstable): the run must stop. */
GRIND_API int grind_loop_step(grind_loop* L, const grind_pose* cmd);

/* The halves of grind_loop_step for a split co-simulation: begin gives the pose and the
 * implicit compliance for the process step; end takes the process's output of the step
 * (the force on the wheel, fy_N and fz_N of grind_output, unfiltered) and advances. */
GRIND_API void grind_loop_begin(grind_loop* L, const grind_pose* cmd, grind_pose* p,
                                double* extra_compliance_m_per_N);
GRIND_API int grind_loop_end(grind_loop* L, const grind_output* process_raw);

/* Runs pass steps k0..k1 through the loop, recording GRIND_REC_NCOLS doubles per step in
 * rec (see grind_pass_run; the loop columns hold the structure's displacement). */
GRIND_API int64_t grind_loop_run_pass(grind_loop* L, const grind_pass* pass, int64_t k0,
                                      int64_t k1, double t0_s, double* rec);

/* sizeof(grind_loop), for bindings that mirror it. */
GRIND_API size_t grind_sizeof_loop(void);

/* ------------------------------------------------------------------------------------ */
/* Built-in effects                                                                      */
/* ------------------------------------------------------------------------------------ */

/* Wheel unbalance (paper §4.2): a mass eccentricity e of a wheel of mass M spinning at
 * omega is a rotating force M e omega^2 on the spindle, at angle theta + phase in the Y-Z
 * plane (theta the wheel angle; Y component cos, Z component sin). */
typedef struct grind_unbalance {
  double eccentricity_m;        /* the paper's 80/160/240 um */
  double wheel_mass_kg;
  double phase_rad;
} grind_unbalance;
GRIND_API grind_effect grind_effect_unbalance(grind_unbalance* u);

/* Geometric run-out: the wheel's surface is a circle whose centre is offset by
 * amplitude_m from the spindle axis, turning with the wheel: the lowest point moves by
 * amplitude sin(theta + phase) in Z and amplitude cos(theta + phase) in Y. */
typedef struct grind_runout {
  double amplitude_m;
  double phase_rad;
} grind_runout;
GRIND_API grind_effect grind_effect_runout(grind_runout* r);

/* Feed drives: the table (Y) and infeed (Z) axes follow the programme's setpoints through
 * a CNC cascade instead of exactly: a proportional position loop of gain kv (the Kv
 * factor; 1 m/min per mm = 16.67 1/s) with velocity feed-forward ff, the velocity command
 * limited to max_velocity, and a velocity loop of first-order bandwidth f_v:
 *     v_cmd = clamp(kv (x_set - x) + ff v_set, +-v_max),  dv/dt = 2 pi f_v (v_cmd - v),
 *     dx/dt = v,
 * stepped once a loop step (v exactly for v_cmd held over the step, then x += dt v).  At
 * constant setpoint speed the following error settles to v_set (1 - ff) / kv.  The
 * process sees the axis positions: the pose moves by x - x_set.  A setpoint step larger
 * than v_max dt (a stroke that starts elsewhere) is a repositioning the CNC did between
 * strokes: the axis starts there, at rest.  X (cross-feed, held during a stroke) is not
 * modelled.  The state (positions, velocities, last setpoints) is saved with the loop. */
typedef struct grind_servo_state {
  double started;               /* 0 before the first step */
  double x_m[2], v_m_per_s[2], set_prev_m[2];   /* Y, Z */
} grind_servo_state;
typedef struct grind_servo {
  double kv_per_s;              /* > 0 */
  double velocity_bandwidth_hz; /* > 0 */
  double feedforward;           /* 0..1 */
  double max_velocity_m_per_s;  /* > 0 */
  grind_servo_state st;         /* zeroed by grind_effect_servo and by the loop's reset */
} grind_servo;
GRIND_API grind_effect grind_effect_servo(grind_servo* s);

#ifdef __cplusplus
}
#endif
#endif /* GRIND_LOOP_H */
