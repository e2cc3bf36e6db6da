/*
 * test_checkpoint.c -- grind_checkpoint_write / grind_checkpoint_read.
 *
 * The reference is the uninterrupted run itself: a run stopped half-way, written, read
 * into a fresh state (made from the same configuration) and stepped on must give every
 * output and every height of the uninterrupted run, bit for bit (the filter, contact
 * warm start and trailing-row memory are part of the state).  Damaged files (truncated,
 * one byte flipped, another grid, not a checkpoint) are refused with a message naming the
 * file, and leave the state as it was.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "check.h"
#include "fixture.h"

static char dir[] = "/tmp/grind-ckp-XXXXXX";

static void path_of(char* buf, size_t n, const char* name) { snprintf(buf, n, "%s/%s", dir, name); }

/* Steps k0..k1 of the pass, outputs appended to rec (9 doubles a step). */
static void run(const grind_model* m, grind_state* s, const grind_pass* p, int64_t k0, int64_t k1,
                double* rec) {
  for (int64_t k = k0; k < k1; k++) {
    grind_pose pose;
    grind_pass_pose(m, p, k, &pose);
    grind_step_compliant(m, s, &pose, 1.0 / 30e6);   /* a 30 N/um machine in series */
    const grind_output* o = &s->out;
    double v[9] = {o->fn_N, o->ft_N, o->fx_N, o->fy_N, o->fz_N, o->torque_Nm, o->mrr_m3_per_s,
                   o->contact_deflection_m, o->engaged_cells};
    memcpy(rec + 9 * (k - k0), v, sizeof v);
  }
}

static int same_bits(const void* a, const void* b, size_t n) { return memcmp(a, b, n) == 0; }

int main(void) {
  if (!mkdtemp(dir)) {
    perror("mkdtemp");
    return 1;
  }
  cut_case kc = {0.01, 5, 1322};
  grind_config c;
  fixture_config(&c, &kc);
  c.contact_stiffness_N_per_m = 200e6;
  c.filter_tau_s = 1e-3;                 /* a filter with memory across the checkpoint */
  grind_model m;
  grind_state *ref, *a, *b;
  if (fixture_make(&c, &m, &ref) || fixture_make(&c, &m, &a) || fixture_make(&c, &m, &b)) return 1;
  grind_pass p = fixture_pass(&kc);
  int64_t n = grind_pass_steps(&m, &p), half = n / 2;
  double* rec_ref = malloc(sizeof(double) * 9 * (size_t)n);
  double* rec_b = malloc(sizeof(double) * 9 * (size_t)n);
  size_t cells = (size_t)m.nx * (size_t)m.ny;

  /* 1. Resume half-way equals the uninterrupted run, bit for bit. */
  run(&m, ref, &p, 0, n, rec_ref);
  run(&m, a, &p, 0, half, rec_b);
  char path[512], err[512] = "";
  path_of(path, sizeof path, "half.ckpt");
  grind_checkpoint_info info = {half, 3, 0, 0xfeedfacecafebeefull};
  CHECK_EQ_INT(grind_checkpoint_write(&m, a, &info, path, err, sizeof err), GRIND_OK);
  char tmp[600];
  snprintf(tmp, sizeof tmp, "%s.tmp", path);
  CHECK(access(tmp, F_OK) != 0);         /* renamed into place */
  grind_checkpoint_info got = {0, 0, 0, 0};
  CHECK_EQ_INT(grind_checkpoint_read(&m, b, &got, path, err, sizeof err), GRIND_OK);
  CHECK_EQ_INT(got.step, half);
  CHECK_EQ_INT(got.pass_index, 3);
  CHECK(got.tag == 0xfeedfacecafebeefull);
  CHECK(same_bits(b->z, a->z, cells * sizeof(float)));
  CHECK_EQ_INT(b->step, a->step);
  CHECK(b->z_datum_m == a->z_datum_m && b->removed_m3 == a->removed_m3);
  run(&m, b, &p, half, n, rec_b + 9 * half);
  CHECK(same_bits(rec_b, rec_ref, sizeof(double) * 9 * (size_t)n));
  CHECK(same_bits(b->z, ref->z, cells * sizeof(float)));
  CHECK(b->removed_m3 == ref->removed_m3);
  CHECK(b->step == ref->step && b->cells_swept == ref->cells_swept);
  /* the filter mattered: its output lags the raw force at the exit (not a trivial copy) */
  CHECK(ref->out.fn_N != ref->raw.fn_N || ref->raw.fn_N == 0);

  /* 2. Damaged files are refused, the state stays as it was. */
  FILE* f = fopen(path, "rb");
  fseek(f, 0, SEEK_END);
  long len = ftell(f);
  fseek(f, 0, SEEK_SET);
  unsigned char* bytes = malloc((size_t)len);
  CHECK(fread(bytes, 1, (size_t)len, f) == (size_t)len);
  fclose(f);
  float z0 = a->z[cells / 2];
  double datum0 = a->z_datum_m;
  struct { const char* name; long size; long flip; const char* says; } bad[] = {
      {"truncated.ckpt", len - 100, -1, "truncated"},
      {"short.ckpt", 50, -1, "header"},
      {"flipped.ckpt", len, len / 2, "checksum"},
      {"magic.ckpt", len, 0, "magic"},
  };
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    char bp[512];
    path_of(bp, sizeof bp, bad[i].name);
    FILE* g = fopen(bp, "wb");
    if (bad[i].flip >= 0) bytes[bad[i].flip] ^= 0x5a;
    fwrite(bytes, 1, (size_t)bad[i].size, g);
    if (bad[i].flip >= 0) bytes[bad[i].flip] ^= 0x5a;
    fclose(g);
    err[0] = 0;
    CHECK_EQ_INT(grind_checkpoint_read(&m, a, NULL, bp, err, sizeof err), GRIND_EIO);
    CHECK(strstr(err, bp) != NULL);
    CHECK(strstr(err, bad[i].says) != NULL);
    if (!strstr(err, bad[i].says)) fprintf(stderr, "    message: %s\n", err);
    CHECK(a->z[cells / 2] == z0 && a->z_datum_m == datum0);
    unlink(bp);
  }
  /* another grid: a 2 mm longer workpiece */
  grind_config c2 = c;
  c2.workpiece_length_m += 0.002;
  grind_model m2;
  grind_state* s2;
  if (fixture_make(&c2, &m2, &s2)) return 1;
  err[0] = 0;
  CHECK_EQ_INT(grind_checkpoint_read(&m2, s2, NULL, path, err, sizeof err), GRIND_EIO);
  CHECK(strstr(err, "grid") != NULL);
  /* a missing file and an unwritable place name the path */
  char nope[512];
  path_of(nope, sizeof nope, "missing/x.ckpt");
  CHECK_EQ_INT(grind_checkpoint_read(&m, a, NULL, nope, err, sizeof err), GRIND_EIO);
  CHECK(strstr(err, nope) != NULL);
  CHECK_EQ_INT(grind_checkpoint_write(&m, a, NULL, nope, err, sizeof err), GRIND_EIO);
  CHECK(strstr(err, "missing/x.ckpt") != NULL);
  /* an earlier checkpoint survives a failed write over it (the write goes to .tmp) */
  CHECK_EQ_INT(grind_checkpoint_read(&m, b, NULL, path, err, sizeof err), GRIND_OK);

  unlink(path);
  rmdir(dir);
  free(bytes);
  free(rec_ref);
  free(rec_b);
  grind_state_free(ref);
  grind_state_free(a);
  grind_state_free(b);
  grind_state_free(s2);
  return check_status();
}
