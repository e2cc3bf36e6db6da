/*
 * loop.h -- the closed loop: process, machine dynamics and optional model effects.
 *
 * The paper's dynamic model (§2.5, §4) couples the z-buffer process to a MIMO model of
 * the machine-workpiece relative compliance: the structure's displacement changes the
 * wheel's pose, the pose changes the cut, the cut's force loads the structure.  One step:
 *
 *   1. the commanded pose (a setpoint source: the programme, or a CNC) is changed by the
 *      effects' sees hooks into what the process sees (wheel run-out, thermal growth, the
 *      drives' following error, spindle droop's wheel speed ...; grind/effect.h) and the
 *      effects' forces are gathered (wheel unbalance);
 *   2. the structure's free displacement C x_k (known before the step) is added;
 *   3. the process steps with the structure's direct compliance D (and the effects'
 *      compliance) solved implicitly within the step, with the effects' factor on the
 *      specific energy (grind_step_scaled): an explicit, one-step-late coupling of a
 *      stiff feedthrough diverges, because the z-buffer reacts to a lift with thousands
 *      of N/um within one step;
 *   4. the effects' after hooks receive the step's load (forces, torque, power, removed
 *      volume); the process force plus the effects' forces advance the structure
 *      (x_{k+1}), and the wheel turns by omega dt.
 *
 * The loop is a constant description (grind_loop_model: model, structure, effects with
 * their parameters) and its changing data (grind_loop_data: counters, pending forces and
 * every effect's state), as the process is a grind_model and a grind_state.  Adding an
 * effect never touches this step; an effect that changes the machine's structure (an
 * extra mode) does so once, when the structure is made (grind_loop_make_structure).  For
 * the split daemons, grind_loop_begin (dynamics side: steps 1-2) and grind_loop_end
 * (dynamics side: step 4) bracket the process step (3) that runs in the other daemon, and
 * neither needs a process state; grind_loop_step runs all three in one process, in the
 * same order and with the same arithmetic, so both give the same numbers bit for bit.
 */
#ifndef GRIND_LOOP_H
#define GRIND_LOOP_H

#include "grind/dynamics.h"
#include "grind/effect.h"
#include "grind/grind.h"

