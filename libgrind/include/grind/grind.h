/*
 * grind.h -- the public API of libgrind, a time-domain surface grinding model.
 *
 * libgrind implements the z-buffer grinding model of "A Time-Domain Surface Grinding Model
 * for Dynamic Simulation" (the paper; docs/model.md reads it). A disc wheel engages a z-buffer
 * workpiece step by step; the volume it removes gives the material removal rate (eqs. 2, 6),
 * and through a specific energy that depends on the equivalent chip thickness (eqs. 3-5)
 * the normal and tangential forces (eq. 1), projected with the contact angle (eq. 7),
 * reduced by the contact stiffness (eqs. 8-10) and smoothed by a first-order output filter
 * whose time constant satisfies eq. 11.
 *
 * Conventions (see docs/model.md for the derivations):
 *   - Everything is SI: m, s, N, kg, rad, J.  Shop units live only in the tools.
 *   - Machine axes: X traverse (along the wheel axis), Y table feed, Z infeed (up).
 *   - A constant model (grind_model, made once from a grind_config) and a mutable state
 *     (grind_state: z-buffer, scratch, filter, outputs, counters), as in MuJoCo.  All memory
 *     is allocated by grind_state_make; grind_step never calls the allocator.
 *   - Errors: functions return 0 or a negative GRIND_E* code (grind_strerror); makers also
 *     fill a caller's message buffer naming the offending field.  Numerical trouble inside
 *     the step is counted in state->warnings[], never silent.
 */
#ifndef GRIND_GRIND_H
#define GRIND_GRIND_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#if defined(_WIN32)
#define GRIND_API
#elif defined(GRIND_BUILDING)
#define GRIND_API __attribute__((visibility("default")))
#else
#define GRIND_API
#endif

#define GRIND_VERSION_MAJOR 0
#define GRIND_VERSION_MINOR 1
#define GRIND_VERSION_PATCH 0

/* ------------------------------------------------------------------------------------ */
/* Errors                                                                                */
/* ------------------------------------------------------------------------------------ */

enum grind_error {
  GRIND_OK = 0,
  GRIND_EINVAL = -1,    /* an argument or configuration value is out of its allowed range */
  GRIND_ENOMEM = -2,    /* allocation failed, or the grid is larger than the memory cap */
  GRIND_ERANGE = -3,    /* a pose or step index is outside what the model covers */
  GRIND_ENUMERIC = -4,  /* a non-finite value appeared in the step; the step was not applied */
  GRIND_EIO = -5,       /* a file could not be written or read, or is not a valid checkpoint */
};

/* A static English description of a grind_error code ("unknown error" for others). */
GRIND_API const char* grind_strerror(int code);

/* ------------------------------------------------------------------------------------ */
/* Configuration (SI).  Filled by the caller, validated by grind_model_make.               */
/* ------------------------------------------------------------------------------------ */

typedef struct grind_config {
  /* Wheel (a perfect disc, paper §2). */
  double wheel_diameter_m;        /* > 0 */
  double wheel_width_m;           /* > 0, <= workpiece_width_m */
  int wheel_spin;                 /* +1: the wheel's lowest point moves towards +Y; -1: -Y */

  /* Workpiece z-buffer (paper §2.2, Fig. 1): nx = width/dx columns along X, ny = length/dy
   * rows along Y; every segment starts at height 0 (the reference plane is the top face). */
  double workpiece_length_m;      /* along Y (feed), > 0 */
  double workpiece_width_m;       /* along X (traverse), > 0 */
  double dx_m;                    /* traverse resolution, > 0 */
  double dy_m;                    /* feed resolution, > 0 */
  double max_grid_bytes;          /* refuse grids whose heights need more; 0: half of RAM */

  /* Force model (eqs. 1-5, 13).  K is the paper's specific-energy constant: with the
   * equivalent chip thickness h in units of chip_thickness_ref_m, Ec = K (h/h_ref)^-n.
   * The paper's Table 2 uses mm, so h_ref = 1e-3 m and K = 25.99 J/mm^3 = 25.99e9 J/m^3. */
  double K_J_per_m3;              /* > 0 */
  double n;                       /* 0 <= n < 1 (eps = 1 - n > 0) */
  double mu;                      /* Fn/Ft, the force ratio of eq. 13 / Table 2, > 0 */
  double chip_thickness_ref_m;    /* > 0; 1e-3 for the paper's K */

  /* Contact stiffness (eqs. 8-10): the wheel's surface yields by Fn/kc.  INFINITY: rigid. */
  double contact_stiffness_N_per_m; /* > 0 or INFINITY */

  /* Time step and output filter (eq. 11).  filter_tau_s = 0 disables the filter; use
   * grind_filter_tau_eq11 to choose it from the table speed and the resonance to keep. */
  double dt_s;                    /* > 0 */
  double filter_tau_s;            /* >= 0 */
} grind_config;

