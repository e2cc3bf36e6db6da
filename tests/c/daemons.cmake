# The co-simulation daemons' C tests (daemons/common, the generated LCM decoders), named
# daemons_*; built only when the daemons are (liblcm-dev present).  The daemons' end-to-end
# tests (lockstep equals offline, the log, fuzzing over LCM) are in tests/py/test_cosim.py.
if(TARGET grind_daemon_common)
  add_executable(test_daemons ${CMAKE_CURRENT_LIST_DIR}/test_daemons.c)
  target_link_libraries(test_daemons PRIVATE grind_daemon_common)
  target_compile_options(test_daemons PRIVATE -Werror)
  foreach(case decode)
    add_test(NAME daemons_${case} COMMAND test_daemons ${case})
  endforeach()
  add_test(NAME daemons_processd_help COMMAND grind-processd --help)
  add_test(NAME daemons_dynamicsd_help COMMAND grind-dynamicsd --help)
  add_test(NAME daemons_processd_bad_config COMMAND grind-processd --config /nonexistent.conf)
  set_tests_properties(daemons_processd_bad_config PROPERTIES WILL_FAIL TRUE)
endif()
