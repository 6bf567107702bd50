pmd_add_bench(bench_api bench_api.cpp)
target_link_libraries(bench_api PRIVATE pmd_api)
