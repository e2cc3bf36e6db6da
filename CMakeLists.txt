# libgrind -- a time-domain surface grinding simulator.  The tree shows the architecture:
#   libgrind/   the C11 library (public headers in include/grind, one source per concern)
#   lcmtypes/   LCM message definitions (the daemons' wire format)
#   daemons/    grind-processd and grind-dynamicsd (thin C programs on libgrind)
#   tools/      the ./grind command line and the offline tools (Python, on the C library)
#   tests/      C tests (ctest) and Python tests (pytest), mirroring the sources
#   bench/      benchmarks that print figures
cmake_minimum_required(VERSION 3.18)
project(grind VERSION 0.1.0 LANGUAGES C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_C_VISIBILITY_PRESET hidden)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(GRIND_NATIVE "Tune for this CPU (-march=native); turn off for portable packages" ON)
option(GRIND_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
option(GRIND_BUILD_TESTS "Build the tests" ${PROJECT_IS_TOP_LEVEL})
option(GRIND_BUILD_BENCH "Build the benchmarks" ${PROJECT_IS_TOP_LEVEL})

add_compile_options(-Wall -Wextra -Wshadow -Wno-unused-parameter)
if(GRIND_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

include(GNUInstallDirs)
add_subdirectory(libgrind)
if(GRIND_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(GRIND_BUILD_BENCH)
  add_subdirectory(bench)
endif()
