/*
 * fuzz_checkpoint.c -- the checkpoint reader (libgrind/src/checkpoint.c) on any file, for
 * a small model (4 x 5 cells), then a few process steps on the state it loaded.
 *
 * The input's first byte is the harness's, not the file's: bit 0 set, the last 8 bytes
 * of the file are overwritten by the FNV-1a checksum of the rest (grind.h,
 * "Checkpoints"), so that the fuzzer reaches what the reader checks after the checksum
 * (finite heights, the scalars' ranges) and what the step does with a loaded state; a
 * random file almost never has a right checksum.  A refused file must leave the state
 * unchanged and say why.
 */
#define _GNU_SOURCE /* memfd_create */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

#include "fuzz_common.h"
#include "grind/grind.h"

static grind_model model;
static grind_state *state, *fresh;

static void init(void) {
  grind_config cfg;
  grind_config_default(&cfg);
  cfg.wheel_diameter_m = 0.02;
  cfg.wheel_width_m = 0.004;
  cfg.workpiece_length_m = 0.004; /* 4 cells of 1 mm */
  cfg.workpiece_width_m = 0.005;  /* 5 cells of 1 mm */
  cfg.dx_m = 1e-3;
  cfg.dy_m = 1e-3;
  cfg.dt_s = 1e-3;
  char err[256];
  if (grind_model_make(&cfg, &model, err, sizeof err) != 0 ||
      !(state = grind_state_make(&model, err, sizeof err)) ||
      !(fresh = grind_state_make(&model, err, sizeof err))) {
    fprintf(stderr, "fuzz_checkpoint: cannot make the model: %s\n", err);
    abort();
  }
  /* The seeds (README.md): GRIND_FUZZ_WRITE_SEED=FILE writes a checkpoint of this model
   * after a few cutting steps, the file the reader must accept. */
  const char* seed = getenv("GRIND_FUZZ_WRITE_SEED");
  if (seed) {
    grind_pose p = {0.0, 0.0, -2e-5, 100.0};
    for (int k = 0; k < 4; k++, p.y_m += cfg.dy_m) (void)grind_step(&model, state, &p);
    grind_checkpoint_info info = {7, 1, 0, 0x1234};
    if (grind_checkpoint_write(&model, state, &info, seed, err, sizeof err) != 0) {
      fprintf(stderr, "fuzz_checkpoint: %s\n", err);
      abort();
    }
  }
}

int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (!state) init();
  if (size < 1) return 0;
  int fix = data[0] & 1;
  data++;
  size--;
  unsigned char* file = malloc(size ? size : 1);
  memcpy(file, data, size);
  if (fix && size >= 8) {
    uint64_t h = 1469598103934665603ull;
    for (size_t i = 0; i < size - 8; i++) h = (h ^ file[i]) * 1099511628211ull;
    memcpy(file + size - 8, &h, 8);
  }
  int fd = memfd_create("fuzz.ckp", 0);
  if (fd < 0 || write(fd, file, size) != (ssize_t)size) abort();
  free(file);
  char path[64];
  snprintf(path, sizeof path, "/proc/self/fd/%d", fd);

  grind_state_reset(&model, state);
  grind_state_copy(&model, fresh, state);
  grind_checkpoint_info info;
  char err[512] = "";
  int rc = grind_checkpoint_read(&model, state, &info, path, err, sizeof err);
  close(fd);
  if (rc != 0) {
    if (!err[0]) abort(); /* a refusal says why */
    size_t cells = (size_t)model.nx * (size_t)model.ny;
    if (memcmp(state->z, fresh->z, cells * sizeof(float)) != 0 ||
        state->step != fresh->step || state->removed_m3 != fresh->removed_m3)
      abort(); /* and leaves the state as it was */
    return 0;
  }
  /* a loaded state: heights finite, then it must step without harm */
  for (int i = 0; i < model.nx * model.ny; i++)
    if (!isfinite(state->z[i])) abort();
  grind_pose p = {0.0, 0.002, -1e-5, 100.0};
  for (int k = 0; k < 3; k++) {
    (void)grind_step(&model, state, &p);
    p.y_m += model.cfg.dy_m;
  }
  return 0;
}
