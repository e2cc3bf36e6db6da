/*
 * recorder.c -- grind-dynamicsd's record file (see dynd.h): one row of GRIND_REC_NCOLS
 * doubles per step, as grind_loop_run_pass writes them offline, buffered; cut back to a
 * step on a rollback.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <string.h>
#include <unistd.h>

#include "dynd.h"

int rec_open(recorder* r, const char* path, char* err, size_t errsz) {
  r->f = NULL;
  r->failed = 0;
  if (!path) return 0;
  if (!(r->f = fopen(path, "wb"))) {
    snprintf(err, errsz, "cannot write %s: %s", path, strerror(errno));
    return GRIND_EIO;
  }
  setvbuf(r->f, NULL, _IOFBF, 1 << 20);
  return 0;
}

void rec_row(recorder* r, const double* row) {
  if (r->f && fwrite(row, sizeof(double) * GRIND_REC_NCOLS, 1, r->f) != 1) r->failed = 1;
}

int rec_truncate(recorder* r, int64_t rows, char* err, size_t errsz) {
  if (!r->f) return 0;
  off_t at = (off_t)(rows * (int64_t)(GRIND_REC_NCOLS * sizeof(double)));
  if (fflush(r->f) != 0 || ftruncate(fileno(r->f), at) != 0 || fseek(r->f, 0, SEEK_END) != 0) {
    snprintf(err, errsz, "rollback: cannot truncate the record: %s", strerror(errno));
    return GRIND_EIO;
  }
  return 0;
}

int rec_close(recorder* r) {
  int rc = r->f && (fclose(r->f) != 0 || r->failed) ? GRIND_EIO : GRIND_OK;
  r->f = NULL;
  return rc;
}
