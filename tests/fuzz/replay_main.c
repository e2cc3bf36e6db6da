/*
 * replay_main.c -- a fuzz target without libFuzzer: runs LLVMFuzzerTestOneInput once on
 * every file named on the command line and in every directory named there (not
 * recursively), in name order, and says how many.  Exits 1 when there were none (an
 * empty corpus is a mistake, not a pass).  A crash or a sanitizer report ends the
 * process, naming nothing: the file being run is printed before it runs.
 */
#define _DEFAULT_SOURCE
#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "fuzz_common.h"

static int run_file(const char* path) {
  FILE* f = fopen(path, "rb");
  if (!f) {
    fprintf(stderr, "replay: cannot open %s\n", path);
    exit(2);
  }
  size_t cap = 1 << 16, n = 0;
  unsigned char* buf = malloc(cap);
  size_t r;
  while (buf && (r = fread(buf + n, 1, cap - n, f)) > 0) {
    n += r;
    if (n == cap) buf = realloc(buf, cap *= 2);
  }
  fclose(f);
  if (!buf) {
    fprintf(stderr, "replay: out of memory for %s\n", path);
    exit(2);
  }
  fprintf(stderr, "replay: %s (%zu bytes)\n", path, n);
  /* an exact-size copy, so that the sanitizer sees a read past the input's end */
  unsigned char* exact = malloc(n ? n : 1);
  memcpy(exact, buf, n);
  free(buf);
  LLVMFuzzerTestOneInput(exact, n);
  free(exact);
  return 1;
}

int main(int argc, char** argv) {
  int runs = 0;
  for (int i = 1; i < argc; i++) {
    struct stat st;
    if (stat(argv[i], &st) != 0) {
      fprintf(stderr, "replay: %s: no such file or directory\n", argv[i]);
      return 2;
    }
    if (!S_ISDIR(st.st_mode)) {
      runs += run_file(argv[i]);
      continue;
    }
    struct dirent** names;
    int k = scandir(argv[i], &names, NULL, alphasort);
    if (k < 0) {
      fprintf(stderr, "replay: cannot list %s\n", argv[i]);
      return 2;
    }
    for (int j = 0; j < k; j++) {
      char path[4096];
      snprintf(path, sizeof path, "%s/%s", argv[i], names[j]->d_name);
      struct stat fs;
      if (names[j]->d_name[0] != '.' && stat(path, &fs) == 0 && S_ISREG(fs.st_mode))
        runs += run_file(path);
      free(names[j]);
    }
    free(names);
  }
  printf("replay: %d inputs run, none crashed\n", runs);
  return runs > 0 ? 0 : 1;
}
