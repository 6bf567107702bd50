pmd_add_test(test_analysis test_curvature.cpp test_shape.cpp test_stoney.cpp)
target_link_libraries(test_analysis PRIVATE pmd_analysis)
