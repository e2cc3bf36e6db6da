# C tests, one executable per libgrind module; each registers with ctest.
# The process core's tests are listed in process.cmake, the machine dynamics' in
# dynamics.cmake (kept apart so that they can grow independently).
include(${CMAKE_CURRENT_SOURCE_DIR}/process.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/dynamics.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/identify.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/daemons.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/can.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/cantransport.cmake OPTIONAL)
