/*
 * fuzz_common.h -- what every fuzz target of tests/fuzz/ declares (README.md there).
 *
 * Each target defines LLVMFuzzerTestOneInput, libFuzzer's entry point.  Built with
 * GRIND_FUZZ=ON (clang, ./grind fuzz) it is linked with libFuzzer; otherwise with
 * replay_main.c, which runs the committed seeds and regression inputs once each (ctest's
 * fuzz_replay_* tests, also in the sanitizer build).
 */
#ifndef GRIND_FUZZ_COMMON_H
#define GRIND_FUZZ_COMMON_H

#include <stddef.h>
#include <stdint.h>

int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

#endif
