/*
 * test_runconf_oom.c -- every out-of-memory path of the run configuration (grind/runconf.h)
 * says so: GRIND_ENOMEM and a message, never a bare -1 or a crash.
 *
 * Linked against the static library with the allocator of alloc_count.h: each call is
 * repeated with its 1st, 2nd, ... allocation failing until one run needs no more than
 * were allowed; every failing run must return GRIND_ENOMEM with a message naming the file
 * and saying "out of memory", and leave its outputs empty.  That includes the allocations
 * of grind_dyn_make (the structure is made inside grind_runconf_structure).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "grind/runconf.h"

#include "alloc_count.h"

static char err[1000];

typedef int (*call_fn)(const char* text);

static grind_model model;

static int do_parse(const char* text) {
  grind_runconf c;
  int rc = grind_runconf_parse(&c, text, strlen(text), "oom.conf", err, sizeof err);
  if (rc < 0) CHECK(c.kv == NULL && c.text == NULL);
  grind_runconf_free(&c);
  return rc;
}

/* The call under test runs with the failures armed; the parse before it does not. */
static int parsed(const char* text, grind_runconf* c) {
  long armed = fail_at;
  fail_at = 0;
  int rc = grind_runconf_parse(c, text, strlen(text), "oom.conf", err, sizeof err);
  fail_at = armed;
  return rc;
}

static int do_passes(const char* text) {
  grind_runconf c;
  if (parsed(text, &c) < 0) return 1;
  grind_pass* p = NULL;
  int n = -1;
  int rc = grind_runconf_passes(&c, &p, &n, err, sizeof err);
  if (rc < 0) CHECK(p == NULL && n == 0);
  free(p);
  grind_runconf_free(&c);
  return rc;
}

static int do_structure(const char* text) {
  grind_runconf c;
  if (parsed(text, &c) < 0) return 1;
  grind_dyn* dyn = NULL;
  double lim;
  int rc = grind_runconf_structure(&c, &model, &dyn, &lim, err, sizeof err);
  if (rc < 0) CHECK(dyn == NULL);
  grind_dyn_free(dyn);
  grind_runconf_free(&c);
  return rc;
}

/* Fails the 1st, 2nd, ... allocation of f(text) until it needs no more; returns how many
 * allocations the successful run made. */
static long walk(const char* what, call_fn f, const char* text) {
  for (long k = 1; k < 100000; k++) {
    err[0] = 0;
    fail_at = k;
    int rc = f(text);
    long left = fail_at;
    fail_at = 0;
    if (left > 0) {   /* the k-th allocation never came: this run had all it asked for */
      CHECK_EQ_INT(rc, GRIND_OK);
      return k - 1;
    }
    if (rc != GRIND_ENOMEM || !strstr(err, "out of memory") || !strstr(err, "oom.conf")) {
      check_fail_(__FILE__, __LINE__, "an out-of-memory path without GRIND_ENOMEM and a message");
      fprintf(stderr, "    %s, allocation %ld failed: rc %d, message '%s'\n", what, k, rc, err);
    }
  }
  check_fail_(__FILE__, __LINE__, "never succeeded");
  return -1;
}

int main(void) {
  grind_config cfg;
  grind_config_default(&cfg);
  if (grind_model_make(&cfg, &model, err, sizeof err) != GRIND_OK) return 1;
  /* enough lines to grow the line table more than once */
  static char many[64 * 1024];
  size_t used = 0;
  for (int i = 0; i < 500; i++)
    used += (size_t)snprintf(many + used, sizeof many - used, "pass = 0 -1e-5 0.1 138 1\n");
  CHECK(walk("parse", do_parse, many) >= 4);
  CHECK(walk("passes", do_passes, many) >= 1);
  CHECK(walk("modal", do_structure,
             "machine.kind = modal\nmachine.D = 0 0 0 1e-9\n"
             "mode = 0 0 500 0.05 50 0 1 0 0 0 0\n"
             "mode = 1 1 900 0.02 0 0 0 1e-3 0 0 2e-3\n") >= 2);
  CHECK(walk("dense", do_structure,
             "machine.kind = dense\nmachine.D = 0 0 0 0\ndense.n = 2\ndense.A = -1 0 0 -2\n"
             "dense.B = 1 0 0 1\ndense.C = 1 0 0 1\n") >= 4);
  CHECK(walk("sparse", do_structure,
             "machine.kind = sparse\nmachine.D = 0 0 0 1e-9\nsparse.n = 2\nsparse.nnz = 2\n"
             "sparse.rowptr = 0 1 2\nsparse.colind = 0 1\nsparse.values = -1 -2\n"
             "sparse.B = 1 0 0 1\nsparse.C = 1 0 0 1\n") >= 8);
  return check_status();
}
