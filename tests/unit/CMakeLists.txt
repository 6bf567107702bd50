pmd_add_test(test_geometry geometry/test_camera.cpp geometry/test_screen.cpp)
target_link_libraries(test_geometry PRIVATE pmd_core)

# Each module's tests live in their own folder with their own CMakeLists.txt.
foreach(part fringe sim integration reconstruction analysis calibration dataset plot cli)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/CMakeLists.txt)
    add_subdirectory(${part})
  endif()
endforeach()
