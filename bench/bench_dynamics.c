/*
 * bench_dynamics.c -- how fast the machine dynamics step at the process time step.
 *
 * The process steps at dt = dy / Vw = 0.01 mm / (5 m/min) = 1.2e-4 s (the paper's
 * reference case), and the machine dynamics advance once per process step with the
 * force held over it.  This prints the wall time per simulated second of:
 *   - the paper-like two-mode machine (a wheel mode and a workpiece mode with cross terms,
 *     a residual compliance) through the exact zero-order hold;
 *   - a large sparse FE-like chain (>= 2000 states by default) through SUNDIALS CVODE with
 *     the KLU sparse solver, at the default tolerances and at a looser rtol, and through
 *     the fixed-step ARKODE (one ESDIRK step per process step, KLU factored once: the
 *     real-time method, AUTO's choice above the ZOH threshold);
 *   - a mid-size chain all three ways, to show where the AUTO threshold sits.
 * The force is Fz = 300 N plus harmonics at 40 and 180 Hz, Fy = Fz / 1.857 (the paper's
 * mu), a new held value every step.  Only grind_dyn_advance (and the output calls a
 * closed loop makes) is timed; making the model is timed separately.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "grind/dynamics.h"
#include "bench_util.h"

#ifndef GRIND_BENCH_BUILD
#define GRIND_BENCH_BUILD "unknown build"
#endif

#define TWO_PI 6.283185307179586476925286766559

static const double DT = 1.2e-4;   /* dy / Vw: 1e-5 m / (5/60 m/s) */


typedef struct row {
  const char* model;
  int states;
  const char* method;
  double rtol;
  double make_s;
  int64_t steps;
  double wall_s;
  double cv_steps_per_step;
  double setups_per_step;
  double y_end_um;   /* dz at the end (a sanity figure: runs of equal length agree) */
  int64_t failures;
} row;

/* Makes the model, advances it for sim_s simulated seconds, fills r. */
static int run(const char* model, const grind_dyn_spec* spec, int method, double sim_s, row* r) {
  char err[512];
  grind_dyn* d = NULL;
  memset(r, 0, sizeof *r);
  r->model = model;
  const double t0 = now_s();
  if (grind_dyn_make(spec, DT, method, &d, err, sizeof err)) {
    fprintf(stderr, "%s: grind_dyn_make failed: %s\n", model, err);
    return 1;
  }
  r->make_s = now_s() - t0;
  grind_dyn_info info;
  grind_dyn_get_info(d, &info);
  r->states = info.nstates;
  r->method = grind_dyn_method_name(info.method);
  r->rtol = info.rtol;
  const int64_t steps = (int64_t)llround(sim_s / DT);
  double y[2], acc = 0;
  const double t1 = now_s();
  for (int64_t k = 0; k < steps; k++) {
    const double t = (double)k * DT;
    const double fz = 300 + 30 * sin(TWO_PI * 40 * t) + 10 * sin(TWO_PI * 180 * t);
    const double u[2] = {fz / 1.857, fz};
    grind_dyn_output_free(d, y);   /* what the closed loop reads before the process step */
    acc += y[1];
    grind_dyn_advance(d, u);
  }
  r->wall_s = now_s() - t1;
  r->steps = steps;
  grind_dyn_output_free(d, y);
  r->y_end_um = y[1] * 1e6 + 0 * acc;
  grind_dyn_stats st;
  grind_dyn_get_stats(d, &st);
  r->failures = st.failures;
  r->cv_steps_per_step = st.steps ? (double)st.solver_steps / (double)st.steps : 0;
  r->setups_per_step = st.steps ? (double)st.lin_setups / (double)st.steps : 0;
  grind_dyn_free(d);
  return 0;
}

static void print_row(const row* r) {
  const double sim = (double)r->steps * DT;
  char rt[16] = "-";
  if (r->rtol > 0) snprintf(rt, sizeof rt, "%.0e", r->rtol);
  printf("| %-24s | %6d | %-12s | %5s | %8.3f | %8.3f | %10.4g | %9.3g | %8.2f | %7.1f | %6.3g | "
         "%9.5f | %lld |\n",
         r->model, r->states, r->method, rt, r->make_s, sim, r->wall_s / sim, sim / r->wall_s,
         1e6 * r->wall_s / (double)r->steps, r->cv_steps_per_step, r->setups_per_step,
         r->y_end_um, (long long)r->failures);
}

static grind_dyn_spec* chain_spec(int nodes) {
  grind_dyn_chain c = {0};
  char err[256];
  c.nodes = nodes;
  c.node_mass_kg = 100.0 / nodes;               /* 100 kg in all */
  c.link_stiffness_N_per_m[0] = nodes * 2.0e7;  /* tip: about 30 N/um in Z, with cross terms */
  c.link_stiffness_N_per_m[1] = nodes * 0.5e7;
  c.link_stiffness_N_per_m[2] = nodes * 0.5e7;
  c.link_stiffness_N_per_m[3] = nodes * 3.0e7;
  c.alpha_s = 2e-6;
  c.beta_per_s = 5;
  c.D[0] = 1e-9;
  c.D[3] = 2e-9;
  grind_dyn_spec* s = NULL;
  if (grind_dyn_chain_spec(&c, &s, err, sizeof err)) {
    fprintf(stderr, "chain: %s\n", err);
    exit(1);
  }
  return s;
}

