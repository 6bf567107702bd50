pmd_add_bench(bench_sim bench_sim.cpp)
target_link_libraries(bench_sim PRIVATE pmd_sim)
