# One GoogleTest executable per source module; see pmd_add_test().
# pmd_add_test(name sources... [RESOURCE_LOCK lock]): RESOURCE_LOCK for
# tests that hold something only one process can (a fixed port).
function(pmd_add_test name)
  # RUN_SERIAL: nothing else runs beside it (a test that loads the machine).
  cmake_parse_arguments(PARSE_ARGV 1 arg "RUN_SERIAL" "RESOURCE_LOCK" "")
  add_executable(${name} ${arg_UNPARSED_ARGUMENTS})
  target_link_libraries(${name} PRIVATE GTest::gtest_main GTest::gmock)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests/common)
  pmd_warnings(${name})
  set(lock)
  if(arg_RESOURCE_LOCK)
    set(lock RESOURCE_LOCK ${arg_RESOURCE_LOCK})
  endif()
  if(arg_RUN_SERIAL)
    list(APPEND lock RUN_SERIAL TRUE)
  endif()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 ${lock})
endfunction()

# pmd_add_target_test(): a test binary run in the target rig (tests/target).
include(${PROJECT_SOURCE_DIR}/cmake/target_rig.cmake)

add_subdirectory(unit)
if("accuracy" IN_LIST PMD_TEST_PARTS)
  add_subdirectory(accuracy)
endif()
if("python" IN_LIST PMD_TEST_PARTS)
  add_subdirectory(python)  # the Python SDK against a real pmdd
endif()
add_subdirectory(bench)
add_subdirectory(repo)  # checks on the repository's own shape
add_subdirectory(install)
add_subdirectory(fuzz)  # libFuzzer targets (PMD_FUZZ) or their bounded CTest run
add_subdirectory(target)  # a VM with real kernel drivers (DRM/KMS, GPIO)

# The longest tests first on a fresh build tree too. CTest orders a run by
# the times it measured in earlier runs (Testing/Temporary/CTestCostData.txt),
# and a clean clone has none: it then runs the tests in their declared order,
# and the two 90-second Uncertainty tests, declared late, ran at the end with
# one core idle beside them (a clean clone's ctest: 822.6 s, against 620 s
# in a tree with times). tests/ctest-costs.txt holds the times of such a
# clean-clone run (tests of 0.5 s or more; docs/performance.md "The test
# suite"), copied in only when the tree has no times of its own; CTest then
# keeps it up to date. A test missing from it only starts in its declared order.
set(PMD_CTEST_COSTS ${CMAKE_BINARY_DIR}/Testing/Temporary/CTestCostData.txt)
if(NOT EXISTS ${PMD_CTEST_COSTS})
  configure_file(ctest-costs.txt ${PMD_CTEST_COSTS} COPYONLY)
endif()
