# The process core's C tests: one executable per concern of libgrind/src, each a ctest.
# Expected values come from the paper's equations (paper.h) or from conservation laws,
# computed inside the tests; fixture.h is the small cut they grind, check.h the harness.
# Test sources compile with -Werror; test_alloc links the static library so that its
# allocator counters see libgrind's calls.

set(GRIND_PROCESS_TESTS
  force       # eq. 13 static rigid, Ft = Fn/mu, mesh independence, eq. 7 projection
  engage      # volume conservation, flat surface at -a, no engagement, pass ends
  step        # contact stiffness (eqs. 8-10) and series compliance; bad poses
  filter      # eq. 11 time constant, static gain, step response
  model       # validation messages, state copy and reset
  zbuffer     # rebase keeps heights and forces
  programme   # pass kinematics, grind_pass_run records
  checkpoint  # write, read back, resume bit for bit; damaged files refused
  runconf     # the run configuration file: lines, hash, numbers, model, passes, structure
  table       # CSV tables: every value as printf writes it (%.Ng, %lld, nan, inf)
)

foreach(name ${GRIND_PROCESS_TESTS})
  add_executable(test_${name} ${CMAKE_CURRENT_SOURCE_DIR}/test_${name}.c)
  target_link_libraries(test_${name} PRIVATE grind::grind)
  target_compile_options(test_${name} PRIVATE -Werror)
  target_compile_definitions(test_${name} PRIVATE _DEFAULT_SOURCE) # M_PI under -std=c11
  add_test(NAME ${name} COMMAND test_${name})
endforeach()

# The grid-cap message is checked on its own (see test_model.c, test_grid_cap_message).
add_test(NAME model_grid_cap_message COMMAND test_model grid-cap-message)

add_executable(test_alloc ${CMAKE_CURRENT_SOURCE_DIR}/test_alloc.c)
target_link_libraries(test_alloc PRIVATE grind::grind_static)
target_compile_options(test_alloc PRIVATE -Werror -fno-builtin-malloc -fno-builtin-free)
target_compile_definitions(test_alloc PRIVATE _DEFAULT_SOURCE)
add_test(NAME alloc COMMAND test_alloc)

# The run configuration's out-of-memory paths, one failing allocation at a time (the same
# allocator; libgrind's own allocations, grind_dyn_make's included).
add_executable(test_runconf_oom ${CMAKE_CURRENT_SOURCE_DIR}/test_runconf_oom.c)
target_link_libraries(test_runconf_oom PRIVATE grind::grind_static)
target_compile_options(test_runconf_oom PRIVATE -Werror -fno-builtin-malloc -fno-builtin-free)
target_compile_definitions(test_runconf_oom PRIVATE _DEFAULT_SOURCE)
add_test(NAME runconf_oom COMMAND test_runconf_oom)

# The harness itself: each deliberately failing check must fail its run.
add_executable(test_check ${CMAKE_CURRENT_SOURCE_DIR}/test_check.c)
target_link_libraries(test_check PRIVATE m)
target_compile_options(test_check PRIVATE -Werror)
foreach(kind close nan abs int cond)
  add_test(NAME check_fails_${kind} COMMAND test_check ${kind})
  set_tests_properties(check_fails_${kind} PROPERTIES WILL_FAIL TRUE)
endforeach()

# Downstream use of the installed package: find_package (shared and static) and
# pkg-config, from an install of this build into a scratch prefix.
# Two tests, each in its own scratch directory, so that they can run in parallel and a
# failure says which route broke.
# A sanitizer build's library needs its consumer built with the same -fsanitize flags
# (the runtime must come first, and the static library calls into it).
set(GRIND_DOWNSTREAM_FLAGS "")
if(GRIND_SANITIZE)
  set(GRIND_DOWNSTREAM_FLAGS "-fsanitize=address,undefined")
endif()
add_test(NAME downstream_find_package
  COMMAND bash ${CMAKE_SOURCE_DIR}/tests/downstream/run.sh ${CMAKE_BINARY_DIR}
          ${CMAKE_INSTALL_LIBDIR} "${CMAKE_C_COMPILER}" "${CMAKE_GENERATOR}" cmake
          "${GRIND_DOWNSTREAM_FLAGS}")
add_test(NAME downstream_pkg_config
  COMMAND bash ${CMAKE_SOURCE_DIR}/tests/downstream/run.sh ${CMAKE_BINARY_DIR}
          ${CMAKE_INSTALL_LIBDIR} "${CMAKE_C_COMPILER}" "${CMAKE_GENERATOR}" pkg-config
          "${GRIND_DOWNSTREAM_FLAGS}")
set_tests_properties(downstream_find_package downstream_pkg_config PROPERTIES TIMEOUT 300)
# Both install the same build tree (cmake --install writes install_manifest.txt there):
# never at the same time.
set_tests_properties(downstream_find_package downstream_pkg_config
  PROPERTIES RESOURCE_LOCK grind_build_install)
