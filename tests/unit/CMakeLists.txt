pmd_add_test(test_geometry geometry/test_camera.cpp geometry/test_screen.cpp)
target_link_libraries(test_geometry PRIVATE pmd_metrology)
