/*
 * table.c -- a table of doubles written as CSV text (grind_table_write_csv): the tools'
 * forces.csv and waviness.csv, formatted here rather than value by value in Python (half a
 * million values for one reference pass).
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

/* One value into p (room for 40 bytes): %.{digits}g as Python's '%.{digits}g' prints it
 * (nan, inf, -inf), or the integer part as '%d' does. */
static int put(char* p, double v, int integer, int digits) {
  if (isnan(v)) return (int)(memcpy(p, "nan", 3), 3);
  if (isinf(v)) return v > 0 ? (int)(memcpy(p, "inf", 3), 3) : (int)(memcpy(p, "-inf", 4), 4);
  if (integer && fabs(v) < 9.2e18) return snprintf(p, 40, "%lld", (long long)v);
  return snprintf(p, 40, "%.*g", digits, v);
}

int grind_table_write_csv(const char* path, const char* header, const double* rows,
                          int64_t nrows, int ncols, const unsigned char* integer, int digits,
                          char* err, size_t errsz) {
  if (!path || !rows || nrows < 0 || ncols < 1 || ncols > 10000 || digits < 1 || digits > 17)
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_table_write_csv: bad arguments "
                      "(%lld rows of %d columns, %d digits)", (long long)nrows, ncols, digits);
  FILE* f = fopen(path, "w");
  if (!f) return grind_fail(err, errsz, GRIND_EIO, "%s: %s", path, strerror(errno));
  size_t cap = 1 << 20, n = 0, row_max = (size_t)ncols * 41 + 2;
  char* buf = malloc(cap);
  int rc = 0;
  if (!buf) {
    fclose(f);
    return grind_fail(err, errsz, GRIND_ENOMEM, "%s: out of memory", path);
  }
  if (header && fputs(header, f) == EOF) rc = -1;
  for (int64_t r = 0; r < nrows && rc == 0; r++) {
    const double* v = rows + r * ncols;
    for (int c = 0; c < ncols; c++) {
      if (c) buf[n++] = ',';
      n += (size_t)put(buf + n, v[c], integer && integer[c], digits);
    }
    buf[n++] = '\n';
    if (cap - n < row_max) {
      if (fwrite(buf, 1, n, f) != n) rc = -1;
      n = 0;
    }
  }
  if (rc == 0 && n && fwrite(buf, 1, n, f) != n) rc = -1;
  free(buf);
  int e = errno;
  if (fclose(f) != 0 && rc == 0) {
    rc = -1;
    e = errno;
  }
  if (rc) return grind_fail(err, errsz, GRIND_EIO, "%s: %s", path, strerror(e ? e : EIO));
  return GRIND_OK;
}
