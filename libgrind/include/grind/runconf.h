/*
 * runconf.h -- the run configuration ("run.conf"), the one description of a run: one
 * parser, for the daemons (C) and the tools (Python, through ctypes).
 *
 * The Python front end writes it from the validated TOML (grindtools/plan.py); ./grind
 * sim hands it to the library in process, both daemons read it, and ./grind identify
 * reads the one kept beside an LCM log.  Parsing
 * it in one place means a file means the same thing to each of them, and is refused by
 * each of them with the same message.
 *
 * Format: text, one "key = value" a line (blanks around both trimmed; the value is the
 * rest of the line, '=' included), blank lines and lines starting with '#' ignored, lines
 * split on '\n' ('\r' before it dropped).  A line without '=', with an empty key or a NUL
 * byte is refused with the file and line.  Doubles are C99 hexadecimal floats (Python's
 * float.hex()) so that every value arrives bit for bit; decimal, inf and nan are read by
 * strtod too (whether they are allowed is the key's business).  Keys may repeat (pass,
 * mode, effect): they are kept in file order.  Keys that name one value (cfg.*, machine.*,
 * dense.*, sparse.*) must not repeat.
 *
 * Keys (SI):
 *   cfg.<grind_config field>   one number each; absent ones keep grind_config_default
 *   pass = x_m z_m table_speed_m_per_s omega_rad_per_s direction     (one a stroke)
 *   return.time_s = T            the return between strokes (grind_return, source.h): T s
 *                                (>= 0; absent or 0: none) from the end of a stroke to the
 *                                start of the next, the wheel lifted to
 *   return.clear_z_m = Z         (> 0, required with T > 0) while the table goes back
 *   machine.kind = none | modal | dense | sparse   (absent: none, a rigid machine)
 *   machine.method = 0..3 (enum grind_dyn_method), machine.diverge_limit_m, machine.D (4)
 *   mode = body kind f_hz zeta mass_kg dir_y dir_z R_yy R_yz R_zy R_zz   (modal; repeats)
 *   dense.n, dense.A (n*n), dense.B (2n), dense.C (2n)                    (row-major)
 *   sparse.n, sparse.nnz, sparse.rowptr (n+1), sparse.colind (nnz), sparse.values (nnz),
 *   sparse.B (2n), sparse.C (2n)                                  (A in CSR, see dynamics.h)
 *   effect = NAME KEY=VALUE ...   one an enabled effect, in the order they act (grind/effect.h)
 *   pose = x_m y_m z_m omega_rad_per_s   (one a step: a table of setpoints instead of passes)
 *   source.datum_z_m             the table's z-buffer datum (default 0)
 *   checkpoint.every_steps = N   checkpoints every N steps as well as at segment starts
 *   initial_heights = FILE       read by grind-processd itself
 *
 * Errors: every function returns 0 (or a count) or a negative GRIND_E* code; those with
 * an err buffer write a message naming the file:line, the key, the value and what is
 * allowed.  Nothing here runs in a step.
 */
#ifndef GRIND_RUNCONF_H
#define GRIND_RUNCONF_H

#include <stddef.h>
#include <stdint.h>

#include "grind/dynamics.h"
#include "grind/grind.h"
#include "grind/loop.h"
#include "grind/source.h"

