/*
 * bench_process.c -- how fast the process core steps, on the paper's reference grid.
 *
 * The project's goal is >= 10 simulated seconds per wall second on one core for the rigid
 * reference case: dx = 1 mm, dy = 0.01 mm, dt = dy/Vw, a = 0.01 mm, Vw = 5 m/min,
 * 1322 rpm, the full 57 mm wheel on the 260 x 210 mm workpiece (grind_config_default).
 * Every configuration runs side by side in one process on the same passes, in rounds (each
 * round runs every configuration once, then the compute probe of probe_cut.c), so that the
 * machine's drift falls on all of them; only the grind_step calls of whole passes are timed
 * (poses are computed beforehand, making and resetting states is not timed).  The table
 * reports the best of --repeat rounds; the ratios (contact / rigid, rigid / probe) are
 * formed within each round and their median is reported.
 *
 * Cell figures: "engaged" sums s->out.engaged_cells (segments actually shortened);
 * "visited" is the library's own count (s->cells_swept) of the segments its cut loops ran
 * over: the final cut and, with a finite contact stiffness, the measuring sweeps of the
 * implicit solve.  The probe counts the cells of its windows the same way.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>

#include "grind/grind.h"
#include "bench_util.h"
#include "probe_cut.h"

#ifndef GRIND_BENCH_BUILD
#define GRIND_BENCH_BUILD "unknown build"
#endif

/* One configuration of the table. */
typedef struct bench_case {
  const char* name;
  double contact_stiffness_N_per_m; /* INFINITY: rigid */
  double extra_compliance_m_per_N;  /* grind_step_compliant's series compliance; 0: none */
  double filter_keep_hz;            /* eq. 11 filter keeping this band; 0: no filter */
} bench_case;

/* What one configuration measured. */
typedef struct bench_result {
  double best_s, median_s;   /* wall time of all passes: best and median of the repeats */
  double sim_s;              /* simulated time of all passes */
  int64_t steps;             /* steps of all passes */
  double engaged, visited;   /* segments shortened / swept by every cut loop, all passes */
  double fn_mid;             /* Fn at the middle of the first pass (sanity) */
  double removed_m3;         /* volume removed by all passes (s->removed_m3, last run) */
  double zbuffer_bytes, state_bytes;
  int64_t warnings;
  int failed;
} bench_result;

/* A configuration made ready to run: model, state, the poses of every pass. */
typedef struct bench_run {
  grind_model m;
  grind_state* s;
  grind_pose* poses;
  int64_t* first;            /* poses of pass i: [first[i], first[i+1]) */
  double* wall;              /* wall time of each repeat */
} bench_run;

static int cmp_double(const void* a, const void* b) {
  double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
}

