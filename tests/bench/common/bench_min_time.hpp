// The minimum time of a benchmark, shortened for the speed guard
// (scripts/bench.py --short sets PMD_BENCH_MIN_TIME, seconds): the guard
// runs inside CTest and wants a ratio in seconds, not the long run's
// precision. Unset: the benchmark's own.
#pragma once

#include <cstdlib>

namespace pmd::bench {

inline double min_time(double normal_s) {
  const char* s = std::getenv("PMD_BENCH_MIN_TIME");
  if (s == nullptr || *s == '\0') return normal_s;
  const double v = std::atof(s);
  return v > 0 ? v : normal_s;
}

}  // namespace pmd::bench
