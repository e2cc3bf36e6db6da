/*
 * test_runconf.c -- the run configuration file (grind/runconf.h).
 *
 * Expected values never come from the parser: numbers are the compiler's own reading of
 * the same hexadecimal literals (C99), the hash is FNV-1a-64 computed here with the
 * published offset basis and prime (and checked against the published test vectors),
 * line numbers are counted in the texts below by hand.
 *
 *   lines:     hex floats bit-exact, repeated keys in file order, bad lines refused
 *              naming file:line, parse from memory == read from the file (kv and hash)
 *   hash:      FNV-1a-64 of the bytes, as computed here
 *   numbers:   grind_runconf_doubles / _double_list: counts, non-finite, bad tokens
 *   model:     cfg.* keys bit-exact into the config and model; errors name the file:line
 *              and key
 *   passes:    the programme in order; errors name the line
 *   structure: none/absent, modal, dense, sparse made; errors name the key
 *   return:    return.time_s and return.clear_z_m bit-exact into the programme source,
 *              0 or absent: none; bad values (negative, NaN, inf, not a number, two, a
 *              missing clearance, a repeat, an unknown return.* key, a clearance under a
 *              stroke, a return too short, a return with a table) refused naming the
 *              file:line, the key, the value and what is allowed
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "check.h"
#include "grind/runconf.h"

static char dir[] = "/tmp/grind-runconf-XXXXXX";
static char err[1000];

static void path_of(char* buf, size_t n, const char* name) {
  snprintf(buf, n, "%s/%s", dir, name);
}

static int write_file(const char* path, const char* text, size_t len) {
  FILE* f = fopen(path, "wb");
  if (!f) return -1;
  size_t w = fwrite(text, 1, len, f);
  return fclose(f) != 0 || w != len ? -1 : 0;
}

/* FNV-1a, 64 bit, from its published definition: offset basis 14695981039346656037,
 * prime 1099511628211, each byte xor-ed in then multiplied (mod 2^64). */
static uint64_t fnv1a64_ref(const void* p, size_t n) {
  const unsigned char* b = p;
  uint64_t h = 14695981039346656037ull;
  for (size_t i = 0; i < n; i++) {
    h ^= b[i];
    h *= 1099511628211ull;
  }
  return h;
}

static int same_bits(double a, double b) { return memcmp(&a, &b, sizeof a) == 0; }

/* parse() of a string; err holds the message. */
static int parse(grind_runconf* c, const char* text) {
  err[0] = 0;
  return grind_runconf_parse(c, text, strlen(text), "t.conf", err, sizeof err);
}

#define CHECK_MSG(...)                                                    \
  do {                                                                    \
    const char* want_[] = {__VA_ARGS__};                                  \
    for (size_t i_ = 0; i_ < sizeof want_ / sizeof want_[0]; i_++)        \
      if (!strstr(err, want_[i_])) {                                      \
        check_fail_(__FILE__, __LINE__, "message lacks a part");          \
        fprintf(stderr, "    wanted '%s' in: %s\n", want_[i_], err);      \
      }                                                                   \
  } while (0)

/* ---- lines -------------------------------------------------------------------------- */

static const char* TEXT =
    "# comment\n"                                          /* 1 */
    "cfg.dt_s = 0x1.4f8b588e368f1p-17\n"                   /* 2 */
    "\n"                                                   /* 3 */
    "  pass = 1 2 3 4 1  \r\n"                             /* 4: blanks and CR trimmed */
    "mode=a\n"                                             /* 5 */
    "pass = 0x1p-3 -0x1.47ae147ae147bp-7 5 6 -1\n"         /* 6 */
    "\t# indented comment\n"                               /* 7 */
    "key = a = b\n"                                        /* 8: the value keeps its '=' */
    "pass = 7 8 9 10 1";                                   /* 9: no final newline */