/* Fills cfg with the paper's defaults (Table 2; wheel 400x57 mm; workpiece 260x210 mm;
 * dx = 1 mm, dy = 0.01 mm; dt = dy / (5 m/min); rigid contact; no filter). */
GRIND_API void grind_config_default(grind_config* cfg);

/* Eq. 11: the first-order output filter must remove the numerical excitation at the cell
 * passing frequency f_cell = Vw/dy without touching the machine dynamics up to f_keep.
 * Returns the time constant of a cut-off at the geometric mean sqrt(f_cell * f_keep) in
 * *tau_s and the ratio f_cell / f_keep in *ratio.  GRIND_EINVAL if any input is not
 * positive or if ratio < min_ratio ("much greater" in eq. 11; 10 is a sound choice). */
GRIND_API int grind_filter_tau_eq11(double table_speed_m_per_s, double dy_m,
                                    double keep_hz, double min_ratio,
                                    double* tau_s, double* ratio);

/* A first-order low-pass over a series, y[k] = alpha x[k] + (1 - alpha) y[k-1], from
 * *state (y[-1]; left at y[n-1] for the next block): the tools' view of the forces (the
 * paper's §4.2 low-pass, alpha = 1 - exp(-2 pi f dt)).  x and y may be the same array. */
GRIND_API void grind_lowpass1(const double* x, double* y, int64_t n, double alpha,
                              double* state);

/* Writes a table of doubles (nrows rows of ncols, row-major) to path as CSV text: the
 * header as given (with its newline), then a line per row, the values separated by
 * commas, column c as %.{digits}g (nan, inf, -inf as Python prints them) or, where
 * integer[c] is non-zero, as its integer part (integer may be NULL: none).  GRIND_OK, or
 * GRIND_EIO (GRIND_EINVAL, GRIND_ENOMEM) with a message in err naming path and the cause
 * (a full disk is found at the latest when the file is closed). */
GRIND_API int grind_table_write_csv(const char* path, const char* header, const double* rows,
                                    int64_t nrows, int ncols, const unsigned char* integer,
                                    int digits, char* err, size_t errsz);

/* ------------------------------------------------------------------------------------ */
/* Model (constant during a run)                                                         */
/* ------------------------------------------------------------------------------------ */

typedef struct grind_model {
  grind_config cfg;     /* the validated configuration, as given */
  int nx;               /* z-buffer columns along X (traverse) */
  int ny;               /* z-buffer rows along Y (feed) */
  double radius_m;      /* wheel radius */
  int wheel_cols;       /* columns whose centres lie under the wheel: round(width/dx) */
  int max_rows;         /* scratch rows: the wheel's whole diameter in rows, plus two */
  double eps;           /* 1 - n, the exponent of eq. 13 */
  double ec_scale;      /* K * h_ref^n: Ec = ec_scale * h^-n */
  double contact_compliance_m_per_N; /* 1/kc (0 when rigid) */
  double filter_alpha;  /* 1 - exp(-dt/tau): exact discretisation of the low-pass; 1 = off */
} grind_model;

/* Validates cfg and fills *m.  On error returns a negative code and writes into err a
 * message naming the field, its value and what is allowed. */
GRIND_API int grind_model_make(const grind_config* cfg, grind_model* m, char* err,
                               size_t errsz);

/* ------------------------------------------------------------------------------------ */
/* State (everything that changes)                                                       */
/* ------------------------------------------------------------------------------------ */

/* Wheel-workpiece relative position, the model's input (paper §2): the wheel's left face
 * X, the Y of its lowest point and the Z of its lowest point, all in the workpiece frame
 * (origin at a corner of the top face, Z up, so a cut of depth a has z = -a), and the
 * wheel's angular speed. */