static double median_of(double* v, int n) {
  qsort(v, (size_t)n, sizeof *v, cmp_double);
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/* The pass programme: pass i at depth (i+1) a, alternating direction, wheel at x = 0. */
static grind_pass make_pass(int i, double a, double vw, double omega) {
  grind_pass p;
  memset(&p, 0, sizeof p);
  p.x_m = 0;
  p.z_m = -(double)(i + 1) * a;
  p.table_speed_m_per_s = vw;
  p.omega_rad_per_s = omega;
  p.direction = i % 2 == 0 ? 1 : -1;
  return p;
}

static const double bench_a = 1e-5, bench_vw = 5.0 / 60.0;
#define BENCH_OMEGA (2 * M_PI * 1322.0 / 60.0)

static void free_case(bench_run* br) {
  grind_state_free(br->s);
  free(br->poses);
  free(br->first);
  free(br->wall);
  memset(br, 0, sizeof *br);
}

static int make_case(const bench_case* bc, int repeat, int passes, bench_run* br,
                     bench_result* r) {
  memset(br, 0, sizeof *br);
  memset(r, 0, sizeof *r);
  grind_config cfg;
  grind_config_default(&cfg);
  cfg.dt_s = cfg.dy_m / bench_vw;
  cfg.contact_stiffness_N_per_m = bc->contact_stiffness_N_per_m;
  if (bc->filter_keep_hz > 0 && grind_filter_tau_eq11(bench_vw, cfg.dy_m, bc->filter_keep_hz,
                                                      10, &cfg.filter_tau_s, NULL)) {
    fprintf(stderr, "%s: eq. 11 refuses keeping %g Hz\n", bc->name, bc->filter_keep_hz);
    return -1;
  }
  char err[256] = "";
  if (grind_model_make(&cfg, &br->m, err, sizeof err) != GRIND_OK) {
    fprintf(stderr, "%s: %s\n", bc->name, err);
    return -1;
  }
  const grind_model* m = &br->m;
  br->s = grind_state_make(m, err, sizeof err);
  if (!br->s) {
    fprintf(stderr, "%s: %s\n", bc->name, err);
    return -1;
  }
  r->zbuffer_bytes = (double)m->nx * (double)m->ny * sizeof(float);
  r->state_bytes = r->zbuffer_bytes + (double)m->max_rows * (3 + m->wheel_cols) * sizeof(float) +
                   (double)m->nx * 4 * sizeof(double) + sizeof(grind_state);
  /* Poses of every pass, made before any timing. */
  int64_t total = 0;
  for (int i = 0; i < passes; i++) {
    grind_pass pass = make_pass(i, bench_a, bench_vw, BENCH_OMEGA);
    total += grind_pass_steps(m, &pass);
  }
  br->poses = malloc((size_t)total * sizeof *br->poses);
  br->first = malloc((size_t)(passes + 1) * sizeof *br->first);
  br->wall = calloc((size_t)repeat, sizeof *br->wall);
  if (!br->poses || !br->first || !br->wall) {
    fprintf(stderr, "%s: out of memory for %lld poses\n", bc->name, (long long)total);
    free_case(br);
    return -1;
  }
  br->first[0] = 0;
  for (int i = 0; i < passes; i++) {
    grind_pass pass = make_pass(i, bench_a, bench_vw, BENCH_OMEGA);
    const int64_t n = grind_pass_steps(m, &pass);
    for (int64_t k = 0; k < n; k++) grind_pass_pose(m, &pass, k, &br->poses[br->first[i] + k]);
    br->first[i + 1] = br->first[i] + n;
  }
  r->steps = total;
  r->sim_s = (double)total * cfg.dt_s;
  return 0;
}

/* One timed run of every pass on a reset state: its wall time goes to br->wall[rep]. */
static void run_once(const bench_case* bc, bench_run* br, int rep, int passes, double* pass_ms,
                     bench_result* r) {
  const grind_model* m = &br->m;
  grind_state* s = br->s;
  const double c = bc->extra_compliance_m_per_N;
  grind_state_reset(m, s);
  double engaged = 0;
  br->wall[rep] = 0;
  for (int i = 0; i < passes; i++) {
    double cells = 0;
    int bad = 0;
    const double t0 = now_s();
    if (c > 0) {
      for (int64_t k = br->first[i]; k < br->first[i + 1]; k++) {
        bad |= grind_step_compliant(m, s, &br->poses[k], c);
        cells += s->out.engaged_cells;
      }
    } else {
      for (int64_t k = br->first[i]; k < br->first[i + 1]; k++) {
        bad |= grind_step(m, s, &br->poses[k]);
        cells += s->out.engaged_cells;
      }
    }
    const double dt_wall = now_s() - t0;
    br->wall[rep] += dt_wall;
    if (pass_ms && (rep == 0 || 1e3 * dt_wall < pass_ms[i])) pass_ms[i] = 1e3 * dt_wall;
    engaged += cells;
    r->failed |= bad != 0;
  }
  r->engaged = engaged;
  r->visited = (double)s->cells_swept; /* every sweep: cuts and measuring passes */
  r->removed_m3 = s->removed_m3;
}

/* After the repeats: Fn at mid-pass (a fresh, untimed run), warnings, best and median. */
static void finish_case(const bench_case* bc, bench_run* br, int repeat, bench_result* r) {
  const grind_model* m = &br->m;
  grind_state* s = br->s;
  const double c = bc->extra_compliance_m_per_N;
  grind_state_reset(m, s);
  const int64_t mid = br->first[1] / 2;
  for (int64_t k = 0; k <= mid; k++) {
    if (c > 0) grind_step_compliant(m, s, &br->poses[k], c);
    else grind_step(m, s, &br->poses[k]);
  }
  r->fn_mid = s->out.fn_N;
  for (int w = 0; w < GRIND_WARN_COUNT; w++) r->warnings += s->warnings[w];
  double* sorted = malloc((size_t)repeat * sizeof *sorted);
  if (sorted) {
    memcpy(sorted, br->wall, (size_t)repeat * sizeof *sorted);
    r->median_s = median_of(sorted, repeat);
    r->best_s = sorted[0];
    free(sorted);
  }
}

static void usage(FILE* f) {
  fprintf(f,
          "usage: grind-bench-process [--repeat N] [--passes N]\n"
          "Times grind_step over whole passes of the paper's reference grid (dx 1 mm,\n"
          "dy 0.01 mm, dt = dy/Vw, a 0.01 mm per pass, Vw 5 m/min, 1322 rpm, 57 mm wheel,\n"
          "260 x 210 mm workpiece), rigid and with contact stiffness, side by side, and the\n"
          "compute probe of the bare cut (bench/probe_cut.c) in the same rounds.\n"
          "  --repeat N  rounds; each runs every configuration and the probe once, in turn;\n"
          "              the table reports the best round, the ratios their median (default 3)\n"
          "  --passes N  passes per run, each a deeper, reversed stroke (default 1)\n");
}

int main(int argc, char** argv) {
  int repeat = 3, passes = 1;
  for (int i = 1; i < argc; i++) {
    if (strcmp(argv[i], "--repeat") == 0 && i + 1 < argc) {
      repeat = atoi(argv[++i]);
    } else if (strcmp(argv[i], "--passes") == 0 && i + 1 < argc) {
      passes = atoi(argv[++i]);
    } else if (strcmp(argv[i], "--help") == 0 || strcmp(argv[i], "-h") == 0) {
      usage(stdout);
      return 0;
    } else {
      usage(stderr);
      return 2;
    }
  }
  if (repeat < 1 || passes < 1 || passes > 1000) {
    fprintf(stderr, "--repeat and --passes must be >= 1 (passes <= 1000)\n");
    return 2;
  }

  const bench_case cases[] = {
      {"rigid (reference)", INFINITY, 0, 0},
      {"rigid + eq.11 filter 40 Hz", INFINITY, 0, 40},
      {"contact 200 N/um", 2e8, 0, 0},
      {"contact 200 + machine 30 N/um", 2e8, 1.0 / 3e7, 0},
  };
  enum { NCASES = (int)(sizeof cases / sizeof cases[0]) };
  bench_result res[NCASES];
  bench_run runs[NCASES];
  double* pass_ms = calloc((size_t)passes, sizeof *pass_ms);
  double* probe_wall = calloc((size_t)repeat, sizeof *probe_wall);
  double* ratio = calloc((size_t)repeat * 4, sizeof *ratio);
  if (!pass_ms || !probe_wall || !ratio) return 1;

  printf("grind-bench-process: libgrind %d.%d.%d, %s; best of %d run(s) of %d pass(es)\n",
         GRIND_VERSION_MAJOR, GRIND_VERSION_MINOR, GRIND_VERSION_PATCH, GRIND_BENCH_BUILD,
         repeat, passes);
  printf("grid 210 x 26000 (dx 1 mm, dy 0.01 mm), dt = dy/Vw = %.4g ms, a = 0.01 mm/pass, "
         "Vw = 5 m/min, 1322 rpm, wheel 400 x 57 mm\n\n", 1e3 * 1e-5 / (5.0 / 60.0));
  for (int i = 0; i < NCASES; i++) {
    if (make_case(&cases[i], repeat, passes, &runs[i], &res[i])) return 1;
  }
  /* The compute probe (probe_cut.c): the bare cut of one pass of the same grid. */
  grind_config pc;
  grind_config_default(&pc);
  const grind_model* pm = &runs[0].m;
  probe_cut* probe = probe_cut_make(pm->nx, pm->ny, pm->wheel_cols, pc.dx_m, pc.dy_m,
                                    pm->radius_m, bench_a);
  if (!probe) {
    fprintf(stderr, "probe: out of memory\n");
    return 1;
  }
  probe_result pr;
  /* Rounds: every configuration once, then the probe, so that the machine's drift falls on
   * all of them; the ratios are formed within each round. */
  for (int rep = 0; rep < repeat; rep++) {
    for (int i = 0; i < NCASES; i++)
      run_once(&cases[i], &runs[i], rep, passes, i == 0 ? pass_ms : NULL, &res[i]);
    probe_wall[rep] = probe_cut_pass(probe, &pr);
    const double rigid = runs[0].wall[rep] / res[0].sim_s; /* wall s per simulated s */
    ratio[0 * repeat + rep] = runs[2].wall[rep] / res[2].sim_s / rigid;
    ratio[1 * repeat + rep] = runs[3].wall[rep] / res[3].sim_s / rigid;
    ratio[2 * repeat + rep] = (res[0].visited / runs[0].wall[rep]) / (pr.cells / probe_wall[rep]);
    ratio[3 * repeat + rep] = (res[0].engaged / runs[0].wall[rep]) / (pr.engaged / probe_wall[rep]);
  }
  for (int i = 0; i < NCASES; i++) finish_case(&cases[i], &runs[i], repeat, &res[i]);

  printf("%-30s %7s %8s %9s %9s %8s %8s %9s %9s %8s %6s\n", "configuration", "sim s",
         "wall s", "wall/sim", "sim/wall", "us/step", "x rigid", "engaged/s", "visited/s",
         "Fn mid N", "warn");
  const double ref = res[0].best_s;
  for (int i = 0; i < NCASES; i++) {
    const bench_result* r = &res[i];
    printf("%-30s %7.3f %8.4f %9.4f %9.2f %8.3f %8.2f %9.3g %9.3g %8.2f %6lld%s\n",
           cases[i].name, r->sim_s, r->best_s, r->best_s / r->sim_s, r->sim_s / r->best_s,
           1e6 * r->best_s / (double)r->steps, r->best_s / ref, r->engaged / r->best_s,
           r->visited / r->best_s, r->fn_mid, (long long)r->warnings,
           r->failed ? "  STEP FAILED" : "");
  }
  printf("\n(wall s: best of %d; median sim/wall:", repeat);
  for (int i = 0; i < NCASES; i++) printf(" %.2f", res[i].sim_s / res[i].median_s);
  printf(")\n");
  printf("steps %lld; engaged %.4g and visited %.4g segments per run; visited/engaged %.2f\n",
         (long long)res[0].steps, res[0].engaged, res[0].visited,
         res[0].visited / res[0].engaged);
  printf("memory: z-buffer %.1f MB (%.0f bytes), whole state %.1f MB\n",
         res[0].zbuffer_bytes / 1e6, res[0].zbuffer_bytes, res[0].state_bytes / 1e6);
  if (passes > 1) {
    printf("rigid reference, ms per pass (best):");
    for (int i = 0; i < passes; i++) printf(" %.1f", pass_ms[i]);
    printf("\n");
  }

  double* pw = malloc((size_t)repeat * sizeof *pw);
  if (!pw) return 1;
  memcpy(pw, probe_wall, (size_t)repeat * sizeof *pw);
  const double probe_med = median_of(pw, repeat), probe_best = pw[0];
  free(pw);
  printf("\nprobe (bench/probe_cut.c: the bare cut of one pass, the cut's per-cell arithmetic):\n");
  printf("  %.4g cells, %.4g engaged, %.4g mm^3 removed (rigid reference: %.4g mm^3)\n",
         pr.cells, pr.engaged, 1e9 * pr.volume_m3, 1e9 * res[0].removed_m3 / passes);
  printf("  wall s best %.4f, median %.4f; cell updates/s best %.3g, median %.3g\n", probe_best,
         probe_med, pr.cells / probe_best, pr.cells / probe_med);
  const char* what[4] = {"contact 200 N/um / rigid (wall per simulated s)",
                         "contact 200 + machine 30 N/um / rigid",
                         "rigid / probe (cells swept per wall s)",
                         "rigid / probe (engaged cells per wall s)"};
  double med[4];
  printf("ratios within each round (median, min - max over %d rounds):\n", repeat);
  for (int j = 0; j < 4; j++) {
    double* v = ratio + j * repeat;
    med[j] = median_of(v, repeat);
    printf("  %-48s %6.3f  (%.3f - %.3f)\n", what[j], med[j], v[0], v[repeat - 1]);
  }
  printf("targets (issue 13): contact 200 N/um <= 1.3 x rigid: %s; rigid >= 0.5 x probe: %s\n",
         med[0] <= 1.3 ? "MET" : "NOT MET", med[2] >= 0.5 ? "MET" : "NOT MET");
  struct rusage ru;
  getrusage(RUSAGE_SELF, &ru);
  printf("peak RSS of the process (every configuration and the probe) %.1f MB\n",
         ru.ru_maxrss / 1024.0);
  const double goal = res[0].sim_s / res[0].best_s;
  printf("goal: rigid reference >= 10 simulated s per wall s on one core: %.2f -> %s\n", goal,
         goal >= 10 ? "MET" : "NOT MET");
  for (int i = 0; i < NCASES; i++) free_case(&runs[i]);
  probe_cut_free(probe);
  free(pass_ms);
  free(probe_wall);
  free(ratio);
  return 0;
}
