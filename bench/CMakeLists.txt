# Benchmarks that print figures (see README.md).  grind-bench-process times the process
# core's step on the paper's reference grid.  Linked statically so that the binary can be
# copied and run anywhere; the step's code is the same as in the shared library.
# probe_cut.c, the compute probe of the bare cut, is built with the library's own flags
# (GRIND_OPT_FLAGS: -fopenmp-simd, -march=native), so that it vectorises as the cut does.
add_executable(grind-bench-process bench_process.c probe_cut.c)
set_source_files_properties(probe_cut.c PROPERTIES COMPILE_OPTIONS "${GRIND_OPT_FLAGS}")
target_link_libraries(grind-bench-process PRIVATE grind::grind_static)
target_compile_definitions(grind-bench-process PRIVATE _DEFAULT_SOURCE
  GRIND_BENCH_BUILD="${CMAKE_BUILD_TYPE} build, ${CMAKE_C_COMPILER_ID} ${CMAKE_C_COMPILER_VERSION}, GRIND_NATIVE=${GRIND_NATIVE}")
include(${CMAKE_CURRENT_SOURCE_DIR}/dynamics.cmake)
# grind-bench-loop: the closed loop (structure + unbalance) beside the rigid process.
add_executable(grind-bench-loop bench_loop.c)
target_link_libraries(grind-bench-loop PRIVATE grind::grind_static)
target_compile_definitions(grind-bench-loop PRIVATE _DEFAULT_SOURCE)
# grind-bench-rt: soft real-time wake-up latency, a bare clock_nanosleep loop beside the
# same loop doing a period's process work (see README.md).
add_executable(grind-bench-rt bench_rt.c)
target_link_libraries(grind-bench-rt PRIVATE grind::grind_static m)
