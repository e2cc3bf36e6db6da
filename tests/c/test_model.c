/*
 * test_model.c -- model.c: validation messages, and the state's copy and reset.
 *
 * A bad configuration must come back as GRIND_EINVAL with a message that names the field
 * a user has to change (as a whole word, so "n" is not found inside "must").  A copied
 * state must continue exactly as its original, bit for bit, and a reset one must be the
 * flat workpiece again.
 */
#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "check.h"
#include "fixture.h"

/* Does msg contain field as a whole identifier? */
static int names_field(const char* msg, const char* field) {
  const size_t len = strlen(field);
  for (const char* p = strstr(msg, field); p; p = strstr(p + 1, field)) {
    const int before = p > msg && (isalnum((unsigned char)p[-1]) || p[-1] == '_');
    const int after = isalnum((unsigned char)p[len]) || p[len] == '_';
    if (!before && !after) return 1;
  }
  return 0;
}

typedef void (*spoil_fn)(grind_config*);
static void spoil_dx(grind_config* c) { c->dx_m = -1; }
static void spoil_dy(grind_config* c) { c->dy_m = 0; }
static void spoil_wheel_wide(grind_config* c) { c->wheel_width_m = c->workpiece_width_m + 1e-3; }
static void spoil_n(grind_config* c) { c->n = 1; }
static void spoil_n_neg(grind_config* c) { c->n = -0.1; }
static void spoil_mu(grind_config* c) { c->mu = 0; }
static void spoil_K(grind_config* c) { c->K_J_per_m3 = NAN; }
static void spoil_kc(grind_config* c) { c->contact_stiffness_N_per_m = 0; }
static void spoil_kc_nan(grind_config* c) { c->contact_stiffness_N_per_m = NAN; }
static void spoil_tau(grind_config* c) { c->filter_tau_s = -1e-3; }
static void spoil_dt(grind_config* c) { c->dt_s = INFINITY; }
static void spoil_spin(grind_config* c) { c->wheel_spin = 0; }
static void spoil_diameter(grind_config* c) { c->wheel_diameter_m = -0.4; }
static void spoil_length(grind_config* c) { c->workpiece_length_m = 0; }
static void spoil_dy_coarse(grind_config* c) { c->dy_m = 0.2; c->workpiece_length_m = 0.4; }
static void spoil_dx_wide(grind_config* c) { c->dx_m = 0.0571; }
static void spoil_grid(grind_config* c) { c->max_grid_bytes = 1000; }

static void test_validation(void) {
  const struct { spoil_fn spoil; const char* field; } cases[] = {
      {spoil_dx, "dx_m"},
      {spoil_dy, "dy_m"},
      {spoil_wheel_wide, "wheel_width_m"},
      {spoil_n, "n"},
      {spoil_n_neg, "n"},
      {spoil_mu, "mu"},
      {spoil_K, "K_J_per_m3"},
      {spoil_kc, "contact_stiffness_N_per_m"},
      {spoil_kc_nan, "contact_stiffness_N_per_m"},
      {spoil_tau, "filter_tau_s"},
      {spoil_dt, "dt_s"},
      {spoil_spin, "wheel_spin"},
      {spoil_diameter, "wheel_diameter_m"},
      {spoil_length, "workpiece_length_m"},
      {spoil_dy_coarse, "dy_m"},
      {spoil_dx_wide, "dx_m"},
      {spoil_grid, "dx_m"}, /* the grid's size; max_grid_bytes: see test_grid_cap_message */
  };
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
    grind_config c;
    grind_config_default(&c);
    c.workpiece_length_m = 0.030;
    c.workpiece_width_m = 0.057;
    cases[i].spoil(&c);
    grind_model m;
    char err[512] = "";
    const int rc = grind_model_make(&c, &m, err, sizeof err);
    printf("%-26s -> %d: %s\n", cases[i].field, rc, err);
    /* A grid over the memory cap is GRIND_ENOMEM (grind.h); every other case EINVAL. */
    CHECK_EQ_INT(rc, cases[i].spoil == spoil_grid ? GRIND_ENOMEM : GRIND_EINVAL);
    if (!names_field(err, cases[i].field)) {
      fprintf(stderr, "message does not name %s: \"%s\"\n", cases[i].field, err);
      CHECK(names_field(err, cases[i].field));
    }
  }
  /* a valid config passes, and a tiny err buffer is not overrun */
  grind_config c;
  grind_config_default(&c);
  grind_model m;
  char err[8] = "";
  CHECK_EQ_INT(grind_model_make(&c, &m, err, sizeof err), GRIND_OK);
  c.mu = -1;
  char small[9];
  memset(small, 'x', sizeof small);
  CHECK_EQ_INT(grind_model_make(&c, &m, small, 8), GRIND_EINVAL);
  CHECK(small[7] == '\0' && small[8] == 'x');
  CHECK(strcmp(grind_strerror(GRIND_EINVAL), grind_strerror(GRIND_ENOMEM)) != 0);
}

