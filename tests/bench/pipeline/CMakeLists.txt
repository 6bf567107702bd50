pmd_add_bench(bench_process bench_process.cpp)
target_link_libraries(bench_process PRIVATE pmd_pipeline pmd_sim)

pmd_add_bench(bench_map_io bench_map_io.cpp)
target_link_libraries(bench_map_io PRIVATE pmd_dataset)
