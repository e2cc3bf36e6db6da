# grind-bench-dynamics: wall time per simulated second of the machine dynamics at the
# process step (bench_dynamics.c).  Include from bench/CMakeLists.txt:
#   include(${CMAKE_CURRENT_SOURCE_DIR}/dynamics.cmake)
# Linked statically like grind-bench-process, so the binary runs anywhere.
add_executable(grind-bench-dynamics ${CMAKE_CURRENT_LIST_DIR}/bench_dynamics.c)
target_link_libraries(grind-bench-dynamics PRIVATE grind::grind_static)
target_compile_definitions(grind-bench-dynamics PRIVATE _DEFAULT_SOURCE
  GRIND_BENCH_BUILD="${CMAKE_BUILD_TYPE} build, ${CMAKE_C_COMPILER_ID} ${CMAKE_C_COMPILER_VERSION}, GRIND_NATIVE=${GRIND_NATIVE}")
