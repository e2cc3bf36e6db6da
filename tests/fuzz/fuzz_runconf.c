/*
 * fuzz_runconf.c -- the run-configuration parser (libgrind/src/runconf.c) on any bytes:
 * grind_runconf_parse, then everything the daemons and ./grind sim read from a parsed
 * file (the configuration, the model, the passes, the return, the structure, the loop
 * with its effects, the setpoint source, the checkpoint rule).  Each either succeeds or
 * refuses with a message; a sanitizer report or a refusal without a message is a bug.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_common.h"
#include "grind/runconf.h"

/* A refusal must say why. */
static void refused(int rc, const char* err, const char* what) {
  if (rc < 0 && !err[0]) {
    fprintf(stderr, "%s refused (%d) without a message\n", what, rc);
    abort();
  }
}

int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  grind_runconf c;
  char err[512] = "";
  int rc = grind_runconf_parse(&c, (const char*)data, size, "fuzz.conf", err, sizeof err);
  refused(rc, err, "grind_runconf_parse");
  if (rc < 0) return 0;
  if (grind_runconf_hash(&c) != c.hash) abort();
  for (int i = 0; i < c.n; i++) {
    double v[8];
    if (grind_runconf_count(&c, c.kv[i].key) < 1) abort();
    (void)grind_runconf_doubles(c.kv[i].value, v, 4);
    (void)grind_runconf_double_list(c.kv[i].value, v, 8);
  }
  grind_config cfg;
  err[0] = 0;
  refused(rc = grind_runconf_config(&c, &cfg, err, sizeof err), err, "grind_runconf_config");
  grind_model m;
  err[0] = 0;
  rc = grind_runconf_model(&c, &m, err, sizeof err);
  refused(rc, err, "grind_runconf_model");
  grind_pass* passes = NULL;
  int np = 0;
  err[0] = 0;
  int prc = grind_runconf_passes(&c, &passes, &np, err, sizeof err);
  refused(prc, err, "grind_runconf_passes");
  free(passes);
  grind_return ret;
  err[0] = 0;
  refused(grind_runconf_return(&c, &ret, err, sizeof err), err, "grind_runconf_return");
  int64_t every;
  err[0] = 0;
  refused(grind_runconf_checkpoint_every(&c, &every, err, sizeof err), err,
          "grind_runconf_checkpoint_every");
  if (rc == 0) {
    grind_dyn* dyn = NULL;
    double limit;
    err[0] = 0;
    refused(grind_runconf_structure(&c, &m, &dyn, &limit, err, sizeof err), err,
            "grind_runconf_structure");
    grind_dyn_free(dyn);
    grind_loop_model lm;
    dyn = NULL;
    err[0] = 0;
    refused(grind_runconf_loop(&c, &m, &lm, &dyn, err, sizeof err), err, "grind_runconf_loop");
    grind_dyn_free(dyn);
    grind_runconf_source src;
    err[0] = 0;
    int src_rc = grind_runconf_source_make(&c, &m, &src, err, sizeof err);
    refused(src_rc, err, "grind_runconf_source_make");
    if (src_rc == 0) grind_runconf_source_free(&src);
  }
  grind_runconf_free(&c);
  grind_runconf_free(&c); /* documented as safe twice */
  return 0;
}
