/*
 * main.c -- a downstream program on an installed libgrind: makes the paper's default
 * model on a 30 x 57 mm workpiece (given as run configuration text, grind/runconf.h),
 * takes one step with the wheel 10 um into the workpiece, and checks that the normal
 * force is positive and finite.  Exit 0 on success.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include <grind/grind.h>
#include <grind/runconf.h>

int main(void) {
  const char* text = "cfg.workpiece_length_m = 0x1.eb851eb851eb8p-6\n"   /* 0.030 */
                     "cfg.workpiece_width_m = 0.057\n";
  grind_runconf conf;
  grind_model model;
  char err[256] = "";
  int rc = grind_runconf_parse(&conf, text, strlen(text), "main.c", err, sizeof err);
  if (rc == GRIND_OK) rc = grind_runconf_model(&conf, &model, err, sizeof err);
  grind_runconf_free(&conf);
  if (rc != GRIND_OK) {
    fprintf(stderr, "grind_runconf_model: %s (%s)\n", err, grind_strerror(rc));
    return 1;
  }
  grind_state* s = grind_state_make(&model, err, sizeof err);
  if (!s) {
    fprintf(stderr, "grind_state_make: %s\n", err);
    return 1;
  }
  if (grind_sizeof_state() != sizeof(grind_state) ||
      grind_sizeof_model() != sizeof(grind_model)) {
    fprintf(stderr, "the installed header does not match the installed library\n");
    return 1;
  }
  const double pi = 3.14159265358979323846;
  const grind_pose pose = {0.0, 0.015, -1e-5, 2 * pi * 1322 / 60.0}; /* 1322 rpm */
  rc = grind_step(&model, s, &pose);
  const double fn = s->out.fn_N;
  grind_state_free(s);
  printf("libgrind %d.%d.%d: one step, Fn = %.3f N\n", GRIND_VERSION_MAJOR,
         GRIND_VERSION_MINOR, GRIND_VERSION_PATCH, fn);
  if (rc != GRIND_OK || !(isfinite(fn) && fn > 0)) {
    fprintf(stderr, "expected a positive force, got %g (rc %d)\n", fn, rc);
    return 1;
  }
  return 0;
}
