# libgrind: built as a shared and a static library from the same sources, exported as
# grind::grind and grind::grind_static, with a CMake package and a pkg-config file.
set(GRIND_SOURCES
  src/model.c
  src/zbuffer.c
  src/checkpoint.c
  src/engage.c
  src/force.c
  src/filter.c
  src/step.c
  src/programme.c
  src/loop.c
  src/identify.c
  src/runconf.c      # the co-simulation's run configuration file (grind/runconf.h)
  # machine dynamics (see the block "Machine dynamics" below)
  src/dynamics.c
  src/dynamics_sundials.c
  src/linalg_eigen.cpp
)

# The step's inner loops are written for the vectoriser: `omp simd` reductions (no
# OpenMP runtime, only the pragma) and, by default, this CPU's vector width.
set(GRIND_OPT_FLAGS -fopenmp-simd)
if(GRIND_NATIVE)
  list(APPEND GRIND_OPT_FLAGS -march=native)
endif()

find_library(MATH_LIBRARY m REQUIRED)

# ---------------------------------------------------------------------------------------
# Machine dynamics (dynamics.c, dynamics_sundials.c, linalg_eigen.cpp): dependencies.
# Eigen (headers only) for the one C++17 file, the extern "C" shim linalg_eigen.cpp;
# SUNDIALS 6 CVODE and ARKODE (ARKStep, the fixed-step method) with a sparse matrix and
# the KLU solver, and KLU itself (static compliance, frequency response).  Found as plain
# library paths, never imported targets, so that the installed grindTargets.cmake names
# only files a downstream project has.
enable_language(CXX)
find_path(GRIND_EIGEN3_INCLUDE_DIR NAMES Eigen/Core unsupported/Eigen/MatrixFunctions
          PATH_SUFFIXES eigen3 REQUIRED)
find_path(GRIND_KLU_INCLUDE_DIR NAMES klu.h PATH_SUFFIXES suitesparse REQUIRED)
find_package(SUNDIALS CONFIG QUIET)   # Debian ships the config: its version and location
if(SUNDIALS_FOUND)
  if(SUNDIALS_VERSION VERSION_LESS 6 OR NOT SUNDIALS_VERSION VERSION_LESS 7)
    message(FATAL_ERROR "libgrind needs SUNDIALS 6.x (found ${SUNDIALS_VERSION})")
  endif()
  get_filename_component(GRIND_SUNDIALS_HINT "${SUNDIALS_DIR}/../.." ABSOLUTE)
endif()
find_path(GRIND_SUNDIALS_INCLUDE_DIR NAMES cvode/cvode.h arkode/arkode_arkstep.h
                                           sunlinsol/sunlinsol_klu.h
          HINTS ${GRIND_SUNDIALS_HINT}/../include ${GRIND_SUNDIALS_HINT}/../../include
          REQUIRED)
set(GRIND_DYN_LIBRARIES)
foreach(lib sundials_cvode sundials_arkode sundials_nvecserial sundials_sunmatrixsparse
            sundials_sunlinsolklu klu)
  find_library(GRIND_LIB_${lib} NAMES ${lib} HINTS ${GRIND_SUNDIALS_HINT} REQUIRED)
  list(APPEND GRIND_DYN_LIBRARIES ${GRIND_LIB_${lib}})
endforeach()
# The static library carries C++ object code: its users link the C++ runtime too.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  set(GRIND_CXX_RUNTIME stdc++)
elseif(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  set(GRIND_CXX_RUNTIME c++)
endif()
# For grind.pc's Libs.private (static linking through pkg-config).
set(GRIND_PC_LIBS_PRIVATE "-lsundials_cvode -lsundials_arkode -lsundials_nvecserial -lsundials_sunmatrixsparse -lsundials_sunlinsolklu -lklu -l${GRIND_CXX_RUNTIME} -lm")
# ---------------------------------------------------------------------------------------

foreach(kind shared static)
  if(kind STREQUAL "shared")
    set(tgt grind)
    add_library(${tgt} SHARED ${GRIND_SOURCES})
    set_target_properties(${tgt} PROPERTIES VERSION ${PROJECT_VERSION}
                                            SOVERSION ${PROJECT_VERSION_MAJOR})
  else()
    set(tgt grind_static)
    add_library(${tgt} STATIC ${GRIND_SOURCES})
    set_target_properties(${tgt} PROPERTIES OUTPUT_NAME grind)
  endif()
  add_library(grind::${tgt} ALIAS ${tgt})
  target_include_directories(${tgt}
    PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
           $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
    PRIVATE src)
  target_compile_definitions(${tgt} PRIVATE GRIND_BUILDING _DEFAULT_SOURCE)
  target_compile_options(${tgt} PRIVATE ${GRIND_OPT_FLAGS})
  target_link_libraries(${tgt} PUBLIC ${MATH_LIBRARY})
  set_target_properties(${tgt} PROPERTIES EXPORT_NAME ${tgt})
endforeach()

# ---------------------------------------------------------------------------------------
# Machine dynamics: compile and link settings for both targets.  The dependencies are
# PRIVATE: the shared library records them itself (DT_NEEDED); for the static one CMake
# still exports them in INTERFACE_LINK_LIBRARIES (absolute paths, and stdc++ as
# $<LINK_ONLY:stdc++>), which the installed package can name without any imported target.
# No SUNDIALS, KLU or Eigen header reaches the public API.
foreach(tgt grind grind_static)
  set_target_properties(${tgt} PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON
                                          CXX_EXTENSIONS OFF CXX_VISIBILITY_PRESET hidden
                                          VISIBILITY_INLINES_HIDDEN ON)
  target_include_directories(${tgt} SYSTEM PRIVATE ${GRIND_EIGEN3_INCLUDE_DIR}
                                                   ${GRIND_SUNDIALS_INCLUDE_DIR}
                                                   ${GRIND_KLU_INCLUDE_DIR})
  target_link_libraries(${tgt} PRIVATE ${GRIND_DYN_LIBRARIES} ${GRIND_CXX_RUNTIME})
endforeach()
# ---------------------------------------------------------------------------------------

include(CMakePackageConfigHelpers)
install(TARGETS grind grind_static EXPORT grindTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/grind DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(EXPORT grindTargets NAMESPACE grind:: FILE grindTargets.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/grind)
configure_package_config_file(grindConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/grindConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/grind)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/grindConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/grindConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/grindConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/grind)
# The .pc file locates the prefix relative to itself, so an install can be moved.
file(RELATIVE_PATH GRIND_PC_TO_PREFIX ${CMAKE_INSTALL_FULL_LIBDIR}/pkgconfig
     ${CMAKE_INSTALL_PREFIX})
configure_file(grind.pc.in ${CMAKE_CURRENT_BINARY_DIR}/grind.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/grind.pc
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
