# The machine dynamics' C tests (libgrind/src/dynamics*.c, linalg_eigen.cpp), all named
# dyn_*.  Expected values are closed forms computed inside the tests; each file carries
# its own small CHECK harness.  test_dynamics runs one case per ctest (its argv[1]);
# test_dynamics_alloc and test_linalg link the static library (the allocator counters
# must see libgrind's calls; the Eigen shim is private, its header in libgrind/src).

add_executable(test_dynamics ${CMAKE_CURRENT_LIST_DIR}/test_dynamics.c)
target_link_libraries(test_dynamics PRIVATE grind::grind)
target_compile_options(test_dynamics PRIVATE -Werror)
target_compile_definitions(test_dynamics PRIVATE _DEFAULT_SOURCE) # M_PI under -std=c11
foreach(case free step harmonic frf cvode_vs_zoh fixed_vs_zoh fixed_static static validate
             nonfinite api)
  add_test(NAME dyn_${case} COMMAND test_dynamics ${case})
endforeach()

add_executable(test_dynamics_alloc ${CMAKE_CURRENT_LIST_DIR}/test_dynamics_alloc.c)
target_link_libraries(test_dynamics_alloc PRIVATE grind::grind_static)
target_compile_options(test_dynamics_alloc PRIVATE -Werror -fno-builtin-malloc
                                                   -fno-builtin-free)
target_compile_definitions(test_dynamics_alloc PRIVATE _DEFAULT_SOURCE)
# Export the counting allocator from the executable (-rdynamic), so that the SUNDIALS and
# KLU shared libraries bind their malloc calls to it too, not only libgrind's objects.
# (The project builds with hidden visibility; the allocator must be visible to export.)
set_target_properties(test_dynamics_alloc PROPERTIES ENABLE_EXPORTS ON
                                                     C_VISIBILITY_PRESET default)
add_test(NAME dyn_alloc COMMAND test_dynamics_alloc)

add_executable(test_linalg ${CMAKE_CURRENT_LIST_DIR}/test_linalg.c)
target_link_libraries(test_linalg PRIVATE grind::grind_static)
target_include_directories(test_linalg PRIVATE ${PROJECT_SOURCE_DIR}/libgrind/src)
target_compile_options(test_linalg PRIVATE -Werror)
add_test(NAME dyn_linalg COMMAND test_linalg)

# The closed loop's tests (grind/loop.h, effect.h, source.h): ctest NAME, source STEM.c.
function(grind_loop_test name stem)
  add_executable(${stem} ${CMAKE_CURRENT_FUNCTION_LIST_DIR}/${stem}.c)
  target_link_libraries(${stem} PRIVATE grind::grind)
  target_compile_options(${stem} PRIVATE -Werror)
  target_compile_definitions(${stem} PRIVATE _DEFAULT_SOURCE)
  add_test(NAME ${name} COMMAND ${stem})
endfunction()
# The loop's snapshot (grind_loop_save/restore) with stateful effects: resumes bit for bit.
grind_loop_test(loop_snapshot test_loop_snapshot)
# The feed-drive effect (effects/servo.c) against its continuous model's closed forms.
grind_loop_test(loop_servo test_servo)
# The effect registry and interface: listing, ranges, a full table, the step's load,
# thermal growth against its closed form.
grind_loop_test(loop_effects test_effects)
# Setpoint sources: the programme's poses, times, segments and paths bit for bit.
grind_loop_test(loop_source test_source)
# The return between strokes: its segments, poses and clock, refusals, and the effects'
# states over it against their closed forms (thermal decay, droop recovery, wear kept).
grind_loop_test(loop_returns test_returns)
# The extra structural mode (effects/mode.c, the structure hook): static compliance, FRF
# and steady force against closed forms, and its refusals.
grind_loop_test(loop_mode test_mode)
# Grit noise (effects/grit.c, the energy scale): the OU's mean, variance and lag-one
# correlation in a long steady cut, reproducibility by seed.
grind_loop_test(loop_grit test_grit)
