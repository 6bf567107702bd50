pmd_add_test(test_fringe test_pattern.cpp test_decode.cpp)
target_link_libraries(test_fringe PRIVATE pmd_fringe)
