/*
 * alloc_count.h -- an allocator that counts, for the tests that prove a step allocates
 * nothing, and fails on request (fail_at), for the tests of the out-of-memory paths.
 * Include it in exactly one translation unit of a test executable linked
 * against the static library: malloc, calloc, realloc, free and the aligned allocators
 * defined here forward to glibc's own entry points and count every call made while
 * `counting` is set.  libgrind's calls bind to them; so do those of shared libraries
 * (SUNDIALS, KLU), because an executable's definitions come first in the dynamic lookup
 * (the executable must export them: ENABLE_EXPORTS).
 */
#ifndef GRIND_TEST_ALLOC_COUNT_H
#define GRIND_TEST_ALLOC_COUNT_H

#include <errno.h>
#include <stddef.h>

extern void* __libc_malloc(size_t size);
extern void* __libc_calloc(size_t n, size_t size);
extern void* __libc_realloc(void* p, size_t size);
extern void* __libc_memalign(size_t alignment, size_t size);
extern void __libc_free(void* p);

static volatile int counting = 0;
static volatile long alloc_calls = 0;
/* > 0: the fail_at-th allocation from now on returns NULL (once), so that a test can walk
 * a function's out-of-memory paths one by one (tests/c/test_runconf_oom.c). */
static volatile long fail_at = 0;

static void count(void) {
  if (counting) alloc_calls++;
}

static int fail_now(void) { return fail_at > 0 && --fail_at == 0; }

void* malloc(size_t size) { count(); return fail_now() ? NULL : __libc_malloc(size); }
void* calloc(size_t n, size_t size) { count(); return fail_now() ? NULL : __libc_calloc(n, size); }
void* realloc(void* p, size_t size) { count(); return fail_now() ? NULL : __libc_realloc(p, size); }
void free(void* p) { count(); __libc_free(p); }
void* aligned_alloc(size_t alignment, size_t size) {
  count();
  return fail_now() ? NULL : __libc_memalign(alignment, size);
}
void* memalign(size_t alignment, size_t size) {
  count();
  return fail_now() ? NULL : __libc_memalign(alignment, size);
}
int posix_memalign(void** out, size_t alignment, size_t size) {
  count();
  void* p = fail_now() ? NULL : __libc_memalign(alignment, size);
  if (!p) return ENOMEM;
  *out = p;
  return 0;
}

#endif
