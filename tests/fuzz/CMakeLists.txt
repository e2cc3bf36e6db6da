# Coverage-guided fuzz targets (tests/fuzz/README.md).  Each fuzz_<name>.c defines
# LLVMFuzzerTestOneInput.
#   GRIND_FUZZ=ON (clang, ./grind fuzz): linked with libFuzzer, every library built with
#                 coverage (-fsanitize=fuzzer-no-link, top-level CMakeLists.txt)
#   otherwise:    linked with replay_main.c; ctest's fuzz_replay_<name> runs the committed
#                 seeds (corpus/<name>/) and the inputs of bugs found (regressions/<name>/)
#                 once each -- under ASan and UBSan in the GRIND_SANITIZE build
set(fuzz_dir ${CMAKE_CURRENT_SOURCE_DIR})
set(fuzz_targets runconf checkpoint)
if(TARGET grind_daemon_common)
  list(APPEND fuzz_targets lcm_datagram)
endif()
foreach(t ${fuzz_targets})
  if(GRIND_FUZZ)
    add_executable(fuzz_${t} ${fuzz_dir}/fuzz_${t}.c)
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(fuzz_${t} ${fuzz_dir}/fuzz_${t}.c ${fuzz_dir}/replay_main.c)
  endif()
  target_include_directories(fuzz_${t} PRIVATE ${fuzz_dir})
  target_compile_options(fuzz_${t} PRIVATE -Werror)
  if(t STREQUAL "lcm_datagram")
    target_link_libraries(fuzz_${t} PRIVATE grind_daemon_common)
  else()
    target_link_libraries(fuzz_${t} PRIVATE grind::grind_static)
  endif()
  set(inputs ${fuzz_dir}/corpus/${t})
  if(EXISTS ${fuzz_dir}/regressions/${t})
    list(APPEND inputs ${fuzz_dir}/regressions/${t})
  endif()
  if(GRIND_FUZZ)
    # a short run on the seeds (./grind test runs this build's ctest when clang is there)
    # (libFuzzer adds what it finds to the first folder: a scratch one, not the seeds)
    file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/work_${t})
    add_test(NAME fuzz_run_${t}
             COMMAND fuzz_${t} -max_total_time=5 -timeout=10 -rss_limit_mb=2048
                     -print_final_stats=1 -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/
                     ${CMAKE_CURRENT_BINARY_DIR}/work_${t} ${inputs})
  else()
    add_test(NAME fuzz_replay_${t} COMMAND fuzz_${t} ${inputs})
  endif()
endforeach()
