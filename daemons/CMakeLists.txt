# The co-simulation daemons: thin C programs on libgrind and the generated LCM types.
# Linked statically to libgrind so that the installed daemons need no library path.
add_library(grind_daemon_common STATIC common/gd_common.c)
target_include_directories(grind_daemon_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_link_libraries(grind_daemon_common PUBLIC grind::grind_static grind_lcmtypes)
if(SYSTEMD_FOUND)
  target_compile_definitions(grind_daemon_common PRIVATE GD_HAVE_SYSTEMD)
  target_link_libraries(grind_daemon_common PRIVATE PkgConfig::SYSTEMD)
endif()

foreach(d grind-processd grind-dynamicsd)
  add_executable(${d} ${d}/main.c)
  target_link_libraries(${d} PRIVATE grind_daemon_common)
  target_compile_options(${d} PRIVATE -Werror)
  install(TARGETS ${d} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endforeach()
