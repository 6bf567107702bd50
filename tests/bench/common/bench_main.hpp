// main() of a benchmark that times what pmdd runs: pmdd's start settings
// first (controller/allocator.hpp: large blocks mapped on their own, in
// transparent huge pages, one OpenMP thread; it re-executes the benchmark
// once), then
// Google Benchmark's own main.
#pragma once

#include <benchmark/benchmark.h>

#include "controller/allocator.hpp"

#define PMD_BENCHMARK_MAIN()                                      \
  int main(int argc, char** argv) {                               \
    pmd::controller::configure_runtime(argv);                     \
    benchmark::Initialize(&argc, argv);                           \
    if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1; \
    benchmark::RunSpecifiedBenchmarks();                          \
    benchmark::Shutdown();                                        \
    return 0;                                                     \
  }
