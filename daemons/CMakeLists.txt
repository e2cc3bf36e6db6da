# The co-simulation daemons: small C programs on libgrind and the generated LCM types.
# Linked statically to libgrind so that the installed daemons need no library path.
#   common/            what both use: plumbing (gd_common), the transport (gd_transport:
#                      LCM's wire on the daemons' own sockets (gd_udpm), or the per-step
#                      messages on CAN as the frames of gd_canmsg), the daemons' own event
#                      logs (gd_log: a writer thread), the messages packed and checked (gd_wire)
#   grind-dynamicsd/   the setpoint source, structure and effects (modules: dynd.h)
#   grind-processd/    the z-buffer and force model (modules: procd.h)
#   can/               the CAN layer (gd_can.h) and grind-canbus: added by the top level
find_package(Threads REQUIRED)
add_library(grind_daemon_common STATIC common/gd_common.c common/gd_transport_lcm.c
                                       common/gd_udpm.c common/gd_log.c
                                       common/gd_transport_can.c common/gd_canmsg.c
                                       common/gd_wire.c)
target_include_directories(grind_daemon_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_link_libraries(grind_daemon_common PUBLIC grind::grind_static grind_lcmtypes grind_can
                                                 Threads::Threads)
target_compile_options(grind_daemon_common PRIVATE -Werror)
if(SYSTEMD_FOUND)
  target_compile_definitions(grind_daemon_common PRIVATE GD_HAVE_SYSTEMD)
  target_link_libraries(grind_daemon_common PRIVATE PkgConfig::SYSTEMD)
endif()

add_executable(grind-dynamicsd grind-dynamicsd/main.c grind-dynamicsd/step.c
               grind-dynamicsd/peer.c grind-dynamicsd/snapshots.c grind-dynamicsd/recorder.c
               grind-dynamicsd/lockstep.c grind-dynamicsd/realtime.c grind-dynamicsd/cnc.c)
add_executable(grind-processd grind-processd/main.c grind-processd/cut.c
               grind-processd/peer.c grind-processd/checkpoints.c grind-processd/surface.c
               grind-processd/realtime.c)
foreach(d grind-processd grind-dynamicsd)
  target_link_libraries(${d} PRIVATE grind_daemon_common)
  target_compile_options(${d} PRIVATE -Werror)
  install(TARGETS ${d} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endforeach()

# The CANopen drive node (CiA 301 + 402) on CAN frames, no bus (docs/canopen.md), and
# co-eds, which writes its EDS and dumps a node's dictionary from the same table.
add_library(grind_canopen STATIC canopen/od.c canopen/nmt.c canopen/sdo.c canopen/pdo.c
                                 canopen/emcy.c canopen/heartbeat.c canopen/cia402.c
                                 canopen/node.c)
target_include_directories(grind_canopen PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/canopen)
target_compile_options(grind_canopen PRIVATE -Werror)
target_link_libraries(grind_canopen PUBLIC m)
# The four drives on one CAN bus (canopen/drives.h): what grind-dynamicsd --cnc runs.
add_library(grind_drives STATIC canopen/drives.c)
target_link_libraries(grind_drives PUBLIC grind_canopen grind_can)
target_compile_options(grind_drives PRIVATE -Werror)
target_link_libraries(grind-dynamicsd PRIVATE grind_drives)
add_executable(co-eds canopen/co_eds.c)
target_link_libraries(co-eds PRIVATE grind_canopen)
target_compile_options(co-eds PRIVATE -Werror)
