/*
 * effect.h -- optional model effects as registered descriptors.
 *
 * An effect is a physical term the paper's closed loop (grind/loop.h) does not have by
 * itself: wheel unbalance and run-out (paper §4.2), the feed drives, thermal growth ...
 * Each is one constant descriptor (grind_effect_desc) in one C file of
 * libgrind/src/effects/: its name, its parameters (config key with the shop unit in it,
 * unit, factor to SI, allowed range, default), the size of its changing state, and its
 * hooks.  The library lists every descriptor it was built with (grind_effect_count /
 * grind_effect_at, in the order the loop applies them); the configuration schema, the
 * shipped defaults, the daemons' run configuration and the Python binding are all derived
 * from that list, so adding an effect is one new file in libgrind/src/effects/ (the build
 * finds it) plus its test.
 *
 * What an effect can do at a step (all hooks optional, none may allocate, all must be
 * deterministic: the co-simulation reproduces the offline run bit for bit):
 *   sees   before the process step: change what the process sees -- the pose (run-out,
 *          thermal growth, the drives' following error), the wheel speed (spindle droop),
 *          the compliance in series with the contact (solved implicitly in the step) and
 *          the scale of the specific energy Ec of eqs. 1, 3, 5 (grit noise);
 *   force  before the process step: add a force on the structure (unbalance);
 *   after  after the process step: receive its load (forces, torque, power, removed
 *          volume) and update the effect's state (thermal growth, wheel wear, droop);
 *   reset  the initial state (NULL: all zeros).
 * And once, before any step, when the loop's structure is made (grind_loop_make_structure,
 * which grind_runconf_loop calls):
 *   structure  change the machine's structure specification before grind_dyn_make
 *          realises it (an extra structural mode): the loop's step never sees the hook,
 *          only the structure it made.
 * An effect's parameters are constant (SI, in the order of its params); its state lives
 * in the loop's changing data (grind_loop_data), so it is saved, restored and reset with
 * the loop without any hook of its own.
 */
#ifndef GRIND_EFFECT_H
#define GRIND_EFFECT_H

#include "grind/dynamics.h"
#include "grind/grind.h"