#ifdef __cplusplus
extern "C" {
#endif

/* One "key = value" line; key and value point into the configuration's copy of the text. */
typedef struct grind_runconf_kv {
  const char* key;
  const char* value;
  int line;             /* 1-based line number in the file */
} grind_runconf_kv;

typedef struct grind_runconf {
  char path[4096];      /* the file's path, or parse's name: what messages call the file */
  grind_runconf_kv* kv; /* [n], in file order */
  int n;
  char* text;           /* the bytes, NUL-terminated per line (keys and values point into it) */
  uint64_t hash;        /* FNV-1a (64 bit) of the bytes as given: run_control_t.config_hash */
} grind_runconf;

/* Reads the file at path into *c (which needs no initialising).  GRIND_EIO when it cannot
 * be read, GRIND_EINVAL for a bad line or a file over 1 GiB, GRIND_ENOMEM; on error *c
 * holds nothing to free.  The same parser as grind_runconf_parse. */
GRIND_API int grind_runconf_read(grind_runconf* c, const char* path, char* err,
                                 size_t errsz);
/* Parses len bytes of text (from memory; NUL bytes are refused) into *c; messages call it
 * name (NULL: "(text)").  The hash is that of the len bytes, as read() gives for a file
 * holding them. */
GRIND_API int grind_runconf_parse(grind_runconf* c, const char* text, size_t len,
                                  const char* name, char* err, size_t errsz);
/* Frees what read or parse allocated; *c is left empty (safe to call twice). */
GRIND_API void grind_runconf_free(grind_runconf* c);

/* For bindings that keep it opaque: a zeroed configuration on the heap (NULL when memory
 * is short), and its release (contents too; NULL is ignored). */
GRIND_API grind_runconf* grind_runconf_new(void);
GRIND_API void grind_runconf_delete(grind_runconf* c);

/* The value of the first line with key (NULL if none); the i-th (from 0) with _nth; how
 * many lines have it. */
GRIND_API const char* grind_runconf_get(const grind_runconf* c, const char* key);
GRIND_API const grind_runconf_kv* grind_runconf_nth(const grind_runconf* c, const char* key,
                                                    int i);
GRIND_API int grind_runconf_count(const grind_runconf* c, const char* key);
GRIND_API uint64_t grind_runconf_hash(const grind_runconf* c);

/* Exactly n finite doubles separated by blanks: 0, or GRIND_EINVAL when s is NULL or holds
 * fewer, more, bad or non-finite ones. */
GRIND_API int grind_runconf_doubles(const char* s, double* v, int n);
/* Up to max doubles (inf and nan included): how many, or GRIND_EINVAL for a bad token or
 * more than max. */
GRIND_API int grind_runconf_double_list(const char* s, double* v, int max);

/* The configuration of the cfg.* keys (the others keep grind_config_default): each one
 * finite number (cfg.contact_stiffness_N_per_m may be inf), cfg.wheel_spin 1 or -1, no
 * key twice, no cfg.* key that is not a grind_config field.  Not validated as a whole:
 * for the numbers as the file has them (a log's run.conf read on another machine). */
GRIND_API int grind_runconf_config(const grind_runconf* c, grind_config* cfg, char* err,
                                   size_t errsz);
/* grind_runconf_config, then grind_model_make: the model the daemons run (its refusals
 * said as the file's key, at its line). */
GRIND_API int grind_runconf_model(const grind_runconf* c, grind_model* m, char* err,
                                  size_t errsz);

/* The programme: one grind_pass per "pass" line, in order, into a malloc'd array (*passes,
 * free() it; *n of them).  At least one; speed > 0, omega > 0, direction 1 or -1. */
GRIND_API int grind_runconf_passes(const grind_runconf* c, grind_pass** passes, int* n,
                                   char* err, size_t errsz);

/* The return between strokes (return.time_s, return.clear_z_m): {0, 0} when absent; each
 * one finite number, time_s >= 0, clear_z_m > 0 and given when time_s > 0, no other
 * return.* key.  What depends on the passes (grind_return_check) is checked by
 * grind_runconf_source_make. */
GRIND_API int grind_runconf_return(const grind_runconf* c, grind_return* r, char* err,
                                   size_t errsz);

/* The machine's structure (machine.*, mode, dense.*, sparse.*), made with grind_dyn_make
 * for the model's dt: *dyn (grind_dyn_free it), NULL when machine.kind is none or absent;
 * *diverge_limit_m the loop's divergence limit (machine.diverge_limit_m, default 1 mm,
 * read only with a structure).  On error *dyn is NULL. */
GRIND_API int grind_runconf_structure(const grind_runconf* c, const grind_model* m,
                                      grind_dyn** dyn, double* diverge_limit_m, char* err,
                                      size_t errsz);

/* The closed loop's constant part: grind_loop_model_init, every "effect" line
 * (grind_effect_parse) registered in file order, then the structure the file describes
 * (as grind_runconf_structure reads it) made through grind_loop_make_structure, so that
 * the effects' structure hooks (an extra mode) change it first: *dyn, grind_dyn_free it;
 * and its divergence limit.  A hook's refusal is said at its effect line.  On error *dyn
 * is NULL. */
GRIND_API int grind_runconf_loop(const grind_runconf* c, const grind_model* m,
                                 grind_loop_model* lm, grind_dyn** dyn, char* err,
                                 size_t errsz);

/* The setpoint source (grind/source.h) the file describes: a table when it has "pose"
 * lines, else the programme of its "pass" lines with the return between them
 * (grind_runconf_return; refused with "pose" lines).  src is ready to use until
 * grind_runconf_source_free. */
typedef struct grind_runconf_source {
  grind_source src;
  grind_programme_source programme;
  grind_table_source table;
  grind_pose* poses;            /* the table's, owned */
} grind_runconf_source;
GRIND_API int grind_runconf_source_make(const grind_runconf* c, const grind_model* m,
                                        grind_runconf_source* out, char* err, size_t errsz);
GRIND_API void grind_runconf_source_free(grind_runconf_source* s);

/* checkpoint.every_steps (default 0: checkpoints at segment starts only): both daemons
 * keep their restart points by this one rule. */
GRIND_API int grind_runconf_checkpoint_every(const grind_runconf* c, int64_t* every,
                                             char* err, size_t errsz);

/* sizeof(grind_runconf_kv), for bindings that mirror it; sizeof(grind_runconf_source),
 * for bindings that keep it opaque (its first member is the grind_source). */
GRIND_API size_t grind_sizeof_runconf_kv(void);
GRIND_API size_t grind_sizeof_runconf_source(void);

#ifdef __cplusplus
}
#endif
#endif /* GRIND_RUNCONF_H */
