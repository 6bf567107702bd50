// main() of a benchmark that times what pmdd runs: pmdd's memory policy
// first (controller/allocator.hpp: large blocks mapped on their own, in
// transparent huge pages, which re-executes the benchmark once), then
// Google Benchmark's own main.
#pragma once

#include <benchmark/benchmark.h>

#include "controller/allocator.hpp"

#define PMD_BENCHMARK_MAIN()                                      \
  int main(int argc, char** argv) {                               \
    pmd::controller::configure_allocator(argv);                   \
    benchmark::Initialize(&argc, argv);                           \
    if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1; \
    benchmark::RunSpecifiedBenchmarks();                          \
    benchmark::Shutdown();                                        \
    return 0;                                                     \
  }