/* A grid over the memory cap: the message must name the key that sets the cap, since
 * raising max_grid_bytes is one of the two ways out (the other is a coarser mesh). */
static void test_grid_cap_message(void) {
  grind_config c;
  grind_config_default(&c);
  c.max_grid_bytes = 1e6; /* the default grid needs 21.8 MB */
  grind_model m;
  char err[512] = "";
  const int rc = grind_model_make(&c, &m, err, sizeof err);
  printf("max_grid_bytes = 1e6 -> %d: %s\n", rc, err);
  CHECK(rc < 0);
  CHECK(names_field(err, "max_grid_bytes"));
}

/* Copy mid-pass (filter and contact stiffness on, so every kind of state is live), then
 * continue both: identical outputs and z-buffers, bit for bit. */
static void test_copy(void) {
  const cut_case k = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &k);
  c.contact_stiffness_N_per_m = 2e8;
  c.filter_tau_s = 10 * c.dt_s;
  grind_model m;
  grind_state *a, *b;
  if (fixture_make(&c, &m, &a) || fixture_make(&c, &m, &b)) { CHECK(0); return; }
  grind_pass pass = fixture_pass(&k);
  const int64_t n = grind_pass_steps(&m, &pass);
  grind_pose p;
  /* dirty b first, with a different pass, so that the copy has to overwrite everything */
  grind_pass other = pass;
  other.z_m = -2e-5;
  for (int64_t j = 0; j < n / 2; j++) {
    grind_pass_pose(&m, &other, j, &p);
    grind_step(&m, b, &p);
  }
  for (int64_t j = 0; j < n / 3; j++) {
    grind_pass_pose(&m, &pass, j, &p);
    grind_step(&m, a, &p);
  }
  grind_state_copy(&m, b, a);
  int differ = 0;
  for (int64_t j = n / 3; j < n; j++) {
    grind_pass_pose(&m, &pass, j, &p);
    grind_step(&m, a, &p);
    grind_step(&m, b, &p);
    if (memcmp(&a->out, &b->out, sizeof a->out) || memcmp(&a->raw, &b->raw, sizeof a->raw))
      differ++;
  }
  CHECK_EQ_INT(differ, 0);
  CHECK(memcmp(a->z, b->z, (size_t)m.nx * (size_t)m.ny * sizeof *a->z) == 0);
  CHECK(a->removed_m3 == b->removed_m3);
  CHECK_EQ_INT(a->step, b->step);

  /* reset: flat, cleared, and the same pass again gives the same forces bit for bit */
  grind_state_reset(&m, b);
  int not_flat = 0;
  for (int ix = 0; ix < m.nx; ix++)
    for (int iy = 0; iy < m.ny; iy++) not_flat += grind_zbuffer_height(&m, b, ix, iy) != 0;
  CHECK_EQ_INT(not_flat, 0);
  CHECK(grind_zbuffer_removed_volume(&m, b) == 0);
  CHECK(b->removed_m3 == 0 && b->step == 0 && b->out.fn_N == 0 && b->raw.fn_N == 0);
  grind_state* fresh;
  if (fixture_make(&c, &m, &fresh)) { CHECK(0); return; }
  differ = 0;
  for (int64_t j = 0; j < n; j++) {
    grind_pass_pose(&m, &pass, j, &p);
    grind_step(&m, b, &p);
    grind_step(&m, fresh, &p);
    if (memcmp(&fresh->out, &b->out, sizeof b->out)) differ++;
  }
  CHECK_EQ_INT(differ, 0);
  CHECK(fresh->raw.fn_N == 0 && fresh->removed_m3 > 0); /* clear at the end */
  grind_state_free(a);
  grind_state_free(b);
  grind_state_free(fresh);
}

int main(int argc, char** argv) {
  /* test_grid_cap_message runs alone (ctest model_grid_cap_message) so that the one
   * known message gap does not hide the rest. */
  if (argc > 1 && strcmp(argv[1], "grid-cap-message") == 0) {
    test_grid_cap_message();
    return check_status();
  }
  test_validation();
  test_copy();
  return check_status();
}
