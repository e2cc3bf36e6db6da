# LCM message types -> C bindings (a static library, grind_lcmtypes) and Python bindings
# (package grindmsg under ${CMAKE_CURRENT_BINARY_DIR}/python), both generated at build
# time by Debian's lcm-gen.  The venv ships another lcm-gen (1.5.x); the C bindings must
# match the liblcm we link (Debian 1.3.1), so the path is explicit, not a PATH search.
set(GRIND_LCM_GEN /usr/bin/lcm-gen CACHE FILEPATH "lcm-gen matching the linked liblcm")

set(GRIND_LCM_TYPES axis_state_t process_force_t daemon_status_t run_control_t
                    surface_snapshot_t)
set(gen_c ${CMAKE_CURRENT_BINARY_DIR}/c)
set(gen_py ${CMAKE_CURRENT_BINARY_DIR}/python)
set(c_sources)
set(py_sources)
set(lcm_files)
foreach(t ${GRIND_LCM_TYPES})
  list(APPEND lcm_files ${CMAKE_CURRENT_SOURCE_DIR}/${t}.lcm)
  list(APPEND c_sources ${gen_c}/grindmsg_${t}.c)
  list(APPEND py_sources ${gen_py}/grindmsg/${t}.py)
endforeach()

add_custom_command(
  OUTPUT ${c_sources}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${gen_c}
  COMMAND ${GRIND_LCM_GEN} -c --c-cpath ${gen_c} --c-hpath ${gen_c} ${lcm_files}
  DEPENDS ${lcm_files}
  COMMENT "lcm-gen (C): grindmsg"
  VERBATIM)
add_custom_command(
  OUTPUT ${py_sources}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${gen_py}
  COMMAND ${GRIND_LCM_GEN} -p --ppath ${gen_py} ${lcm_files}
  DEPENDS ${lcm_files}
  COMMENT "lcm-gen (Python): grindmsg"
  VERBATIM)
add_custom_target(grind_lcmtypes_py ALL DEPENDS ${py_sources})

add_library(grind_lcmtypes STATIC ${c_sources})
target_include_directories(grind_lcmtypes PUBLIC ${gen_c})
target_link_libraries(grind_lcmtypes PUBLIC PkgConfig::LCM)
# Generated code: its own warnings are not ours to fix.
target_compile_options(grind_lcmtypes PRIVATE -w)
