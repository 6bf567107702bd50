pmd_add_test(test_geometry geometry/test_camera.cpp geometry/test_screen.cpp geometry/test_mask.cpp
             geometry/test_opencv_reference.cpp)
# OpenCV's calib3d is the independent reference for the camera model.
target_link_libraries(test_geometry PRIVATE pmd_core opencv_core opencv_calib3d)

# Each module's tests live in their own folder with their own CMakeLists.txt.
# PMD_TEST_PARTS narrows the set while a module is being written; a part
# named without its folder is an error, not a silently smaller suite.
# "accuracy" is tests/accuracy and "python" tests/python (tests/CMakeLists.txt).
set(PMD_TEST_PARTS "fringe;sim;integration;reconstruction;analysis;calibration;dataset;plot;cli;hal;controller;protocol;api;sdk;python;accuracy"
    CACHE STRING "test folders to build")
foreach(part ${PMD_TEST_PARTS})
  if(part STREQUAL "accuracy" OR part STREQUAL "python")
    continue()
  endif()
  if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/CMakeLists.txt)
    message(FATAL_ERROR "PMD_TEST_PARTS names '${part}', but tests/unit/${part}/CMakeLists.txt does not exist")
  endif()
  add_subdirectory(${part})
endforeach()
