/*
 * test_table.c -- table.c: grind_table_write_csv writes every value as glibc's printf
 * does (%.{digits}g, %lld for integer columns, nan/inf as Python prints them).
 *
 * The reference is snprintf itself, value by value: the table's fast path (a long double
 * scaling, printf only where a value is too near a rounding tie to decide) must give the
 * same bytes for every value.  The values: random bit patterns over the whole double range,
 * random significands over the decades the tools write (1e-12 .. 1e12), decimal ties
 * (n + 1/2 units of the last digit, which binary can only approach) and their neighbours
 * one ulp away, and each %g boundary (powers of ten and the values that round up to them,
 * the 1e-4 and 10^digits switches between styles), for every digits 1 .. 17.
 */
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "check.h"
#include "grind/grind.h"

static uint64_t rng = 0x9E3779B97F4A7C15ull;
static uint64_t next(void) { /* splitmix64 */
  uint64_t z = (rng += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}
static double unit(void) { return (double)(next() >> 11) * 0x1p-53; }

/* Writes vals (n, one column) with the table writer at digits and compares each line with
 * snprintf; returns the number of values that differ (the first few printed). */
static long compare(const double* vals, long n, int digits, int integer) {
  char path[] = "/tmp/grind-test-table-XXXXXX";
  int fd = mkstemp(path);
  CHECK(fd >= 0);
  if (fd < 0) return n;
  close(fd);
  char err[256] = "";
  unsigned char flag = (unsigned char)integer;
  int rc = grind_table_write_csv(path, "v\n", vals, n, 1, &flag, digits, err, sizeof err);
  CHECK_EQ_INT(rc, GRIND_OK);
  FILE* f = fopen(path, "r");
  char line[128], want[128];
  long bad = 0;
  CHECK(f && fgets(line, sizeof line, f) && strcmp(line, "v\n") == 0);
  for (long i = 0; f && i < n; i++) {
    if (!fgets(line, sizeof line, f)) {
      bad += n - i;
      break;
    }
    line[strcspn(line, "\n")] = 0;
    double v = vals[i];
    if (isnan(v)) snprintf(want, sizeof want, "nan");
    else if (isinf(v)) snprintf(want, sizeof want, v > 0 ? "inf" : "-inf");
    else if (integer) snprintf(want, sizeof want, "%lld", (long long)v);
    else snprintf(want, sizeof want, "%.*g", digits, v);
    if (strcmp(line, want) != 0) {
      if (bad++ < 5)
        fprintf(stderr, "    %.17g at %d digits: table wrote %s, printf %s\n", v, digits, line,
                want);
    }
  }
  if (f) fclose(f);
  unlink(path);
  return bad;
}

static void test_random_bits(void) {
  long n = 1000000;
  double* v = malloc((size_t)n * sizeof *v);
  for (long i = 0; i < n; i++) {
    uint64_t b = next();
    memcpy(&v[i], &b, sizeof b);
  }
  long bad = compare(v, n, 9, 0);
  CHECK_EQ_INT(bad, 0);
  printf("random bit patterns: %ld values at 9 digits, %ld differ\n", n, bad);
  free(v);
}

static void test_decades(void) {
  long n = 400000;
  double* v = malloc((size_t)n * sizeof *v);
  for (int digits = 1; digits <= 17; digits++) {
    long m = digits == 9 ? n : n / 8;
    for (long i = 0; i < m; i++) {
      double s = (next() & 1) ? -1.0 : 1.0;
      v[i] = s * (1 + 9 * unit()) * pow(10.0, (double)((long)(next() % 25) - 12));
    }
    long bad = compare(v, m, digits, 0);
    CHECK_EQ_INT(bad, 0);
    if (digits == 9) printf("1e-12 .. 1e12: %ld values at 9 digits, %ld differ\n", m, bad);
  }
  free(v);
}

/* (k + 1/2) 10^(e - digits + 1): a decimal tie at digits, and its neighbours */
static void test_ties_and_boundaries(void) {
  long cap = 600000, n;
  double* v = malloc((size_t)cap * sizeof *v);
  for (int digits = 1; digits <= 17; digits++) {
    n = 0;
    double lo = pow(10.0, digits - 1);
    while (n + 3 <= cap / 2) {
      double k = floor(lo + unit() * 9 * lo);
      int e = (int)(next() % 41) - 20;
      double t = (k + 0.5) * pow(10.0, e - digits + 1);
      v[n++] = t;
      v[n++] = nextafter(t, INFINITY);
      v[n++] = nextafter(t, 0);
    }
    for (int e = -30; e <= 30 && n + 8 <= cap; e++) {
      double p = pow(10.0, e), up = (1 - 0.5 * pow(10.0, -digits)) * p;
      double sw[] = {p, nextafter(p, 0), nextafter(p, INFINITY), up, nextafter(up, 0),
                     nextafter(up, INFINITY), -p, -up};
      for (int j = 0; j < 8; j++) v[n++] = sw[j];
    }
    long bad = compare(v, n, digits, 0);
    CHECK_EQ_INT(bad, 0);
    if (digits == 9) printf("ties, their neighbours, the %%g boundaries: %ld values, %ld differ\n",
                            n, bad);
  }
  free(v);
}

static void test_special_values(void) {
  double v[] = {0.0, -0.0, NAN, INFINITY, -INFINITY, 5e-324, -5e-324, 2.2250738585072014e-308,
                1.7976931348623157e308, -1.7976931348623157e308, 1e-250, 1e250, 1e-251, 1e251,
                1e-5, 1e-4, 9.9999999950000005e-5, 99999999.5, 999999999.5, 1e9, 123456789,
                0.1, 0.2, 0.3, 1.0 / 3, 2.0 / 3, 1e22, 1e23, 4.35, 0.000123456789012};
  long n = (long)(sizeof v / sizeof *v);
  for (int digits = 1; digits <= 17; digits++) CHECK_EQ_INT(compare(v, n, digits, 0), 0);
  double ints[] = {0, 1, -1, 3.7, -3.7, 123456789012.0, 9.1e18, -9.1e18};
  CHECK_EQ_INT(compare(ints, 8, 9, 1), 0);
}

int main(void) {
  test_special_values();
  test_random_bits();
  test_decades();
  test_ties_and_boundaries();
  return check_status();
}
