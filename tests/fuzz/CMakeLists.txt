# libFuzzer targets, one per untrusted input format (docs/fuzzing.md).
# Built only in the `fuzz` preset (clang-14, PMD_FUZZ=ON): every library is
# compiled with -fsanitize=fuzzer-no-link,address, the targets link the
# fuzzer runtime. In any other tree, a CTest test runs scripts/fuzz.sh, which
# builds that preset and runs each target for a bounded time on its seed
# corpus (tests/fuzz/corpus/<target>/), when clang-14 is installed.
option(PMD_FUZZ "build the libFuzzer targets (needs clang; see the fuzz preset)" OFF)

set(PMD_FUZZ_TARGETS dataset_json calibration_json camera_json scene_json png tiff)

if(PMD_FUZZ)
  add_custom_target(pmd_fuzzers)
  foreach(t ${PMD_FUZZ_TARGETS})
    add_executable(fuzz_${t} fuzz_${t}.cpp)
    target_link_libraries(fuzz_${t} PRIVATE pmd_dataset)
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    pmd_warnings(fuzz_${t})
    add_dependencies(pmd_fuzzers fuzz_${t})
  endforeach()
  target_link_libraries(fuzz_scene_json PRIVATE pmd_sim)
else()
  find_program(PMD_CLANGXX_14 clang++-14)
  if(PMD_CLANGXX_14)
    # 15 s per target (6 targets: 90 s of fuzzing) plus the fuzz tree's
    # build; the whole suite stays well under its 30 min.
    add_test(NAME fuzz_bounded COMMAND ${PROJECT_SOURCE_DIR}/scripts/fuzz.sh 15)
    # COST: started first (CTest runs the costliest first when it has no
    # timings of its own yet, as on a fresh CI clone), beside the rest.
    set_tests_properties(fuzz_bounded PROPERTIES TIMEOUT 1800 LABELS fuzz COST 1000)
  endif()
endif()