static void usage(void) {
  printf("usage: grind-bench-dynamics [--small-s S] [--large-s S] [--nodes N] [--large-zoh]\n"
         "  --small-s S  simulated seconds for the two-mode model (default 20; the 200-state\n"
         "               chain runs S/10 through ZOH and arkode-fixed, S/100 through CVODE)\n"
         "  --large-s S  simulated seconds for the large sparse model (default 0.1; CVODE and\n"
         "               arkode-fixed run S, arkode-fixed once more 10 S)\n"
         "  --nodes N    chain nodes of the large model, 4 states each (default 512)\n"
         "  --large-zoh  also step the large model through the dense ZOH (its make computes\n"
         "               a matrix exponential of n + 2: about 25 s at 2050)\n"
         "Times grind_dyn_advance at dt = 1.2e-4 s (dy = 0.01 mm at 5 m/min) with a held\n"
         "force that varies every step; prints one table row per model and method.\n");
}

int main(int argc, char** argv) {
  double small_s = 20, large_s = 0.1;
  int nodes = 512, large_zoh = 0;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--small-s") && i + 1 < argc) small_s = atof(argv[++i]);
    else if (!strcmp(argv[i], "--large-s") && i + 1 < argc) large_s = atof(argv[++i]);
    else if (!strcmp(argv[i], "--nodes") && i + 1 < argc) nodes = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--large-zoh")) large_zoh = 1;
    else {
      usage();
      return strcmp(argv[i], "--help") && strcmp(argv[i], "-h") ? 2 : 0;
    }
  }
  if (!(small_s > 0) || !(large_s > 0) || nodes < 1) {
    usage();
    return 2;
  }

  /* the paper-like machine: a wheel mode and a workpiece mode, cross terms, residual */
  grind_dyn_mode modes[2] = {{0}, {0}};
  modes[0] = (grind_dyn_mode){GRIND_DYN_WHEEL, GRIND_DYN_MODE_MASS, 120, 0.05, 40,
                              {0.5, 0.8660254037844386}, {0}};
  modes[1] = (grind_dyn_mode){GRIND_DYN_WORKPIECE, GRIND_DYN_MODE_MASS, 310, 0.04, 25,
                              {0, 1}, {0}};
  grind_dyn_spec two;
  grind_dyn_spec_init(&two);
  two.nmodes = 2;
  two.modes = modes;
  two.D[0] = 2e-9;
  two.D[3] = 4e-9;

  printf("grind-bench-dynamics: dt = %.3g s, %s\n\n", DT, GRIND_BENCH_BUILD);
  printf("| %-24s | %6s | %-12s | %5s | %8s | %8s | %10s | %9s | %8s | %7s | %6s | %9s | %s |\n",
         "model", "states", "method", "rtol", "make s", "sim s", "wall/sim", "sim/wall",
         "us/step", "cv/step", "lu/stp", "dz um", "fail");
  printf("|--------------------------|--------|--------------|-------|----------|----------|"
         "------------|-----------|----------|---------|--------|-----------|------|\n");
  row r;
  int bad = 0;
  bad |= run("two modes (paper-like)", &two, GRIND_DYN_ZOH, small_s, &r);
  if (!bad) print_row(&r);

  grind_dyn_spec* mid = chain_spec(50);
  bad |= run("chain 50 nodes", mid, GRIND_DYN_ZOH, small_s / 10, &r);
  if (!bad) print_row(&r);
  bad |= run("chain 50 nodes", mid, GRIND_DYN_SUNDIALS, small_s / 100, &r);
  if (!bad) print_row(&r);
  bad |= run("chain 50 nodes", mid, GRIND_DYN_SUNDIALS_FIXED, small_s / 10, &r);
  if (!bad) print_row(&r);
  grind_dyn_spec_free(mid);

  grind_dyn_spec* big = chain_spec(nodes);
  char name[64];
  snprintf(name, sizeof name, "chain %d nodes", nodes);
  bad |= run(name, big, GRIND_DYN_SUNDIALS, large_s, &r);
  if (!bad) print_row(&r);
  big->cvode_rtol = 1e-6;
  bad |= run(name, big, GRIND_DYN_SUNDIALS, large_s, &r);
  if (!bad) print_row(&r);
  /* the fixed-step method over the same simulated time (its dz is comparable with the
   * CVODE rows), then over ten times as long for a steadier real-time figure */
  bad |= run(name, big, GRIND_DYN_SUNDIALS_FIXED, large_s, &r);
  if (!bad) print_row(&r);
  bad |= run(name, big, GRIND_DYN_SUNDIALS_FIXED, 10 * large_s, &r);
  if (!bad) print_row(&r);
  if (large_zoh) {
    bad |= run(name, big, GRIND_DYN_ZOH, large_s, &r);
    if (!bad) print_row(&r);
  }
  grind_dyn_spec_free(big);

  printf("\nwall/sim: wall seconds per simulated second (1 = real time); us/step: per\n"
         "grind_dyn_advance; cv/step, lu/stp: integrator internal steps and KLU\n"
         "factorisations per process step (CVODE restarts every step: the held force jumps;\n"
         "arkode-fixed takes one step and factors once); dz um: the relative Z displacement\n"
         "at the end (a sanity figure: runs of equal length agree, to the method's error).\n");
  return bad;
}