typedef struct grind_pose {
  double x_m;
  double y_m;
  double z_m;
  double omega_rad_per_s;
} grind_pose;

/* One step's outputs. */
typedef struct grind_output {
  double fn_N;            /* process frame: sum of local normal forces (eq. 1), >= 0 */
  double ft_N;            /* process frame: sum of local tangential forces, Fn/mu */
  double fx_N;            /* machine frame (eq. 7): force of the workpiece on the wheel */
  double fy_N;
  double fz_N;
  double torque_Nm;       /* spindle load torque: Ft * R */
  double mrr_m3_per_s;    /* eq. 2: volume removed in the step / dt */
  double contact_deflection_m; /* eq. 9: how far the contact yielded (0 when rigid) */
  double engaged_cells;   /* segments shortened in the step */
} grind_output;

/* grind_output as an array (messages, records): the index of each member, in the
 * struct's order, and the copies both ways. */
enum grind_output_index {
  GRIND_OUT_FN = 0, GRIND_OUT_FT, GRIND_OUT_FX, GRIND_OUT_FY, GRIND_OUT_FZ,
  GRIND_OUT_TORQUE, GRIND_OUT_MRR, GRIND_OUT_DEFLECTION, GRIND_OUT_CELLS,
  GRIND_OUT_N
};
GRIND_API void grind_output_to_array(const grind_output* o, double v[GRIND_OUT_N]);
GRIND_API void grind_output_from_array(const double v[GRIND_OUT_N], grind_output* o);

enum grind_warning {
  GRIND_WARN_CONTACT_NOCONV = 0, /* the contact-stiffness solve stopped before converging */
  GRIND_WARN_NONFINITE,          /* a pose or force was not finite; the step was skipped */
  GRIND_WARN_COUNT
};

typedef struct grind_state {
  /* Z-buffer: heights of the segment tops relative to z_datum_m, column-major
   * ([nx][ny], z[ix*ny + iy]) so that the rows under the wheel are contiguous in memory
   * and the cut of one column is one vectorisable loop.  Single precision relative to a
   * datum keeps sub-nanometre resolution (|z| < 1 mm gives an ulp < 1e-10 m). */
  float* z;
  double z_datum_m;       /* absolute height of the z = 0 level */
  double z_top_m;         /* absolute upper bound of every segment height (heights only fall) */

  /* Scratch, sized for max_rows rows: wheel height per row relative to the datum, and the
   * eq. 7 projection weights of each row (sin and cos of the contact angle). */
  float* wheel_z;         /* [max_rows] */
  float* w_sin;           /* [max_rows] */
  float* w_cos;           /* [max_rows] */
  double* strip_dv;       /* [nx] volume removed per column in the step, m^3 */
  double* strip_sin;      /* [nx] sum of removed height x sin(beta) per column */
  double* strip_cos;      /* [nx] sum of removed height x cos(beta) per column */
  double* strip_cells;    /* [nx] segments shortened per column */

  grind_output raw;       /* this step, before the output filter */
  grind_output out;       /* this step, after the output filter (eq. 11) */

  /* What the previous step left, so that the next can skip work it cannot need: the
   * trailing rows behind the wheel's lowest point (already cut to the previous wheel
   * profile, which the current one does not undercut unless the wheel went down) and a
   * warm start for the contact solve.  trail_valid is 0 after make, reset, set_heights and
   * whenever X or the direction of travel changes. */
  int trail_valid;
  int prev_dir;           /* sign of the previous step's Y travel */
  double prev_x_m, prev_y_m, prev_zeff_m; /* previous pose; zeff includes the lift */
  double prev_lift_m;
  double prev2_lift_m;    /* the lift of the step before that: the warm start's trend */

  int64_t step;           /* steps taken since make or reset */
  int64_t cells_swept;    /* segments visited by the cut and measuring loops (benchmarks) */
  double removed_m3;      /* volume removed since make or reset */
  int64_t warnings[GRIND_WARN_COUNT];

  /* Scratch of the contact solve: the heights its speculative cut overwrote, column by
   * column ([max_rows x wheel_cols]), so that the cut can be taken back (step.c). */
  float* cut_undo;
} grind_state;

