# File formats and durable writes (firmware/dataset).
pmd_add_test(test_files test_files.cpp)
target_link_libraries(test_files PRIVATE pmd_dataset Threads::Threads)
pmd_add_test(test_golden test_golden.cpp)
target_link_libraries(test_golden PRIVATE pmd_results pmd_analysis pmd_sim)
target_compile_definitions(test_golden PRIVATE PMD_TEST_DATA="${PROJECT_SOURCE_DIR}/tests/data")
# Dataset, result and image files: bounded untrusted inputs.
# alloc_probe.cpp replaces operator new in this binary only.
pmd_add_test(test_dataset alloc_probe.cpp test_paths.cpp test_json_bounds.cpp test_images.cpp test_sizes.cpp
              test_fuzz_regressions.cpp)
target_link_libraries(test_dataset PRIVATE pmd_dataset pmd_results pmd_pipeline pmd_sim opencv_core opencv_imgcodecs)
target_compile_definitions(test_dataset PRIVATE PMD_HANDMADE_DIR="${PROJECT_SOURCE_DIR}/tests/data/handmade")
