/*
 * test_check.c -- the harness can fail: a deliberately wrong CHECK_CLOSE, CHECK_NEAR,
 * CHECK_EQ_INT and CHECK must make main return non-zero.  Registered with WILL_FAIL, so
 * ctest passes it only when it fails; a harness that swallowed failures would turn it red.
 * A NaN must fail CHECK_CLOSE too (a NaN force would otherwise compare as "not far").
 */
#include <math.h>
#include <string.h>

#include "check.h"

int main(int argc, char** argv) {
  const char* which = argc > 1 ? argv[1] : "close";
  if (strcmp(which, "close") == 0) CHECK_CLOSE(1.02, 1.0, 0.01);
  else if (strcmp(which, "nan") == 0) CHECK_CLOSE(NAN, 1.0, 0.01);
  else if (strcmp(which, "abs") == 0) CHECK_NEAR(1e-9, 0.0, 1e-10);
  else if (strcmp(which, "int") == 0) CHECK_EQ_INT(3, 4);
  else CHECK(1 == 2);
  return check_status();
}
