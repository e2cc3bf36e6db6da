/*
 * bench_process.c -- how fast the process core steps, on the paper's reference grid.
 *
 * The project's goal is >= 10 simulated seconds per wall second on one core for the rigid
 * reference case: dx = 1 mm, dy = 0.01 mm, dt = dy/Vw, a = 0.01 mm, Vw = 5 m/min,
 * 1322 rpm, the full 57 mm wheel on the 260 x 210 mm workpiece (grind_config_default).
 * Every configuration runs side by side in one process on the same passes; only the
 * grind_step calls of whole passes are timed (poses are computed beforehand, making and
 * resetting states is not timed), and the best of --repeat runs is reported.
 *
 * Cell figures: "engaged" sums s->out.engaged_cells (segments actually shortened);
 * "visited" is the library's own count (s->cells_swept) of the segments its cut loops ran
 * over: the final cut and, with a finite contact stiffness, the measuring sweeps of the
 * implicit solve.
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
  long maxrss_kb;            /* process peak RSS after this configuration */
  int64_t warnings;
  int failed;
} bench_result;


static int cmp_double(const void* a, const void* b) {
  double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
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

static int run_case(const bench_case* bc, int repeat, int passes, double* pass_ms,
                    bench_result* r) {
  const double a = 1e-5, vw = 5.0 / 60.0, omega = 2 * M_PI * 1322.0 / 60.0;
  memset(r, 0, sizeof *r);
  grind_config cfg;
  grind_config_default(&cfg);
  cfg.dt_s = cfg.dy_m / vw;
  cfg.contact_stiffness_N_per_m = bc->contact_stiffness_N_per_m;
  if (bc->filter_keep_hz > 0 &&
      grind_filter_tau_eq11(vw, cfg.dy_m, bc->filter_keep_hz, 10, &cfg.filter_tau_s, NULL)) {
    fprintf(stderr, "%s: eq. 11 refuses keeping %g Hz\n", bc->name, bc->filter_keep_hz);
    return -1;
  }
  grind_model m;
  char err[256] = "";
  int rc = grind_model_make(&cfg, &m, err, sizeof err);
  if (rc != GRIND_OK) {
    fprintf(stderr, "%s: %s\n", bc->name, err);
    return -1;
  }
  grind_state* s = grind_state_make(&m, err, sizeof err);
  if (!s) {
    fprintf(stderr, "%s: %s\n", bc->name, err);
    return -1;
  }
  r->zbuffer_bytes = (double)m.nx * (double)m.ny * sizeof(float);
  r->state_bytes = r->zbuffer_bytes + (double)m.max_rows * 3 * sizeof(float) +
                   (double)m.nx * 4 * sizeof(double) + sizeof(grind_state);

  /* Poses of every pass, made before any timing. */
  int64_t total = 0;
  for (int i = 0; i < passes; i++) {
    grind_pass pass = make_pass(i, a, vw, omega);
    total += grind_pass_steps(&m, &pass);
  }
  grind_pose* poses = malloc((size_t)total * sizeof *poses);
  int64_t* first = malloc((size_t)(passes + 1) * sizeof *first);
  double* wall = calloc((size_t)repeat, sizeof *wall);
  if (!poses || !first || !wall) {
    fprintf(stderr, "%s: out of memory for %lld poses\n", bc->name, (long long)total);
    grind_state_free(s);
    free(poses);
    free(first);
    free(wall);
    return -1;
  }
  first[0] = 0;
  for (int i = 0; i < passes; i++) {
    grind_pass pass = make_pass(i, a, vw, omega);
    const int64_t n = grind_pass_steps(&m, &pass);
    for (int64_t k = 0; k < n; k++) grind_pass_pose(&m, &pass, k, &poses[first[i] + k]);
    first[i + 1] = first[i] + n;
  }
  r->steps = total;
  r->sim_s = (double)total * cfg.dt_s;

  const double c = bc->extra_compliance_m_per_N;
  for (int rep = 0; rep < repeat; rep++) {
    grind_state_reset(&m, s);
    double engaged = 0;
    for (int i = 0; i < passes; i++) {
      double cells = 0;
      int bad = 0;
      const double t0 = now_s();
      if (c > 0) {
        for (int64_t k = first[i]; k < first[i + 1]; k++) {
          bad |= grind_step_compliant(&m, s, &poses[k], c);
          cells += s->out.engaged_cells;
        }
      } else {
        for (int64_t k = first[i]; k < first[i + 1]; k++) {
          bad |= grind_step(&m, s, &poses[k]);
          cells += s->out.engaged_cells;
        }
      }
      const double dt_wall = now_s() - t0;
      wall[rep] += dt_wall;
      if (pass_ms && (rep == 0 || 1e3 * dt_wall < pass_ms[i])) pass_ms[i] = 1e3 * dt_wall;
      engaged += cells;
      r->failed |= bad != 0;
    }
    r->engaged = engaged;
    r->visited = (double)s->cells_swept; /* every sweep: cuts and measuring passes */
    r->removed_m3 = s->removed_m3;
  }
  /* Fn at mid-pass of the first pass, stepped once more on a fresh state (untimed). */
  grind_state_reset(&m, s);
  const int64_t mid = first[1] / 2;
  for (int64_t k = 0; k <= mid; k++) {
    if (c > 0) grind_step_compliant(&m, s, &poses[k], c);
    else grind_step(&m, s, &poses[k]);
  }
  r->fn_mid = s->out.fn_N;
  for (int w = 0; w < GRIND_WARN_COUNT; w++) r->warnings += s->warnings[w];

  qsort(wall, (size_t)repeat, sizeof *wall, cmp_double);
  r->best_s = wall[0];
  r->median_s = repeat % 2 ? wall[repeat / 2] : 0.5 * (wall[repeat / 2 - 1] + wall[repeat / 2]);
  struct rusage ru;
  getrusage(RUSAGE_SELF, &ru);
  r->maxrss_kb = ru.ru_maxrss;
  free(poses);
  free(first);
  free(wall);
  grind_state_free(s);
  return 0;
}

static void usage(FILE* f) {
  fprintf(f,
          "usage: grind-bench-process [--repeat N] [--passes N]\n"
          "Times grind_step over whole passes of the paper's reference grid (dx 1 mm,\n"
          "dy 0.01 mm, dt = dy/Vw, a 0.01 mm per pass, Vw 5 m/min, 1322 rpm, 57 mm wheel,\n"
          "260 x 210 mm workpiece), rigid and with contact stiffness, side by side.\n"
          "  --repeat N  runs of each configuration; the best is reported (default 3)\n"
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
  const int ncases = (int)(sizeof cases / sizeof cases[0]);
  bench_result res[sizeof cases / sizeof cases[0]];
  double* pass_ms = calloc((size_t)passes, sizeof *pass_ms);
  if (!pass_ms) return 1;

  printf("grind-bench-process: libgrind %d.%d.%d, %s; best of %d run(s) of %d pass(es)\n",
         GRIND_VERSION_MAJOR, GRIND_VERSION_MINOR, GRIND_VERSION_PATCH, GRIND_BENCH_BUILD,
         repeat, passes);
  printf("grid 210 x 26000 (dx 1 mm, dy 0.01 mm), dt = dy/Vw = %.4g ms, a = 0.01 mm/pass, "
         "Vw = 5 m/min, 1322 rpm, wheel 400 x 57 mm\n\n", 1e3 * 1e-5 / (5.0 / 60.0));
  for (int i = 0; i < ncases; i++) {
    if (run_case(&cases[i], repeat, passes, i == 0 ? pass_ms : NULL, &res[i])) return 1;
  }

  printf("%-30s %7s %8s %9s %9s %8s %8s %9s %9s %8s %6s\n", "configuration", "sim s",
         "wall s", "wall/sim", "sim/wall", "us/step", "x rigid", "engaged/s", "visited/s",
         "Fn mid N", "warn");
  const double ref = res[0].best_s;
  for (int i = 0; i < ncases; i++) {
    const bench_result* r = &res[i];
    printf("%-30s %7.3f %8.4f %9.4f %9.2f %8.3f %8.2f %9.3g %9.3g %8.2f %6lld%s\n",
           cases[i].name, r->sim_s, r->best_s, r->best_s / r->sim_s, r->sim_s / r->best_s,
           1e6 * r->best_s / (double)r->steps, r->best_s / ref, r->engaged / r->best_s,
           r->visited / r->best_s, r->fn_mid, (long long)r->warnings,
           r->failed ? "  STEP FAILED" : "");
  }
  printf("\n(wall s: best of %d; median sim/wall:", repeat);
  for (int i = 0; i < ncases; i++) printf(" %.2f", res[i].sim_s / res[i].median_s);
  printf(")\n");
  printf("steps %lld; engaged %.4g and visited %.4g segments per run; visited/engaged %.2f\n",
         (long long)res[0].steps, res[0].engaged, res[0].visited,
         res[0].visited / res[0].engaged);
  printf("memory: z-buffer %.1f MB (%.0f bytes), whole state %.1f MB; peak RSS %.1f MB\n",
         res[0].zbuffer_bytes / 1e6, res[0].zbuffer_bytes, res[0].state_bytes / 1e6,
         res[ncases - 1].maxrss_kb / 1024.0);
  if (passes > 1) {
    printf("rigid reference, ms per pass (best):");
    for (int i = 0; i < passes; i++) printf(" %.1f", pass_ms[i]);
    printf("\n");
  }

  /* The compute probe (probe_cut.c): the bare cut of the same pass, same flags, same run. */
  grind_config pc;
  grind_config_default(&pc);
  grind_model pm;
  char perr[256] = "";
  probe_result pr;
  if (grind_model_make(&pc, &pm, perr, sizeof perr) != GRIND_OK ||
      probe_cut_run(pm.nx, pm.ny, pm.wheel_cols, pc.dx_m, pc.dy_m, pm.radius_m, 1e-5, repeat,
                    &pr)) {
    fprintf(stderr, "probe: %s\n", perr[0] ? perr : "out of memory");
    return 1;
  }
  const double probe_rate = pr.cells / pr.seconds;
  const double rigid_rate = res[0].visited / res[0].best_s;
  const double contact_x = (res[2].best_s / res[2].sim_s) / (res[0].best_s / res[0].sim_s);
  printf("probe (bench/probe_cut.c, the bare cut of the pass, best of %d): %.4f s, "
         "%.3g cell updates/s (%.4g cells, %.4g engaged; removed %.4g mm^3, rigid %.4g)\n",
         repeat, pr.seconds, probe_rate, pr.cells, pr.engaged, pr.volume_m3 * 1e9,
         res[0].removed_m3 * 1e9);
  printf("ratios: contact 200 N/um / rigid %.3f (target <= 1.3: %s); rigid / probe %.3f "
         "(cells swept per wall s; target >= 0.5: %s)\n",
         contact_x, contact_x <= 1.3 ? "met" : "not met", rigid_rate / probe_rate,
         rigid_rate / probe_rate >= 0.5 ? "met" : "not met");
  const double goal = res[0].sim_s / res[0].best_s;
  printf("goal: rigid reference >= 10 simulated s per wall s on one core: %.2f -> %s\n", goal,
         goal >= 10 ? "MET" : "NOT MET");
  free(pass_ms);
  return 0;
}
