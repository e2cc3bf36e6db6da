# The CAN transport's codec (daemons/common/gd_canmsg.h, docs/cantransport.md), named
# cantransport_*: the frame layout's round trip and edges against the documented
# resolutions, the reassembly of sets under hostile frames, a fuzz of the receiver.  The
# transport end to end (lockstep over CAN against sim, real time, hostile frames on the
# bus) is tests/py/test_cosim_can.py.
if(TARGET grind_daemon_common)
  add_executable(test_cantransport ${CMAKE_CURRENT_LIST_DIR}/test_cantransport.c)
  target_link_libraries(test_cantransport PRIVATE grind_daemon_common)
  target_compile_options(test_cantransport PRIVATE -Werror)
  foreach(case roundtrip edges sets fuzz)
    add_test(NAME cantransport_${case} COMMAND test_cantransport ${case})
  endforeach()
endif()
