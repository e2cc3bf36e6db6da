/*
 * bench_loop.c -- the closed loop's cost beside the rigid process, in one run.
 *
 * Cases, all on the paper's reference cut (a = 0.01 mm, Vw = 5 m/min, 1322 rpm, 57 mm
 * wheel, dy = 0.01 mm, dt = dy/Vw, rigid contact) over the same poses:
 *   rigid            the process alone through grind_loop (no structure)
 *   2 modes + 80 um  two structural modes and a residual (ZOH) plus an 80 um unbalance
 *   sparse N states  an FE-like chain of N/4 nodes (grind_dyn_chain_spec) through the
 *                    SUNDIALS path(s), plus the unbalance
 * Each prints wall seconds per simulated second and the ratio to the rigid case.  The
 * sparse cases are slow per step, so they run for --sparse-sim-s simulated seconds
 * (default 0.05 s) and report per simulated second all the same.
 * Usage: grind-bench-loop [--states N] [--sparse-sim-s S]
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "grind/dynamics.h"
#include "grind/grind.h"
#include "bench_util.h"
#include "grind/loop.h"


/* Runs the first `steps` steps of the pass (from its start) and returns wall seconds. */
static double run(const grind_model* m, grind_state* s, grind_dyn* d, int unbalance,
                  const grind_pass* pass, int64_t k0, int64_t steps, int* failed) {
  grind_loop_model lm;
  grind_loop_data ld;
  char err[256];
  grind_state_reset(m, s);
  if (grind_loop_model_init(&lm, m, d, err, sizeof err) < 0) *failed = 1;
  const grind_effect_desc* ub = grind_effect_find("unbalance");
  const double ub_si[3] = {80e-6, 14.0, 0.0};
  if (unbalance && grind_loop_add_effect(&lm, ub, ub_si, err, sizeof err) < 0) *failed = 1;
  grind_loop_reset(&lm, &ld); /* also resets the structure */
  /* bring the process to the steady cut first (untimed) when starting mid-pass */
  if (k0 > 0 && grind_loop_run_pass(&lm, &ld, s, pass, 0, k0, 0, NULL) < 0) *failed = 1;
  double t0 = now_s();
  if (grind_loop_run_pass(&lm, &ld, s, pass, k0, k0 + steps, 0, NULL) < 0) *failed = 1;
  return now_s() - t0;
}

int main(int argc, char** argv) {
  setvbuf(stdout, NULL, _IOLBF, 0);
  int states = 2048;
  double sparse_sim = 0.05;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--states") && i + 1 < argc) states = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--sparse-sim-s") && i + 1 < argc) sparse_sim = atof(argv[++i]);
    else {
      fprintf(stderr, "usage: %s [--states N] [--sparse-sim-s S]\n", argv[0]);
      return 2;
    }
  }
  grind_config c;
  grind_model m;
  grind_state* s;
  if (reference_cut(&c, &m, &s)) return 1;
  char err[512];
  grind_pass pass = {0, -1e-5, 5.0 / 60, 1322 * 2 * M_PI / 60, 1};
  const int64_t n = grind_pass_steps(&m, &pass);

  /* two modes + residual, 30 N/um static in Z */
  grind_dyn_mode modes[2];
  memset(modes, 0, sizeof modes);
  modes[0] = (grind_dyn_mode){GRIND_DYN_WHEEL, GRIND_DYN_MODE_MASS, 85.0, 0.04,
                              62.514e6 / pow(2 * M_PI * 85.0, 2), {0.25 / hypot(0.25, 0.97), 0.97 / hypot(0.25, 0.97)}, {0}};
  modes[1] = (grind_dyn_mode){GRIND_DYN_WORKPIECE, GRIND_DYN_MODE_MASS, 160.0, 0.06,
                              96.002e6 / pow(2 * M_PI * 160.0, 2), {-0.2 / hypot(0.2, 0.98), 0.98 / hypot(0.2, 0.98)}, {0}};
  grind_dyn_spec spec;
  grind_dyn_spec_init(&spec);
  spec.kind = GRIND_DYN_MODAL;
  spec.nmodes = 2;
  spec.modes = modes;
  spec.D[0] = 0.010e-6;
  spec.D[3] = 0.0083333333e-6;
  grind_dyn* two = NULL;
  if (grind_dyn_make(&spec, c.dt_s, GRIND_DYN_ZOH, &two, err, sizeof err)) { fprintf(stderr, "%s\n", err); return 1; }

  /* links in series: nodes x 3e7 N/m each gives the paper's 30 N/um at the last node */
  grind_dyn_chain chain = {states / 4, 50.0, {3e7 * (states / 4), 0, 0, 3e7 * (states / 4)},
                           2e-5, 0.0, {0, 0, 0, 0}};
  grind_dyn_spec* big = NULL;
  if (grind_dyn_chain_spec(&chain, &big, err, sizeof err)) { fprintf(stderr, "%s\n", err); return 1; }

  int failed = 0;
  const double sim = (double)n * c.dt_s;
  double w_rigid = run(&m, s, NULL, 0, &pass, 0, n, &failed);
  double w_two = run(&m, s, two, 1, &pass, 0, n, &failed);
  printf("grind-bench-loop: reference cut, %lld steps of dt = %.3g ms (%.3f s simulated)\n",
         (long long)n, 1e3 * c.dt_s, sim);
  printf("%-36s %10s %10s %9s\n", "case", "wall s", "wall/sim", "x rigid");
  printf("%-36s %10.4f %10.4f %9.2f\n", "rigid (process only)", w_rigid, w_rigid / sim, 1.0);
  printf("%-36s %10.4f %10.4f %9.2f\n", "2 modes + residual (ZOH) + 80 um", w_two, w_two / sim,
         w_two / w_rigid);
  const int methods[] = {GRIND_DYN_SUNDIALS, GRIND_DYN_AUTO};
  for (size_t i = 0; i < sizeof methods / sizeof methods[0]; i++) {
    grind_dyn* d = NULL;
    double t0 = now_s();
    if (grind_dyn_make(big, c.dt_s, methods[i], &d, err, sizeof err)) {
      printf("%d-state chain, %s: not made: %s\n", states, grind_dyn_method_name(methods[i]), err);
      continue;
    }
    double setup = now_s() - t0;
    grind_dyn_info info;
    grind_dyn_get_info(d, &info);
    const int64_t steps = (int64_t)(sparse_sim / c.dt_s);
    double w = run(&m, s, d, 1, &pass, n / 2, steps, &failed);
    double per_sim = w / (steps * c.dt_s);
    char name[96];
    snprintf(name, sizeof name, "%d-state chain (%s) + 80 um", info.nstates,
             grind_dyn_method_name(info.method));
    printf("%-36s %10.4f %10.4f %9.1f   (%.3f s simulated; set-up %.2f s)\n", name, w, per_sim,
           per_sim / (w_rigid / sim), steps * c.dt_s, setup);
    grind_dyn_free(d);
  }
  if (failed) printf("WARNING: a closed-loop step failed (see the library's counters)\n");
  grind_dyn_spec_free(big);
  grind_dyn_free(two);
  grind_state_free(s);
  return failed;
}
