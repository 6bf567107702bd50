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
