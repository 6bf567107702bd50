# Dataset, result and image files: bounded untrusted inputs (issue 8).
# alloc_probe.cpp replaces operator new in this binary only.
pmd_add_test(test_dataset alloc_probe.cpp test_paths.cpp test_json_bounds.cpp test_images.cpp test_sizes.cpp
              test_fuzz_regressions.cpp)
target_link_libraries(test_dataset PRIVATE pmd_dataset pmd_results pmd_pipeline pmd_sim opencv_core opencv_imgcodecs)
target_compile_definitions(test_dataset PRIVATE PMD_HANDMADE_DIR="${PROJECT_SOURCE_DIR}/tests/data/handmade")
