# Google Benchmark executables, one per module. Each reports its time next
# to a baseline measured in the same run (see docs/performance.md).
function(pmd_add_bench name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE benchmark::benchmark)
  pmd_warnings(${name})
endfunction()

foreach(part fringe sim integration calibration pipeline hal api plc controller memory)
  if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/CMakeLists.txt)
    message(FATAL_ERROR "tests/bench/${part}/CMakeLists.txt does not exist")
  endif()
  add_subdirectory(${part})
endforeach()
