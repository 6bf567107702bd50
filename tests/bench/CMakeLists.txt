# Google Benchmark executables, one per module. Each reports its time next
# to a baseline measured in the same run (see docs/performance.md).
function(pmd_add_bench name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE benchmark::benchmark pmd_allocator)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_FUNCTION_LIST_DIR}/common)
  pmd_warnings(${name})
endfunction()

foreach(part fringe sim dataset integration calibration pipeline hal api plc controller memory)
  if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/CMakeLists.txt)
    message(FATAL_ERROR "tests/bench/${part}/CMakeLists.txt does not exist")
  endif()
  add_subdirectory(${part})
endforeach()

# The speed guard (docs/performance.md "The speed guard"): the ratios of
# scripts/bench.py, short, against twice their documented values
# (ratios.json). On its own (RUN_SERIAL): beside other tests it would
# measure them. Not in a sanitized build, whose speed is not the product's.
if(NOT CMAKE_CXX_FLAGS MATCHES "sanitize")
  add_test(NAME perf_guard
           COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/scripts/bench.py --build ${PROJECT_BINARY_DIR} --short
                   --check ${CMAKE_CURRENT_SOURCE_DIR}/ratios.json --out ${CMAKE_CURRENT_BINARY_DIR}/perf_guard.json)
  set_tests_properties(perf_guard PROPERTIES RUN_SERIAL TRUE TIMEOUT 600)
endif()
