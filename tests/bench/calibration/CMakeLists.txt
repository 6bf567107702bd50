pmd_add_bench(bench_calibration bench_calibration.cpp)
target_include_directories(bench_calibration PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/calibration ${PROJECT_SOURCE_DIR}/tests/common)
target_link_libraries(bench_calibration PRIVATE pmd_calibration pmd_sim GTest::gtest)