#ifdef __cplusplus
extern "C" {
#endif

#define GRIND_EFFECT_MAX_PARAMS 8
/* Modes a structure hook may append to a modal machine (see grind_effect_desc.structure). */
#define GRIND_EFFECT_STRUCTURE_MODES 4

/* One parameter: the configuration key (shop unit in its name, as every key is), its
 * unit, the factor that makes it SI, its allowed range and default in the key's unit. */
typedef struct grind_effect_param {
  const char* key;              /* e.g. "eccentricity_um" */
  const char* unit;             /* e.g. "um" */
  double to_si;                 /* SI value = key value * to_si */
  double lo, hi;                /* allowed range (key unit) */
  int lo_open, hi_open;         /* 1: the bound itself is not allowed */
  double dflt;                  /* default (key unit) */
  const char* help;             /* one line */
  const char* choices;          /* "a|b|...": the key names one of these, its value is the
                                 * index (lo 0, hi n - 1, whole); NULL: a number */
} grind_effect_param;

/* What an effect sees of the step it takes part in. */
typedef struct grind_effect_ctx {
  const grind_model* model;
  int64_t step;                 /* loop steps since the start */
  double t_s;                   /* time at the start of the step */
  double wheel_angle_rad;       /* wheel angle at the start of the step */
  const grind_pose* cmd;        /* the commanded pose (setpoints) of the step */
  const grind_pose* seen;       /* the pose the process sees, as far as the effects before
                                 * this one made it (after the step: the one it cut at);
                                 * its wheel speed is the actual one (spindle droop) */
} grind_effect_ctx;

/* What the process is to see at a step: the sees hooks change it in turn. */
typedef struct grind_seen {
  grind_pose pose;              /* wheel pose and wheel speed for the process */
  double compliance_m_per_N;    /* normal compliance in series with the contact */
  double energy_scale;          /* factor on the specific energy Ec (eqs. 1, 3, 5), hence on
                                 * Fn, Ft, the torque and the power (grind_step_scaled);
                                 * 1 unless a sees hook multiplies it; >= 0 */
} grind_seen;

/* The process's load at a step, given to the after hooks. */
typedef struct grind_load {
  const grind_output* raw;      /* the step's unfiltered outputs (forces, torque, MRR) */
  const grind_pose* seen;       /* the pose the process cut at */
  double power_W;               /* grinding power: torque * wheel speed (eq. 1's Ft R omega) */
  double removed_m3;            /* volume removed in the step: MRR * dt (eq. 2) */
  double dt_s;
} grind_load;

typedef struct grind_effect_desc {
  const char* name;             /* [effects.NAME] in the configuration */
  const char* summary;          /* one line */
  int order;                    /* application order: lower first (axes 10, wheel 20,
                                 * workpiece 30, contact and process 40, structure 50);
                                 * ties by name */
  int nparams;
  const grind_effect_param* params;
  size_t state_bytes;           /* changing state, 0 for none (at most the loop's room) */
  /* Cross-parameter rules (SI values); NULL when each range says all.  0 or GRIND_EINVAL
   * with a message naming the keys. */
  int (*check)(const double* p, char* err, size_t errsz);
  void (*reset)(const double* p, void* st);
  void (*sees)(const double* p, void* st, const grind_effect_ctx* c, grind_seen* s);
  void (*force)(const double* p, void* st, const grind_effect_ctx* c, double u[2]);
  void (*after)(const double* p, void* st, const grind_effect_ctx* c, const grind_load* l);
  /* Once, when the loop's structure is made (grind_loop_make_structure; not in the step,
   * so it may compute freely, but it must not keep pointers).  spec is the machine's
   * specification as the effects before this one left it, NULL for a rigid machine (no
   * structure: the hook can only accept it, returning 0, or refuse).  For a modal spec,
   * spec->modes is room (writable; spec->nmodes in use) and room_n its capacity, at
   * least GRIND_EFFECT_STRUCTURE_MODES more than spec->nmodes: the hook may change those
   * modes and spec->D, and append modes (raising spec->nmodes).  For a dense or sparse
   * spec the matrices are the caller's (read only), room is NULL and room_n 0: the hook
   * may change spec->D, or refuse.  0, or GRIND_EINVAL with a message naming
   * effects.NAME.KEY, the value and what is allowed. */
  int (*structure)(const double* p, grind_dyn_spec* spec, grind_dyn_mode* room, int room_n,
                   char* err, size_t errsz);
} grind_effect_desc;

/* The effects this library was built with, in application order (i < count). */
GRIND_API int grind_effect_count(void);
GRIND_API const grind_effect_desc* grind_effect_at(int i);
/* The effect called name, NULL when there is none. */
GRIND_API const grind_effect_desc* grind_effect_find(const char* name);

/* Checks key values (in the keys' units, params' order) against the descriptor's ranges
 * and rules and converts them to SI into si.  GRIND_EINVAL with a message naming
 * effects.NAME.KEY, the value and what is allowed. */
GRIND_API int grind_effect_params_si(const grind_effect_desc* d, const double* key_values,
                                     double* si, char* err, size_t errsz);

/* Parses an effect as the run configuration writes it, "NAME KEY=VALUE ...": the keys of
 * the effect's params in the keys' units (decimal or C99 hexadecimal floats, which arrive
 * bit for bit; a key with choices also takes a choice's name), any order, a missing one
 * taking its default; checked and converted as
 * grind_effect_params_si does.  GRIND_EINVAL with a message naming the effect, the key
 * and what is allowed (unknown effect: the known ones; unknown key: the effect's keys). */
GRIND_API int grind_effect_parse(const char* text, const grind_effect_desc** d, double* si,
                                 char* err, size_t errsz);

/* sizeof the descriptor structs, for bindings that mirror them. */
GRIND_API size_t grind_sizeof_effect_desc(void);
GRIND_API size_t grind_sizeof_effect_param(void);

#ifdef __cplusplus
}
#endif
#endif /* GRIND_EFFECT_H */