static void test_lines(void) {
  grind_runconf c;
  CHECK_EQ_INT(parse(&c, TEXT), GRIND_OK);
  CHECK_EQ_INT(c.n, 6);
  CHECK(!strcmp(c.path, "t.conf"));
  double dt;
  CHECK_EQ_INT(grind_runconf_doubles(grind_runconf_get(&c, "cfg.dt_s"), &dt, 1), GRIND_OK);
  CHECK(same_bits(dt, 0x1.4f8b588e368f1p-17));
  /* repeated keys: in file order, each with its line */
  CHECK_EQ_INT(grind_runconf_count(&c, "pass"), 3);
  const grind_runconf_kv* p0 = grind_runconf_nth(&c, "pass", 0);
  const grind_runconf_kv* p1 = grind_runconf_nth(&c, "pass", 1);
  const grind_runconf_kv* p2 = grind_runconf_nth(&c, "pass", 2);
  CHECK(p0 && p1 && p2 && !grind_runconf_nth(&c, "pass", 3));
  if (p0 && p1 && p2) {
    CHECK(!strcmp(p0->value, "1 2 3 4 1") && p0->line == 4);
    CHECK(!strcmp(p1->value, "0x1p-3 -0x1.47ae147ae147bp-7 5 6 -1") && p1->line == 6);
    CHECK(!strcmp(p2->value, "7 8 9 10 1") && p2->line == 9);
    double v[5];
    CHECK_EQ_INT(grind_runconf_doubles(p1->value, v, 5), GRIND_OK);
    CHECK(same_bits(v[0], 0x1p-3) && same_bits(v[1], -0x1.47ae147ae147bp-7) && v[4] == -1);
  }
  CHECK(!strcmp(grind_runconf_get(&c, "pass"), "1 2 3 4 1"));   /* get: the first */
  CHECK(!strcmp(grind_runconf_get(&c, "mode"), "a"));
  CHECK(!strcmp(grind_runconf_get(&c, "key"), "a = b"));
  CHECK(grind_runconf_get(&c, "absent") == NULL && grind_runconf_count(&c, "absent") == 0);
  CHECK(grind_runconf_hash(&c) == fnv1a64_ref(TEXT, strlen(TEXT)));

  /* the same bytes from a file: the same lines, values, line numbers and hash */
  char path[600];
  path_of(path, sizeof path, "run.conf");
  CHECK_EQ_INT(write_file(path, TEXT, strlen(TEXT)), 0);
  grind_runconf f;
  CHECK_EQ_INT(grind_runconf_read(&f, path, err, sizeof err), GRIND_OK);
  CHECK(!strcmp(f.path, path));
  CHECK_EQ_INT(f.n, c.n);
  for (int i = 0; i < c.n && i < f.n; i++) {
    CHECK(!strcmp(f.kv[i].key, c.kv[i].key) && !strcmp(f.kv[i].value, c.kv[i].value));
    CHECK_EQ_INT(f.kv[i].line, c.kv[i].line);
  }
  CHECK(f.hash == c.hash);
  grind_runconf_free(&f);
  grind_runconf_free(&f);   /* twice: harmless */
  CHECK(f.kv == NULL && f.text == NULL && f.n == 0);
  grind_runconf_free(&c);

  /* a bad line: refused naming the file and the line, from memory and from a file */
  const char* bad = "a = 1\n# fine\nno equals sign here\nb = 2\n";
  CHECK_EQ_INT(parse(&c, bad), GRIND_EINVAL);
  CHECK_MSG("t.conf:3:", "no equals sign here", "key = value");
  CHECK(c.kv == NULL && c.text == NULL);
  CHECK_EQ_INT(write_file(path, bad, strlen(bad)), 0);
  CHECK_EQ_INT(grind_runconf_read(&f, path, err, sizeof err), GRIND_EINVAL);
  char want[700];
  snprintf(want, sizeof want, "%s:3:", path);
  CHECK_MSG(want);
  CHECK_EQ_INT(parse(&c, "a = 1\n = 2\n"), GRIND_EINVAL);   /* an empty key */
  CHECK_MSG("t.conf:2:");
  const char nul[] = "a = 1\nb = 2\nc \0= 3\n";
  CHECK_EQ_INT(grind_runconf_parse(&c, nul, sizeof nul - 1, "n.conf", err, sizeof err),
               GRIND_EINVAL);
  CHECK_MSG("n.conf:3:", "NUL");
  /* an empty text is a configuration without lines (what it lacks is the users' to say) */
  CHECK_EQ_INT(grind_runconf_parse(&c, "", 0, NULL, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(c.n, 0);
  CHECK(!strcmp(c.path, "(text)"));
  grind_runconf_free(&c);
  path_of(path, sizeof path, "absent.conf");
  CHECK_EQ_INT(grind_runconf_read(&f, path, err, sizeof err), GRIND_EIO);
  snprintf(want, sizeof want, "%s: cannot open", path);
  CHECK_MSG(want);
  /* the opaque handle of the bindings */
  grind_runconf* h = grind_runconf_new();
  CHECK(h && h->n == 0);
  CHECK_EQ_INT(grind_runconf_parse(h, "x = 1\n", 6, "h", err, sizeof err), GRIND_OK);
  CHECK(h && !strcmp(grind_runconf_get(h, "x"), "1"));
  grind_runconf_delete(h);
  grind_runconf_delete(NULL);
  CHECK_EQ_INT(grind_sizeof_runconf_kv(), sizeof(grind_runconf_kv));
}

/* ---- hash --------------------------------------------------------------------------- */

static void test_hash(void) {
  /* the reference itself, against the published FNV-1a-64 test vectors */
  CHECK(fnv1a64_ref("", 0) == 0xcbf29ce484222325ull);
  CHECK(fnv1a64_ref("a", 1) == 0xaf63dc4c8601ec8cull);
  CHECK(fnv1a64_ref("foobar", 6) == 0x85944171f73967e8ull);
  const char* texts[] = {"", "a", "foobar", "cfg.dt_s = 0x1p-13\n", "# only a comment\n",
                         "a = 1\r\nb = \xff\xfe\n"};
  for (size_t i = 0; i < sizeof texts / sizeof texts[0]; i++) {
    grind_runconf c;
    size_t n = strlen(texts[i]);
    int rc = grind_runconf_parse(&c, texts[i], n, "h.conf", err, sizeof err);
    /* "a" and "foobar" are not key = value lines: refused, but hashed first... */
    if (rc == GRIND_OK) CHECK(grind_runconf_hash(&c) == fnv1a64_ref(texts[i], n));
    else CHECK(i == 1 || i == 2);
    grind_runconf_free(&c);
  }
  /* ...comments and blanks count: the hash is of the bytes, not of the lines */
  grind_runconf a, b;
  CHECK_EQ_INT(parse(&a, "x = 1\n"), GRIND_OK);
  CHECK_EQ_INT(parse(&b, "x = 1\n#\n"), GRIND_OK);
  CHECK(a.hash != b.hash && b.hash == fnv1a64_ref("x = 1\n#\n", 8));
  grind_runconf_free(&a);
  grind_runconf_free(&b);
}

/* ---- numbers ------------------------------------------------------------------------ */

static void test_numbers(void) {
  double v[4];
  CHECK_EQ_INT(grind_runconf_doubles("1 2\t3", v, 3), GRIND_OK);
  CHECK(v[0] == 1 && v[1] == 2 && v[2] == 3);
  CHECK_EQ_INT(grind_runconf_doubles("1 2", v, 3), GRIND_EINVAL);       /* fewer */
  CHECK_EQ_INT(grind_runconf_doubles("1 2 3 4", v, 3), GRIND_EINVAL);   /* more */
  CHECK_EQ_INT(grind_runconf_doubles("1 nan 3", v, 3), GRIND_EINVAL);
  CHECK_EQ_INT(grind_runconf_doubles("1 inf 3", v, 3), GRIND_EINVAL);
  CHECK_EQ_INT(grind_runconf_doubles("1 2 3x", v, 3), GRIND_EINVAL);
  CHECK_EQ_INT(grind_runconf_doubles("1,2,3", v, 3), GRIND_EINVAL);
  CHECK_EQ_INT(grind_runconf_doubles(NULL, v, 1), GRIND_EINVAL);
  CHECK_EQ_INT(grind_runconf_doubles("-0x0p+0", v, 1), GRIND_OK);
  CHECK(same_bits(v[0], -0.0));                                         /* the sign too */
  CHECK_EQ_INT(grind_runconf_doubles("0x1.fffffffffffffp+1023 0x0.0000000000001p-1022", v, 2),
               GRIND_OK);
  CHECK(same_bits(v[0], 0x1.fffffffffffffp+1023) && same_bits(v[1], 0x0.0000000000001p-1022));
  CHECK_EQ_INT(grind_runconf_double_list("inf -inf nan 0x1p-3", v, 4), 4);
  CHECK(isinf(v[0]) && v[0] > 0 && isinf(v[1]) && v[1] < 0 && isnan(v[2]) && v[3] == 0.125);
  CHECK_EQ_INT(grind_runconf_double_list("", v, 4), 0);
  CHECK_EQ_INT(grind_runconf_double_list("1 2 3 4 5", v, 4), GRIND_EINVAL);
  CHECK_EQ_INT(grind_runconf_double_list("1 two", v, 4), GRIND_EINVAL);
}

/* ---- model -------------------------------------------------------------------------- */

/* Field by field (padding is no part of a value), doubles bit for bit. */
static int same_config(const grind_config* a, const grind_config* b) {
  return same_bits(a->wheel_diameter_m, b->wheel_diameter_m) &&
         same_bits(a->wheel_width_m, b->wheel_width_m) && a->wheel_spin == b->wheel_spin &&
         same_bits(a->workpiece_length_m, b->workpiece_length_m) &&
         same_bits(a->workpiece_width_m, b->workpiece_width_m) && same_bits(a->dx_m, b->dx_m) &&
         same_bits(a->dy_m, b->dy_m) && same_bits(a->max_grid_bytes, b->max_grid_bytes) &&
         same_bits(a->K_J_per_m3, b->K_J_per_m3) && same_bits(a->n, b->n) &&
         same_bits(a->mu, b->mu) && same_bits(a->chip_thickness_ref_m, b->chip_thickness_ref_m) &&
         same_bits(a->contact_stiffness_N_per_m, b->contact_stiffness_N_per_m) &&
         same_bits(a->dt_s, b->dt_s) && same_bits(a->filter_tau_s, b->filter_tau_s);
}

static void test_model(void) {
  grind_runconf c;
  grind_model m;
  CHECK_EQ_INT(parse(&c, "cfg.dt_s = 0x1.4f8b588e368f1p-17\ncfg.dy_m = 1e-5\n"
                         "cfg.contact_stiffness_N_per_m = inf\ncfg.wheel_spin = -1\n"
                         "cfg.mu = 0x1.db6ae7d566cf4p+0\n"), GRIND_OK);
  CHECK_EQ_INT(grind_runconf_model(&c, &m, err, sizeof err), GRIND_OK);
  CHECK(same_bits(m.cfg.dt_s, 0x1.4f8b588e368f1p-17) && same_bits(m.cfg.dy_m, 1e-5));
  CHECK(same_bits(m.cfg.mu, 0x1.db6ae7d566cf4p+0));
  CHECK(isinf(m.cfg.contact_stiffness_N_per_m) && m.cfg.wheel_spin == -1);
  grind_config def;
  grind_config_default(&def);
  CHECK(same_bits(m.cfg.dx_m, def.dx_m) && same_bits(m.cfg.K_J_per_m3, def.K_J_per_m3));
  grind_config cfg;
  CHECK_EQ_INT(grind_runconf_config(&c, &cfg, err, sizeof err), GRIND_OK);
  CHECK(same_config(&cfg, &m.cfg));   /* the model keeps the config as given */
  grind_runconf_free(&c);
  /* the numbers alone: what only the model refuses, config() reads */
  CHECK_EQ_INT(parse(&c, "cfg.dx_m = -1\n"), GRIND_OK);
  CHECK_EQ_INT(grind_runconf_config(&c, &cfg, err, sizeof err), GRIND_OK);
  CHECK(cfg.dx_m == -1);
  grind_runconf_free(&c);

  struct { const char* text; int rc; const char* parts[3]; } bad[] = {
      {"cfg.dt_s = 1e-5\ncfg.dx_m = -1\n", GRIND_EINVAL, {"t.conf:2:", "cfg.dx_m", "-1"}},
      {"cfg.mu = abc\n", GRIND_EINVAL, {"t.conf:1:", "cfg.mu", "'abc'"}},
      {"cfg.mu = 1 2\n", GRIND_EINVAL, {"t.conf:1:", "cfg.mu", "one finite number"}},
      {"cfg.dt_s = inf\n", GRIND_EINVAL, {"t.conf:1:", "cfg.dt_s", "inf"}},
      {"cfg.wheel_spin = 0\n", GRIND_EINVAL, {"t.conf:1:", "cfg.wheel_spin", "1 or -1"}},
      {"x = 1\ncfg.dt = 1e-5\n", GRIND_EINVAL, {"t.conf:2:", "cfg.dt:", "cfg.dt_s"}},
      {"cfg.dt_s = 1e-5\n\ncfg.dt_s = 2e-5\n", GRIND_EINVAL, {"t.conf:3:", "cfg.dt_s", "line 1"}},
      /* a default that the file's other keys make wrong: named, and said to be the default */
      {"cfg.wheel_width_m = 1e-4\n", GRIND_EINVAL, {"t.conf", "cfg.dx_m", "default"}},
  };
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    CHECK_EQ_INT(parse(&c, bad[i].text), GRIND_OK);
    err[0] = 0;
    CHECK_EQ_INT(grind_runconf_model(&c, &m, err, sizeof err), bad[i].rc);
    CHECK_MSG(bad[i].parts[0], bad[i].parts[1], bad[i].parts[2]);
    grind_runconf_free(&c);
  }
}

/* ---- passes ------------------------------------------------------------------------- */

static void test_passes(void) {
  grind_runconf c;
  grind_pass* p = NULL;
  int n = -1;
  CHECK_EQ_INT(parse(&c, "pass = 0x0p+0 -0x1.47ae147ae147bp-7 0x1.5555555555555p-4 "
                         "0x1.14d5d4d2d3e1cp+7 1\nother = 1\npass = 0 -0.02 0.08333 138.4 -1\n"),
               GRIND_OK);
  CHECK_EQ_INT(grind_runconf_passes(&c, &p, &n, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(n, 2);
  if (p && n == 2) {
    CHECK(same_bits(p[0].z_m, -0x1.47ae147ae147bp-7) && p[0].direction == 1);
    CHECK(same_bits(p[0].table_speed_m_per_s, 0x1.5555555555555p-4));
    CHECK(same_bits(p[0].omega_rad_per_s, 0x1.14d5d4d2d3e1cp+7));
    CHECK(same_bits(p[1].z_m, -0.02) && p[1].direction == -1);
  }
  free(p);
  grind_runconf_free(&c);

  const char* bad[][2] = {
      {"cfg.dt_s = 1e-5\npass = 0 0 nan 1 1\n", "t.conf:2:"},
      {"pass = 0 0 1 1 1\npass = 0 0 -1 1 1\n", "t.conf:2:"},
      {"pass = 0 0 1 0 1\n", "t.conf:1:"},
      {"pass = 0 0 1 1 0\n", "t.conf:1:"},
      {"pass = 0 0 1 1\n", "t.conf:1:"},
      {"x = 1\n", "no 'pass"},
  };
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    CHECK_EQ_INT(parse(&c, bad[i][0]), GRIND_OK);
    err[0] = 0;
    p = (grind_pass*)&c;   /* must be reset */
    CHECK_EQ_INT(grind_runconf_passes(&c, &p, &n, err, sizeof err), GRIND_EINVAL);
    CHECK(p == NULL && n == 0);
    CHECK_MSG(bad[i][1], "pass");
    grind_runconf_free(&c);
  }
}

/* ---- structure ---------------------------------------------------------------------- */

/* A model for the structure's dt (the default configuration). */
static grind_model model(void) {
  grind_config cfg;
  grind_config_default(&cfg);
  grind_model m;
  if (grind_model_make(&cfg, &m, err, sizeof err) != GRIND_OK) fprintf(stderr, "%s\n", err);
  return m;
}

static const char* MODAL =
    "machine.kind = modal\n"
    "machine.method = 1\n"
    "machine.diverge_limit_m = 0x1.0624dd2f1a9fcp-10\n"
    "machine.D = 0 0 0 0x1.1e54c672874dbp-25\n"
    "mode = 0 0 500 0.05 50 0 1 0 0 0 0\n"
    "mode = 1 1 900 0.02 0 0 0 1e-3 0 0 2e-3\n";

static void made(const char* text, int nstates, double limit) {
  grind_model m = model();
  grind_runconf c;
  grind_dyn* dyn = (grind_dyn*)&c;   /* must be set */
  double lim = -1;
  CHECK_EQ_INT(parse(&c, text), GRIND_OK);
  int rc = grind_runconf_structure(&c, &m, &dyn, &lim, err, sizeof err);
  CHECK_EQ_INT(rc, GRIND_OK);
  if (rc != GRIND_OK) fprintf(stderr, "    %s\n", err);
  if (nstates == 0) CHECK(dyn == NULL);
  else CHECK(dyn != NULL && grind_dyn_nstates(dyn) == nstates);
  CHECK(same_bits(lim, limit));
  grind_dyn_free(rc == GRIND_OK ? dyn : NULL);
  grind_runconf_free(&c);
}

static void refused(const char* text, int code, const char* a, const char* b, const char* c3) {
  grind_model m = model();
  grind_runconf c;
  grind_dyn* dyn = (grind_dyn*)&c;
  double lim;
  CHECK_EQ_INT(parse(&c, text), GRIND_OK);
  err[0] = 0;
  CHECK_EQ_INT(grind_runconf_structure(&c, &m, &dyn, &lim, err, sizeof err), code);
  CHECK(dyn == NULL);
  CHECK_MSG(a, b, c3);
  grind_runconf_free(&c);
}

static void test_structure(void) {
  made("cfg.dt_s = 1e-5\n", 0, 1e-3);                                /* absent: rigid */
  made("machine.kind = none\nmachine.diverge_limit_m = 5\n", 0, 1e-3); /* read with one */
  made(MODAL, 2 + 4, 0x1.0624dd2f1a9fcp-10);  /* a mass mode (2), a rank-2 residue (4) */
  made("machine.kind = dense\nmachine.D = 0 0 0 0\ndense.n = 2\ndense.A = -1 0 0 -2\n"
       "dense.B = 1 0 0 1\ndense.C = 1 0 0 1\n", 2, 1e-3);
  made("machine.kind = sparse\nmachine.D = 0 0 0 1e-9\nsparse.n = 2\nsparse.nnz = 2\n"
       "sparse.rowptr = 0 1 2\nsparse.colind = 0 1\nsparse.values = -1 -2\n"
       "sparse.B = 1 0 0 1\nsparse.C = 1 0 0 1\n", 2, 1e-3);

  refused("machine.kind = bogus\n", GRIND_EINVAL, "t.conf:1:", "machine.kind = 'bogus'",
          "none, modal, dense, sparse");
  refused("machine.kind = modal\nmachine.kind = dense\n", GRIND_EINVAL, "t.conf:2:",
          "machine.kind", "given again");
  refused("machine.kind = modal\n", GRIND_EINVAL, "t.conf", "machine.D missing", "modal");
  refused("machine.kind = modal\nmachine.D = 0 0 0\n", GRIND_EINVAL, "t.conf:2:", "machine.D",
          "3 given");
  refused("machine.kind = modal\nmachine.method = 7\nmachine.D = 0 0 0 0\n", GRIND_EINVAL,
          "t.conf:2:", "machine.method = '7'", "0 to 3");
  refused("machine.kind = modal\nmachine.method = 1.5\nmachine.D = 0 0 0 0\n", GRIND_EINVAL,
          "t.conf:2:", "machine.method", "whole");
  refused("machine.kind = modal\nmachine.diverge_limit_m = 0\nmachine.D = 0 0 0 0\n",
          GRIND_EINVAL, "t.conf:2:", "machine.diverge_limit_m", "positive");
  refused("machine.kind = modal\nmachine.D = 0 0 0 0\nmode = 2 0 500 0.05 50 0 1 0 0 0 0\n",
          GRIND_EINVAL, "t.conf:3:", "mode = '2 0 500", "body (0 wheel, 1 workpiece)");
  refused("machine.kind = modal\nmachine.D = 0 0 0 0\nmode = 0 0 500 0.05 50 0 1 0 0 0\n",
          GRIND_EINVAL, "t.conf:3:", "mode", "11");
  /* a value only grind_dyn_make refuses: its message, at the mode's line */
  refused("machine.kind = modal\nmachine.D = 0 0 0 0\nmode = 0 0 500 0.05 50 0 1 0 0 0 0\n"
          "mode = 0 0 500 -0.05 50 0 1 0 0 0 0\n", GRIND_EINVAL, "t.conf:4:", "mode 1", "zeta");
  refused("machine.kind = dense\nmachine.D = 0 0 0 0\n", GRIND_EINVAL, "t.conf",
          "dense.n missing", "machine.kind = dense");
  refused("machine.kind = dense\nmachine.D = 0 0 0 0\ndense.n = 2.5\n", GRIND_EINVAL,
          "t.conf:3:", "dense.n = '2.5'", "1 to 4096");
  refused("machine.kind = dense\nmachine.D = 0 0 0 0\ndense.n = 2\ndense.A = -1 0 0\n",
          GRIND_EINVAL, "t.conf:4:", "dense.A", "4 finite numbers (3 given)");
  refused("machine.kind = dense\nmachine.D = 0 0 0 0\ndense.n = 2\ndense.A = -1 0 0 -2\n"
          "dense.B = 1 0 0 1\n", GRIND_EINVAL, "t.conf", "dense.C missing", "dense");
  refused("machine.kind = dense\nmachine.D = 0 0 0 0\ndense.n = 2\ndense.A = -1 0 0 nan\n"
          "dense.B = 1 0 0 1\ndense.C = 1 0 0 1\n", GRIND_EINVAL, "t.conf:4:", "dense.A",
          "not finite");
  refused("machine.kind = sparse\nmachine.D = 0 0 0 0\nsparse.n = 2\nsparse.nnz = 5\n",
          GRIND_EINVAL, "t.conf:4:", "sparse.nnz = '5'", "1 to 4");
  refused("machine.kind = sparse\nmachine.D = 0 0 0 0\nsparse.n = 2\nsparse.nnz = 2\n"
          "sparse.rowptr = 0 1 2\nsparse.colind = 0 2\n", GRIND_EINVAL, "t.conf:6:",
          "sparse.colind: entry 1 = 2", "0 to 1");
  refused("machine.kind = sparse\nmachine.D = 0 0 0 0\nsparse.n = 2\nsparse.nnz = 2\n"
          "sparse.rowptr = 0 1.5 2\n", GRIND_EINVAL, "t.conf:5:", "sparse.rowptr: entry 1",
          "whole");
}

/* The loop and its effects (grind_runconf_loop): the structure, the divergence limit and
 * the effect lines in file order with their values in SI (the key values times the unit's
 * factor, written out here); a bad effect line and a full table are refused naming the
 * line; nothing is left made. */
static void test_loop(void) {
  const char* text =
      "cfg.dt_s = 0x1.4f8b588e368f1p-17\n"
      "machine.kind = modal\n"
      "machine.diverge_limit_m = 0x1.0624dd2f1a9fcp-9\n"
      "machine.D = 0 0 0 0x1.1e54c672874dbp-25\n"
      "mode = 0 0 500 0.05 50 0 1 0 0 0 0\n"
      "effect = servo kv_per_s=0x1p+4 velocity_bandwidth_hz=200 feedforward=1 max_velocity_m_per_min=15\n"
      "effect = unbalance eccentricity_um=80 wheel_mass_kg=30\n"
      "effect = runout amplitude_um=1 phase_deg=90\n";
  grind_runconf c;
  grind_model m;
  static grind_loop_model lm;
  grind_dyn* dyn = NULL;
  CHECK(grind_runconf_parse(&c, text, strlen(text), "d.conf", err, sizeof err) == 0);
  CHECK(grind_runconf_model(&c, &m, err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_loop(&c, &m, &lm, &dyn, err, sizeof err), GRIND_OK);
  CHECK(dyn != NULL && lm.dyn == dyn && lm.neffects == 3);
  CHECK(lm.diverge_limit_m == 0x1.0624dd2f1a9fcp-9);
  CHECK(!strcmp(lm.effects[0].desc->name, "servo") && lm.effects[0].p[0] == 16 &&
        lm.effects[0].p[3] == 15 * (1.0 / 60.0));
  CHECK(!strcmp(lm.effects[1].desc->name, "unbalance") && lm.effects[1].p[0] == 80 * 1e-6 &&
        lm.effects[1].p[1] == 30);
  CHECK(lm.effects[2].p[1] == 90 * (M_PI / 180.0));
  grind_dyn_free(dyn);
  grind_runconf_free(&c);

  const char* bad = "machine.kind = none\neffect = unbalance eccentricity_um=-1\n";
  CHECK(grind_runconf_parse(&c, bad, strlen(bad), "d.conf", err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_loop(&c, &m, &lm, &dyn, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "d.conf:2:") && strstr(err, "effects.unbalance.eccentricity_um") && !dyn);
  grind_runconf_free(&c);

  /* a 17th effect: refused naming its line, never dropped */
  char many[4096] = "machine.kind = none\n";
  for (int i = 0; i <= GRIND_LOOP_MAX_EFFECTS; i++) strcat(many, "effect = runout\n");
  CHECK(grind_runconf_parse(&c, many, strlen(many), "d.conf", err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_loop(&c, &m, &lm, &dyn, err, sizeof err), GRIND_ERANGE);
  CHECK(strstr(err, "d.conf:18:") && strstr(err, "all taken"));
  grind_runconf_free(&c);

  /* the structure's refusals come with the key; nothing is left made */
  const char* badm = "machine.kind = modal\nmachine.D = 0 0 0 0\nmode = 0 0 500 0.05\n";
  CHECK(grind_runconf_parse(&c, badm, strlen(badm), "d.conf", err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_loop(&c, &m, &lm, &dyn, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "d.conf:3:") && strstr(err, "mode") && !dyn);
  grind_runconf_free(&c);
}

/* The setpoint source: the programme of the pass lines, or a table of pose lines. */
static void test_source(void) {
  grind_runconf c;
  grind_model m;
  grind_runconf_source rs;
  const char* prog = "pass = 0 -1e-5 0x1.5555555555555p-4 138 1\npass = 0 -2e-5 0x1.5555555555555p-4 138 -1\n";
  CHECK(grind_runconf_parse(&c, prog, strlen(prog), "d.conf", err, sizeof err) == 0);
  CHECK(grind_runconf_model(&c, &m, err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_source_make(&c, &m, &rs, err, sizeof err), GRIND_OK);
  CHECK(!strcmp(rs.src.name, "programme") && rs.programme.npasses == 2);
  grind_runconf_source_free(&rs);
  grind_runconf_free(&c);
  const char* tab = "source.datum_z_m = -1e-5\npose = 0 0.001 -1e-5 138\npose = 0 0.0011 -1e-5 138\n";
  CHECK(grind_runconf_parse(&c, tab, strlen(tab), "d.conf", err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_source_make(&c, &m, &rs, err, sizeof err), GRIND_OK);
  grind_setpoint sp;
  CHECK(!strcmp(rs.src.name, "table") && rs.table.n == 2 && rs.table.datum_z_m == -1e-5);
  CHECK(rs.src.next(rs.src.self, 1, &sp) == 1 && sp.cmd.y_m == 0.0011);
  grind_runconf_source_free(&rs);
  grind_runconf_free(&c);
  const char* both = "pass = 0 -1e-5 0.08 138 1\npose = 0 0.001 -1e-5 138\n";
  CHECK(grind_runconf_parse(&c, both, strlen(both), "d.conf", err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_source_make(&c, &m, &rs, err, sizeof err), GRIND_EINVAL);
  grind_runconf_free(&c);
  const char* badp = "pose = 0 0.001 -1e-5 0\n";
  CHECK(grind_runconf_parse(&c, badp, strlen(badp), "d.conf", err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_source_make(&c, &m, &rs, err, sizeof err), GRIND_EINVAL);
  CHECK(strstr(err, "d.conf:1:") && strstr(err, "omega_rad_per_s > 0"));
  grind_runconf_free(&c);
}

/* The source's return (return.time_s, return.clear_z_m) made, or refused with a message
 * holding a and b. */
static void return_refused(const char* text, const char* a, const char* b) {
  grind_runconf c;
  grind_model m;
  grind_runconf_source rs;
  CHECK(grind_runconf_parse(&c, text, strlen(text), "r.conf", err, sizeof err) == 0);
  CHECK(grind_runconf_model(&c, &m, err, sizeof err) == 0);
  err[0] = 0;
  CHECK_EQ_INT(grind_runconf_source_make(&c, &m, &rs, err, sizeof err), GRIND_EINVAL);
  if (!strstr(err, a) || !strstr(err, b)) {
    fprintf(stderr, "    message: %s\n    wanted: '%s' and '%s'\n", err, a, b);
    CHECK(0);
  }
  grind_runconf_free(&c);
}

#define PROG "pass = 0 -1e-5 0x1.5555555555555p-4 138 1\npass = 0 -2e-5 0x1.5555555555555p-4 138 1\n"

static void test_return(void) {
  grind_runconf c;
  grind_model m;
  grind_runconf_source rs;
  grind_return r = {-1, -1};
  /* absent: none */
  CHECK(grind_runconf_parse(&c, PROG, strlen(PROG), "r.conf", err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_return(&c, &r, err, sizeof err), GRIND_OK);
  CHECK(r.time_s == 0 && r.clear_z_m == 0);
  grind_runconf_free(&c);
  /* 0.125 s at 1.0000000000000000208e-3 m, bit for bit, in the programme source */
  const char* ok = PROG "return.time_s = 0x1p-3\nreturn.clear_z_m = 0x1.0624dd2f1a9fcp-10\n";
  CHECK(grind_runconf_parse(&c, ok, strlen(ok), "r.conf", err, sizeof err) == 0);
  CHECK(grind_runconf_model(&c, &m, err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_source_make(&c, &m, &rs, err, sizeof err), GRIND_OK);
  CHECK(same_bits(rs.programme.ret.time_s, 0x1p-3));
  CHECK(same_bits(rs.programme.ret.clear_z_m, 0x1.0624dd2f1a9fcp-10));
  CHECK_EQ_INT(rs.programme.return_steps, (int64_t)ceil(0.125 / m.cfg.dt_s));
  CHECK_EQ_INT(rs.programme.first[1] - rs.programme.return_first[0],
               rs.programme.return_steps);
  CHECK_EQ_INT(rs.programme.first[2], rs.programme.return_first[1]);   /* none after the last */
  grind_runconf_source_free(&rs);
  grind_runconf_free(&c);
  /* time_s = 0: the programme without a return (a clearance may be given or not) */
  const char* zero = PROG "return.time_s = 0\n";
  CHECK(grind_runconf_parse(&c, zero, strlen(zero), "r.conf", err, sizeof err) == 0);
  CHECK_EQ_INT(grind_runconf_source_make(&c, &m, &rs, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(rs.programme.return_steps, 0);
  CHECK_EQ_INT(rs.programme.first[1], rs.programme.return_first[0]);
  grind_runconf_source_free(&rs);
  grind_runconf_free(&c);
  /* bad values: the file:line, the key, the value and what is allowed */
  return_refused(PROG "return.time_s = -1\nreturn.clear_z_m = 1e-3\n",
                 "r.conf:3: return.time_s = '-1'", "allowed: one finite number >= 0");
  return_refused(PROG "return.time_s = nan\nreturn.clear_z_m = 1e-3\n",
                 "r.conf:3: return.time_s = 'nan'", "allowed: one finite number >= 0");
  return_refused(PROG "return.time_s = inf\nreturn.clear_z_m = 1e-3\n",
                 "r.conf:3: return.time_s = 'inf'", ">= 0");
  return_refused(PROG "return.time_s = two\nreturn.clear_z_m = 1e-3\n",
                 "r.conf:3: return.time_s = 'two'", "one finite number >= 0");
  return_refused(PROG "return.time_s = 1 2\nreturn.clear_z_m = 1e-3\n",
                 "r.conf:3: return.time_s = '1 2'", "one finite number");
  return_refused(PROG "return.time_s = 1\nreturn.clear_z_m = -1e-3\n",
                 "r.conf:4: return.clear_z_m = '-1e-3'", "allowed: one finite number > 0");
  return_refused(PROG "return.time_s = 1\nreturn.clear_z_m = x\n",
                 "r.conf:4: return.clear_z_m = 'x'", "> 0");
  return_refused(PROG "return.time_s = 1\n", "return.clear_z_m missing",
                 "return.time_s = '1' (line 3) needs it");
  return_refused(PROG "return.time_s = 1\nreturn.time_s = 2\nreturn.clear_z_m = 1e-3\n",
                 "r.conf:4: return.time_s given again", "allowed: once");
  return_refused(PROG "return.time = 1\n", "r.conf:3: return.time: not a key",
                 "allowed: return.time_s, return.clear_z_m");
  /* what depends on the strokes: a clearance under a stroke, a return too short */
  return_refused("pass = 0 2e-3 0x1.5555555555555p-4 138 1\n" PROG
                 "return.time_s = 1\nreturn.clear_z_m = 1e-3\n",
                 "r.conf:5: return.clear_z_m = 0.001", "above every stroke's depth (stroke 0");
  return_refused(PROG "return.time_s = 1e-3\nreturn.clear_z_m = 1e-3\n",
                 "r.conf:3: return.time_s = 0.001: the return after stroke 0 would move",
                 "allowed: at most 10 mm a step");
  /* a table of poses has no strokes to return between */
  return_refused("pose = 0 0.001 -1e-5 138\nreturn.time_s = 1\nreturn.clear_z_m = 1e-3\n",
                 "r.conf:2: return.time_s = '1' with 'pose' lines", "a programme of passes");
}

int main(int argc, char** argv) {
  const char* which = argc > 1 ? argv[1] : "all";
  if (!mkdtemp(dir)) {
    perror("mkdtemp");
    return 1;
  }
  int all = !strcmp(which, "all");
  if (all || !strcmp(which, "lines")) test_lines();
  if (all || !strcmp(which, "hash")) test_hash();
  if (all || !strcmp(which, "numbers")) test_numbers();
  if (all || !strcmp(which, "model")) test_model();
  if (all || !strcmp(which, "passes")) test_passes();
  if (all || !strcmp(which, "structure")) test_structure();
  char path[600];
  path_of(path, sizeof path, "run.conf");
  remove(path);
  rmdir(dir);
  test_loop();
  test_source();
  test_return();
  return check_status();
}
