/*
 * table.c -- a table of doubles written as CSV text (grind_table_write_csv): the tools'
 * forces.csv and waviness.csv, formatted here rather than value by value in Python (half a
 * million values for one reference pass).
 */
#include <errno.h>
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

/* %.{digits}g of a finite v into p, byte for byte what glibc's printf writes, or
 * -1 when this cannot decide it and printf must (then it is called: the reference, and the
 * only code for the rare cases).  printf converts the exact binary value with
 * multi-precision arithmetic, about 0.45 us a value here, most of a forces.csv's time;
 * this scales |v| to digits significant digits with one long double (64-bit significand)
 * multiplication or division by an exact power of ten, |error| < 10^digits * 2^-64, and
 * rounds to the nearest integer unless the fraction is within tol of a half (a tie, or
 * too near one to tell), where it gives up.  The layout is C's %g: style e when the
 * exponent after rounding is < -4 or >= digits, else style f, trailing zeros and a bare
 * point removed, the exponent with at least two digits.  tests/c/test_table.c holds it
 * equal to snprintf over millions of values. */
static int fast_g(char* p, double v, int digits) {
#if LDBL_MANT_DIG >= 64
  static const long double P10[] = {
      1e0L,  1e1L,  1e2L,  1e3L,  1e4L,  1e5L,  1e6L,  1e7L,  1e8L,  1e9L,
      1e10L, 1e11L, 1e12L, 1e13L, 1e14L, 1e15L, 1e16L, 1e17L, 1e18L, 1e19L,
      1e20L, 1e21L, 1e22L, 1e23L, 1e24L, 1e25L, 1e26L, 1e27L}; /* exact: 5^27 < 2^64 */
  if (digits > 15) return -1;
  double a = fabs(v);
  if (!(a >= 1e-250 && a <= 1e250)) return -1;
  int e = (int)floor(log10(a)); /* the decimal exponent; log10 may be one off: checked */
  long double lo = P10[digits - 1], hi = P10[digits], m = 0;
  for (int tries = 0; tries < 2; tries++) {
    int k = digits - 1 - e; /* m = a * 10^k in [10^(digits-1), 10^digits) */
    if (k > 27 || k < -27) return -1;
    m = k >= 0 ? (long double)a * P10[k] : (long double)a / P10[-k];
    if (m < lo) e--;
    else if (m >= hi) e++;
    else break;
  }
  if (m < lo || m >= hi) return -1;
  long double fl = floorl(m), fr = m - fl;
  long double tol = hi * 0x1p-60L;
  if (fabsl(fr - 0.5L) <= tol) return -1;
  unsigned long long d = (unsigned long long)fl + (fr > 0.5L);
  if ((long double)d >= hi) { /* 9.99...95 rounded up to 10^digits */
    d /= 10;
    e++;
  }
  char dig[20];
  for (int i = digits - 1; i >= 0; i--, d /= 10) dig[i] = (char)('0' + d % 10);
  int nd = digits; /* significant digits after the trailing zeros go */
  while (nd > 1 && dig[nd - 1] == '0') nd--;
  char* q = p;
  if (v < 0) *q++ = '-';
  if (e < -4 || e >= digits) { /* style e */
    *q++ = dig[0];
    if (nd > 1) {
      *q++ = '.';
      memcpy(q, dig + 1, (size_t)(nd - 1));
      q += nd - 1;
    }
    *q++ = 'e';
    *q++ = e < 0 ? '-' : '+';
    int x = e < 0 ? -e : e;
    if (x >= 100) *q++ = (char)('0' + x / 100);
    *q++ = (char)('0' + x / 10 % 10);
    *q++ = (char)('0' + x % 10);
  } else if (e >= 0) { /* style f, integer part e + 1 digits */
    memcpy(q, dig, (size_t)(e + 1));
    q += e + 1;
    if (nd > e + 1) {
      *q++ = '.';
      memcpy(q, dig + e + 1, (size_t)(nd - e - 1));
      q += nd - e - 1;
    }
  } else { /* style f, 0.000ddd */
    *q++ = '0';
    *q++ = '.';
    for (int i = 0; i < -e - 1; i++) *q++ = '0';
    memcpy(q, dig, (size_t)nd);
    q += nd;
  }
  return (int)(q - p);
#else
  (void)p, (void)v, (void)digits;
  return -1; /* no 64-bit long double: printf always */
#endif
}

/* One value into p (room for 40 bytes): %.{digits}g as Python's '%.{digits}g' prints it
 * (nan, inf, -inf), or the integer part as '%d' does. */
static int put(char* p, double v, int integer, int digits) {
  if (isnan(v)) return (int)(memcpy(p, "nan", 3), 3);
  if (isinf(v)) return v > 0 ? (int)(memcpy(p, "inf", 3), 3) : (int)(memcpy(p, "-inf", 4), 4);
  if (integer && fabs(v) < 9.2e18) return snprintf(p, 40, "%lld", (long long)v);
  int n = fast_g(p, v, digits); /* -1 for 0, subnormals and other rare values */
  return n >= 0 ? n : snprintf(p, 40, "%.*g", digits, v);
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
