/*
 * grit.c -- grit noise: the specific energy fluctuates with the grits in the contact.
 *
 * The paper's force model uses a mean specific energy (eqs. 1, 3, 5); its measured forces
 * carry a dynamic part the model lacks, "the interaction between grits and workpiece
 * material" (§4.2), and it names stochastic features in the force model as future work
 * (§5).  Here the specific energy of every step is
 *     Ec -> Ec (1 + sigma x(t)),
 * x a unit-variance Ornstein-Uhlenbeck process of correlation time tau,
 *     dx = -x/tau dt + sqrt(2/tau) dW,   E[x] = 0, E[x^2] = 1, E[x(t) x(t+s)] = e^{-|s|/tau},
 * stepped exactly (it is Gaussian and Markov: no discretisation error at any dt):
 *     x_{k+1} = a x_k + sqrt(1 - a^2) N_{k+1},   a = e^{-dt/tau},   x_0 = N_0,
 * so the sampled sequence is stationary from the first step.  The factor multiplies the
 * process's specific energy (grind_seen.energy_scale, grind_step_scaled): Fn, Ft, the
 * torque and the power, and the contact and machine compliances yield to the scaled force.
 * 1 + sigma x is floored at 0 (a negative specific energy has no meaning): for the
 * largest sigma allowed, 0.25, that is x < -4, a chance of 3e-5 per step.
 *
 * The normal numbers are counter-based: N_k is a function of (seed, k) only, k the loop's
 * step, two splitmix64 outputs (Steele, Lea and Flood 2014; at counters 2k and 2k + 1 of
 * the stream the seed starts) through Box-Muller (exact in distribution).  The state is
 * x alone, a double in the loop's data, so reset, save/restore and the co-simulation's
 * split steps give the same numbers bit for bit.
 */
#include <math.h>
#include <stdint.h>

#include "grind/effect.h"
#include "internal.h"

enum { SIGMA, TAU, SEED };

static const grind_effect_param params[] = {
    [SIGMA] = {"sigma", "1", 1, 0, 0.25, 0, 0, 0.08,
               "standard deviation of the specific energy, a fraction of it"},
    [TAU] = {"tau_s", "s", 1, 0, 1e3, 1, 0, 2e-4, "correlation time of the fluctuation"},
    [SEED] = {"seed", "1", 1, 0, 1e15, 0, 0, 1,
              "the random sequence's seed (a whole number): the same seed, the same run"},
};

typedef struct grit_state {
  double x;                     /* x_k, the fluctuation of the coming step */
} grit_state;

#define GOLDEN 0x9e3779b97f4a7c15ull

static uint64_t mix64(uint64_t z) {   /* splitmix64's output function */
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

/* The standard normal number k of seed's sequence. */
static double normal_at(double seed, int64_t k) {
  const uint64_t base = mix64((uint64_t)seed + GOLDEN);   /* the seed's stream */
  const uint64_t i = 2 * (uint64_t)k;
  const uint64_t h1 = mix64(base + (i + 1) * GOLDEN), h2 = mix64(base + (i + 2) * GOLDEN);
  const double u1 = (double)((h1 >> 11) + 1) * 0x1p-53;   /* (0, 1] */
  const double u2 = (double)(h2 >> 11) * 0x1p-53;         /* [0, 1) */
  return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}

static int check(const double* p, char* err, size_t errsz) {
  if (p[SEED] != floor(p[SEED]))
    return grind_fail(err, errsz, GRIND_EINVAL, "effects.grit.seed = %.17g: allowed is a whole "
                      "number from 0 to 1e15", p[SEED]);
  return GRIND_OK;
}

static void reset(const double* p, void* state) {
  ((grit_state*)state)->x = normal_at(p[SEED], 0);
}

static void sees(const double* p, void* state, const grind_effect_ctx* c, grind_seen* s) {
  const double f = 1.0 + p[SIGMA] * ((const grit_state*)state)->x;
  s->energy_scale *= f > 0 ? f : 0.0;
}

/* x_k -> x_{k+1}, k the step just taken. */
static void after(const double* p, void* state, const grind_effect_ctx* c, const grind_load* l) {
  grit_state* st = state;
  const double a = exp(-l->dt_s / p[TAU]), b = sqrt(-expm1(-2.0 * l->dt_s / p[TAU]));
  st->x = a * st->x + b * normal_at(p[SEED], c->step + 1);
}

const grind_effect_desc grind_effect_desc_grit = {
    .name = "grit",
    .summary = "grit noise: the specific energy fluctuates as Ec (1 + sigma x), x a "
               "unit-variance Ornstein-Uhlenbeck process of correlation time tau",
    .order = 40,
    .nparams = 3,
    .params = params,
    .state_bytes = sizeof(grit_state),
    .check = check,
    .reset = reset,
    .sees = sees,
    .after = after,
};