#ifdef __cplusplus
extern "C" {
#endif

#define GRIND_LOOP_MAX_EFFECTS 16
#define GRIND_LOOP_STATE_DOUBLES 128  /* room for all the effects' states */

/* A registered effect: its descriptor, its SI parameters, where its state is. */
typedef struct grind_effect_slot {
  const grind_effect_desc* desc;
  double p[GRIND_EFFECT_MAX_PARAMS];
  int state_offset;             /* into grind_loop_data.effect_state, in doubles */
} grind_effect_slot;

/* The constant part of a closed loop: the model, the structure and the effects. */
typedef struct grind_loop_model {
  const grind_model* model;     /* borrowed */
  grind_dyn* dyn;               /* borrowed; NULL: a rigid machine.  The structure object
                                 * carries its own integrator state, which the loop's
                                 * snapshots save with grind_loop_data. */
  double D[4];                  /* the structure's feedthrough, row-major (0 when rigid) */
  double diverge_limit_m;       /* |displacement| above this stops the run (default 1 mm) */
  int neffects;
  grind_effect_slot effects[GRIND_LOOP_MAX_EFFECTS];
  int state_doubles;            /* effect_state in use */
} grind_loop_model;

/* Per-step outputs of the loop besides the process's. */
typedef struct grind_loop_out {
  grind_pose pose;              /* the pose the process saw (commanded + effects + structure) */
  double disp_y_m, disp_z_m;    /* structural relative displacement at the step: C x_k + D u_k */
  double force_y_N, force_z_N;  /* total force on the structure: process + effects */
  double extra_compliance_m_per_N; /* the implicit compliance of the step (D and effects) */
  double energy_scale;          /* the factor on the specific energy of the step (effects) */
} grind_loop_out;

/* The changing part of a closed loop (the structure's integrator state aside): counters,
 * wheel angle, pending forces, the last outputs and every effect's state.  A plain
 * struct: copying it is a snapshot of the loop. */
typedef struct grind_loop_data {
  int64_t step;
  double t_s;
  double wheel_angle_rad;
  double u_prev[2];             /* process force of the previous step (explicit Y feedthrough) */
  double u_effects[2];          /* effects' force of the current step */
  grind_pose cmd;               /* the commanded pose of the current step */
  grind_loop_out out;
  double effect_state[GRIND_LOOP_STATE_DOUBLES];
} grind_loop_data;

/* Sets up lm for the model and (optional) structure, no effects; allocates nothing. */
GRIND_API int grind_loop_model_init(grind_loop_model* lm, const grind_model* m,
                                    grind_dyn* dyn, char* err, size_t errsz);
/* Makes the loop's structure after its effects are registered: the machine's spec (NULL:
 * a rigid machine) as the effects' structure hooks change it, each once, in their order
 * (grind/effect.h; a modal spec's modes are copied first, spec itself is only read),
 * realised with grind_dyn_make for the model's dt and method (enum grind_dyn_method).
 * Sets lm->dyn and lm->D to the result and *out to it (grind_dyn_free it; NULL when the
 * machine is rigid and stays so).  Without effects that have the hook this is
 * grind_dyn_make(spec) itself.  Allocates (not for the step).  On error *out is NULL,
 * lm->dyn unchanged, and err holds the hook's or grind_dyn_make's message. */
GRIND_API int grind_loop_make_structure(grind_loop_model* lm, const grind_dyn_spec* spec,
                                        int method, grind_dyn** out, char* err, size_t errsz);

/* Registers effect d with SI parameters si (params' order; see grind_effect_params_si).
 * Effects act in the order they are registered.  GRIND_ERANGE (with a message) when
 * GRIND_LOOP_MAX_EFFECTS are in or their states do not fit GRIND_LOOP_STATE_DOUBLES;
 * GRIND_EINVAL when a parameter is not finite or the effect's own rules refuse them. */
GRIND_API int grind_loop_add_effect(grind_loop_model* lm, const grind_effect_desc* d,
                                    const double* si, char* err, size_t errsz);
/* The loop's data at the start: counters and wheel angle zero, every effect's initial
 * state; also resets the structure (but not the process state, which has its own). */
GRIND_API void grind_loop_reset(const grind_loop_model* lm, grind_loop_data* ld);

/* Snapshots of the changing part: grind_loop_data and the structure's state (the process
 * state has its own, grind_checkpoint_write).  grind_loop_save_bytes tells the size; save
 * and restore allocate nothing (real-time safe).  Restoring a snapshot and stepping on
 * gives the same numbers, bit for bit, as the run that took it.  restore returns
 * GRIND_EINVAL (and changes nothing) if the saved structure state is not finite. */
GRIND_API size_t grind_loop_save_bytes(const grind_loop_model* lm);
GRIND_API void grind_loop_save(const grind_loop_model* lm, const grind_loop_data* ld, void* buf);
GRIND_API int grind_loop_restore(const grind_loop_model* lm, grind_loop_data* ld, const void* buf);

/* The halves of a closed-loop step, for a split co-simulation (neither needs a process
 * state): begin runs the effects' sees and force hooks and adds the structure's known
 * response, giving what the process is to see at the commanded pose; end takes the
 * process's unfiltered output of the step (the force on the wheel and the load), runs the
 * effects' after hooks and advances the structure.  0, or GRIND_ENUMERIC when the
 * structure's advance failed or its displacement left diverge_limit_m. */
GRIND_API void grind_loop_begin(const grind_loop_model* lm, grind_loop_data* ld,
                                const grind_pose* cmd, grind_seen* seen);
GRIND_API int grind_loop_end(const grind_loop_model* lm, grind_loop_data* ld,
                             const grind_output* process_raw);

/* One whole closed-loop step in one process: begin, the process step
 * (grind_step_scaled with the compliance and energy scale begin gave), end.  Returns 0; GRIND_ENUMERIC when the process refused the
 * pose or end failed: the run must stop. */
GRIND_API int grind_loop_step(const grind_loop_model* lm, grind_loop_data* ld,
                              grind_state* s, const grind_pose* cmd);

/* One recorded row (GRIND_REC_NCOLS doubles) of the step just ended: time t_s, the
 * commanded pose, the filtered and raw process outputs, the structure's displacement.
 * The offline loop and the dynamics daemon write their records with it. */
GRIND_API void grind_loop_record_row(const grind_loop_data* ld, double t_s,
                                     const grind_output* out, const grind_output* raw,
                                     double* row);

/* Runs pass steps k0..k1 through the loop, recording GRIND_REC_NCOLS doubles per step in
 * rec (may be NULL; see grind_pass_run).  Returns the steps taken or a negative code. */
GRIND_API int64_t grind_loop_run_pass(const grind_loop_model* lm, grind_loop_data* ld,
                                      grind_state* s, const grind_pass* pass, int64_t k0,
                                      int64_t k1, double t0_s, double* rec);

/* sizeof the loop's structs, for bindings. */
GRIND_API size_t grind_sizeof_loop_model(void);
GRIND_API size_t grind_sizeof_loop_data(void);

#ifdef __cplusplus
}
#endif
#endif /* GRIND_LOOP_H */
