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
# libFuzzer targets (tests/fuzz/README.md, ./grind fuzz): needs clang; implies the
# sanitizers and coverage instrumentation of every library.
option(GRIND_FUZZ "Build the fuzz targets with libFuzzer (clang)" OFF)

add_compile_options(-Wall -Wextra -Wshadow -Wno-unused-parameter)
if(GRIND_FUZZ)
  if(NOT CMAKE_C_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "GRIND_FUZZ needs clang (libFuzzer): configure with "
                        "-DCMAKE_C_COMPILER=clang-14 -DCMAKE_CXX_COMPILER=clang++-14")
  endif()
  set(GRIND_SANITIZE ON)
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(GRIND_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  # GCC's -fsanitize=undefined leaves out a float converted to an integer it does not fit
  # (clang's has it); the C sources get it (tests/fuzz found one: grind_pass_steps)
  add_compile_options($<$<COMPILE_LANGUAGE:C>:-fsanitize=float-cast-overflow>)
  add_link_options(-fsanitize=address,undefined)
endif()

include(GNUInstallDirs)
add_subdirectory(libgrind)
# The CAN layer and the userspace bus (daemons/can/, docs/can.md): POSIX only, no LCM.
if(UNIX)
  add_subdirectory(daemons/can)
endif()
# LCM co-simulation (lcmtypes/, daemons/): only where Debian's liblcm-dev is installed
# (it has no CMake config; lcm.pc requires glib-2.0).
find_package(PkgConfig)
if(PkgConfig_FOUND)
  pkg_check_modules(LCM IMPORTED_TARGET lcm)
  pkg_check_modules(SYSTEMD IMPORTED_TARGET libsystemd)
endif()
if(LCM_FOUND)
  add_subdirectory(lcmtypes)
  add_subdirectory(daemons)
else()
  message(STATUS "liblcm-dev not found: the co-simulation daemons are not built")
endif()
if(GRIND_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
elseif(GRIND_FUZZ)
  enable_testing()
  add_subdirectory(tests/fuzz)
endif()
if(GRIND_BUILD_BENCH)
  add_subdirectory(bench)
endif()
