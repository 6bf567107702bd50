# File formats and durable writes (firmware/dataset).
pmd_add_test(test_files test_files.cpp)
target_link_libraries(test_files PRIVATE pmd_dataset Threads::Threads)
pmd_add_test(test_golden test_golden.cpp)
target_link_libraries(test_golden PRIVATE pmd_results pmd_analysis pmd_sim)
target_compile_definitions(test_golden PRIVATE PMD_TEST_DATA="${PROJECT_SOURCE_DIR}/tests/data")
