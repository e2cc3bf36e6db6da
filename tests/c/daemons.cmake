# The co-simulation daemons' C tests (daemons/common, the generated LCM decoders, LCM's
# datagrams and URLs as the daemons read them, their event logs), named daemons_*; built only when the daemons are (liblcm-dev present).  The daemons' end-to-end
# tests (lockstep equals offline, the log, fuzzing over LCM) are in tests/py/test_cosim.py.
if(TARGET grind_daemon_common)
  add_executable(test_daemons ${CMAKE_CURRENT_LIST_DIR}/test_daemons.c)
  target_link_libraries(test_daemons PRIVATE grind_daemon_common)
  target_compile_options(test_daemons PRIVATE -Werror)
  foreach(case decode udpm_parse udpm_fuzz udpm_url log)
    add_test(NAME daemons_${case} COMMAND test_daemons ${case})
  endforeach()
  add_test(NAME daemons_processd_help COMMAND grind-processd --help)
  add_test(NAME daemons_dynamicsd_help COMMAND grind-dynamicsd --help)
  add_test(NAME daemons_processd_bad_config COMMAND grind-processd --config /nonexistent.conf)
  set_tests_properties(daemons_processd_bad_config PROPERTIES WILL_FAIL TRUE)
endif()
# The CANopen drive node (daemons/canopen, docs/canopen.md) at frame level, canopen_*;
# canopen_eds_current: the committed EDS is what co-eds makes of the one table.
if(TARGET grind_canopen)
  add_executable(test_canopen ${CMAKE_CURRENT_LIST_DIR}/test_canopen.c)
  target_link_libraries(test_canopen PRIVATE grind_canopen)
  target_compile_options(test_canopen PRIVATE -Werror)
  foreach(case nmt heartbeat sdo aborts malformed pdo_map pdo_sync states following
               sync_loss spindle table drive_clock period_quantum)
    add_test(NAME canopen_${case} COMMAND test_canopen ${case})
  endforeach()
  # grind-co-drives: the four drives on a bus, an ideal plant (tests/py/test_cnc*.py)
  add_executable(grind-co-drives ${CMAKE_CURRENT_LIST_DIR}/co_drives_host.c)
  target_link_libraries(grind-co-drives PRIVATE grind_drives)
  target_compile_options(grind-co-drives PRIVATE -Werror)
  add_test(NAME canopen_eds_current
           COMMAND ${CMAKE_COMMAND} -DEDS_TOOL=$<TARGET_FILE:co-eds>
                   -DEDS_FILE=${PROJECT_SOURCE_DIR}/daemons/canopen/grind-drive.eds
                   -P ${CMAKE_CURRENT_LIST_DIR}/eds_current.cmake)
endif()