/* Allocates a state for m with a flat z-buffer at height 0.  NULL (and a message in err)
 * when memory is short. */
GRIND_API grind_state* grind_state_make(const grind_model* m, char* err, size_t errsz);
GRIND_API void grind_state_free(grind_state* s);
/* Flat workpiece again, filters and counters cleared; allocates nothing. */
GRIND_API void grind_state_reset(const grind_model* m, grind_state* s);
/* Copies the changing parts of src into dst (both made for m): a checkpoint. */
GRIND_API void grind_state_copy(const grind_model* m, grind_state* dst, const grind_state* src);

/* Checkpoints: the changing part of a state (what grind_state_copy copies: the z-buffer,
 * its datum, the filter and warm-start memory, the counters) in a file, so that a run can
 * resume on the same surface after its process died (grind-processd --resume).  Resuming
 * from a checkpoint and stepping on gives the same numbers, bit for bit, as the run that
 * wrote it.  The caller's position (the step and stroke to resume at) and a tag (the run
 * configuration's hash) travel in the header.  Format (native byte order, marked; all
 * little-endian on the machines we ship for): a 128-byte header (magic "GRINDCKP",
 * version, byte-order mark, nx, ny, dx, dy, the info), the scalars, nx*ny float heights,
 * and a 64-bit FNV-1a checksum of everything before it. */
typedef struct grind_checkpoint_info {
  int64_t step;        /* the caller's: e.g. the global step the run resumes at */
  int32_t pass_index;  /* the caller's: e.g. the stroke the run resumes at */
  int32_t reserved;
  uint64_t tag;        /* the caller's: e.g. the run configuration's hash */
} grind_checkpoint_info;

/* Writes s to path atomically (path.tmp, fsync, rename: an existing checkpoint survives a
 * failed or interrupted write).  Allocates nothing and uses only POSIX file calls, so a
 * forked child may call it.  GRIND_EIO with a message naming the file on failure. */
GRIND_API int grind_checkpoint_write(const grind_model* m, const grind_state* s,
                                     const grind_checkpoint_info* info, const char* path,
                                     char* err, size_t errsz);
/* Reads a checkpoint into s (made for m) and its header into *info (may be NULL).  The
 * file must be complete, uncorrupted (checksum), finite and made for the same grid (nx,
 * ny, dx, dy); otherwise GRIND_EIO (GRIND_ENOMEM) with a message naming the file and what
 * is wrong, and s is unchanged. */
GRIND_API int grind_checkpoint_read(const grind_model* m, grind_state* s,
                                    grind_checkpoint_info* info, const char* path,
                                    char* err, size_t errsz);

/* Moves the datum to new_datum_m, rewriting the heights relative to it, so that the
 * heights near the wheel stay small (keeps single precision sharp over deep programmes). */
GRIND_API void grind_zbuffer_rebase(const grind_model* m, grind_state* s, double new_datum_m);
/* Absolute height of segment (ix, iy). */
GRIND_API double grind_zbuffer_height(const grind_model* m, const grind_state* s, int ix,
                                      int iy);
/* Writes every absolute segment height into dst ([nx][ny], column-major like s->z). */
GRIND_API void grind_zbuffer_heights(const grind_model* m, const grind_state* s, double* dst);
/* Sets every absolute segment height from src ([nx][ny], column-major), e.g. a surface
 * left by an earlier operation; z_top_m becomes the highest of them.  Allocates nothing. */
GRIND_API void grind_zbuffer_set_heights(const grind_model* m, grind_state* s,
                                         const double* src);
/* Volume (m^3) between the reference plane z = 0 and the current surface, summed. */
GRIND_API double grind_zbuffer_removed_volume(const grind_model* m, const grind_state* s);

/* ------------------------------------------------------------------------------------ */
/* The step                                                                              */
/* ------------------------------------------------------------------------------------ */

/* Advances the process by one time step dt at pose p: cuts the z-buffer to the wheel,
 * computes the forces, filters the outputs into s->out (s->raw holds them unfiltered).
 * Allocates nothing.  Returns 0, or GRIND_ENUMERIC (the step is skipped and counted) when
 * the pose is not finite or omega is not positive. */
GRIND_API int grind_step(const grind_model* m, grind_state* s, const grind_pose* p);

