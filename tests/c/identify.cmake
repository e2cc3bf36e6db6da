# Identification's C tests (libgrind/src/identify.c, paper §3 eq. 16), all named id_*.
# Expected values come from the paper (Table 1 plan, Table 2, eq. 13 written out in the
# test) and from closed forms; check.h is the harness.  One case per ctest (argv[1]).

add_executable(test_identify ${CMAKE_CURRENT_LIST_DIR}/test_identify.c)
target_link_libraries(test_identify PRIVATE grind::grind)
target_compile_options(test_identify PRIVATE -Werror)
target_compile_definitions(test_identify PRIVATE _DEFAULT_SOURCE) # M_PI under -std=c11
foreach(case paper exact closed_form robust t_quantile coverage errors)
  add_test(NAME id_${case} COMMAND test_identify ${case})
endforeach()
