# libgrind: built as a shared and a static library from the same sources, exported as
# grind::grind and grind::grind_static, with a CMake package and a pkg-config file.
set(GRIND_SOURCES
  src/model.c
  src/zbuffer.c
  src/engage.c
  src/force.c
  src/filter.c
  src/step.c
  src/programme.c
)

# The step's inner loops are written for the vectoriser: `omp simd` reductions (no
# OpenMP runtime, only the pragma) and, by default, this CPU's vector width.
set(GRIND_OPT_FLAGS -fopenmp-simd)
if(GRIND_NATIVE)
  list(APPEND GRIND_OPT_FLAGS -march=native)
endif()

find_library(MATH_LIBRARY m REQUIRED)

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