/* As grind_step, with an extra compliance in the normal direction in series with the
 * contact stiffness (m/N): the wheel's lowest point yields by (1/kc + c) * Fn within the
 * step, solved implicitly.  This is how a machine's direct (residual) compliance enters
 * without the one-step delay that makes an explicit coupling diverge. */
GRIND_API int grind_step_compliant(const grind_model* m, grind_state* s,
                                   const grind_pose* p, double extra_compliance_m_per_N);

/* As grind_step_compliant, with the specific energy Ec of eqs. 1, 3, 5 multiplied by
 * energy_scale for the step (the grit noise of the closed loop's effects): Fn, Ft, the
 * torque and so the power scale with it, and the contact solve uses the scaled force.
 * energy_scale = 1 gives grind_step_compliant's numbers bit for bit.  GRIND_ENUMERIC
 * (skipped and counted, as a bad pose) when energy_scale is negative or not finite. */
GRIND_API int grind_step_scaled(const grind_model* m, grind_state* s, const grind_pose* p,
                                double extra_compliance_m_per_N, double energy_scale);

/* ------------------------------------------------------------------------------------ */
/* Pass programme (offline kinematics of a rigid machine)                                */
/* ------------------------------------------------------------------------------------ */

/* One table stroke along Y at constant speed with the wheel's lowest point at z_m and its
 * left face at x_m.  The stroke starts and ends clear of the workpiece (the overrun is the
 * wheel's half-chord at the pass depth plus two rows), so a pass always begins and ends
 * with zero force. */
typedef struct grind_pass {
  double x_m;
  double z_m;
  double table_speed_m_per_s; /* > 0 */
  double omega_rad_per_s;     /* > 0 */
  int direction;              /* +1: the wheel moves towards +Y over the workpiece; -1 */
} grind_pass;

/* Number of steps of the stroke, and its first Y.  A stroke of more than
 * GRIND_PASS_MAX_STEPS steps (1e12: 3 years at 10 kHz) is refused by the programme
 * (grind_programme_source_make); grind_pass_steps clamps to that number. */
#define GRIND_PASS_MAX_STEPS 1e12
GRIND_API int64_t grind_pass_steps(const grind_model* m, const grind_pass* pass);
GRIND_API double grind_pass_y_start(const grind_model* m, const grind_pass* pass);
/* The pose of the pass at step k (0 <= k < grind_pass_steps), computed from k (not
 * accumulated), so that every mode that follows the same pass gets the same poses. */
GRIND_API void grind_pass_pose(const grind_model* m, const grind_pass* pass, int64_t k,
                               grind_pose* p);

/* Columns of a recorded row, in order (see grind_pass_run). */
enum grind_record_col {
  GRIND_REC_T = 0, GRIND_REC_Y, GRIND_REC_Z,
  GRIND_REC_FN, GRIND_REC_FT, GRIND_REC_FX, GRIND_REC_FY, GRIND_REC_FZ,
  GRIND_REC_TORQUE, GRIND_REC_MRR, GRIND_REC_CELLS, GRIND_REC_DEFLECTION,
  GRIND_REC_FN_RAW, GRIND_REC_FT_RAW,
  GRIND_REC_DISP_Y, GRIND_REC_DISP_Z, /* structural displacement (grind_loop); 0 if rigid */
  GRIND_REC_NCOLS
};

/* Steps the pass from step k0 to k1 (exclusive) and writes one row of GRIND_REC_NCOLS
 * doubles per step into rec (row-major, time = t0_s + k*dt).  Returns the number of
 * steps taken, or a negative code at the first failing step. */
GRIND_API int64_t grind_pass_run(const grind_model* m, grind_state* s,
                                 const grind_pass* pass, int64_t k0, int64_t k1,
                                 double t0_s, double* rec);

/* sizeof of the public structs, so that bindings can check their mirrors. */
GRIND_API size_t grind_sizeof_config(void);
GRIND_API size_t grind_sizeof_model(void);
GRIND_API size_t grind_sizeof_state(void);
/* GRIND_REC_NCOLS, for bindings that size record buffers. */
GRIND_API size_t grind_record_ncols(void);

#ifdef __cplusplus
}
#endif
#endif /* GRIND_GRIND_H */
