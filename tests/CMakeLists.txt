# One GoogleTest executable per source module; see pmd_add_test().
function(pmd_add_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE GTest::gtest_main GTest::gmock)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests/common)
  pmd_warnings(${name})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

add_subdirectory(unit)
if("accuracy" IN_LIST PMD_TEST_PARTS)
  add_subdirectory(accuracy)
endif()
add_subdirectory(bench)
add_subdirectory(install)
add_subdirectory(fuzz)  # libFuzzer targets (PMD_FUZZ) or their bounded CTest run
