# The CAN layer (gd_can.h): the interface and its backends, and grind-canbus, the
# userspace virtual bus.  POSIX C only (no LCM): built wherever the library is; the
# socketcan backend is compiled on Linux only.  docs/can.md.
add_library(grind_can STATIC gd_can.c gd_can_text.c gd_can_socketcand.c gd_can_socketcan.c)
target_include_directories(grind_can PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(grind_can PRIVATE -Werror)

add_executable(grind-canbus grind-canbus.c)
target_link_libraries(grind-canbus PRIVATE grind_can)
target_compile_options(grind-canbus PRIVATE -Werror)
install(TARGETS grind-canbus RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
