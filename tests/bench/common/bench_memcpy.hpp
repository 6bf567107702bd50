// The baseline of the benchmarks that time work on a capture's frames: a
// memcpy of `frames` buffers of `samples` 16-bit samples each (48 frames of
// 1920 x 1200: beyond the caches, as a capture is), the best of five
// passes, in seconds per pass.
#pragma once

#include <algorithm>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

#include <benchmark/benchmark.h>

namespace pmd::bench {

inline double memcpy_frames_s(std::size_t samples, std::size_t frames = 48) {
  std::vector<std::vector<std::uint16_t>> src(frames, std::vector<std::uint16_t>(samples, 1)), dst = src;
  double best = 1e9;
  for (int rep = 0; rep < 5; ++rep) {
    const auto a = std::chrono::steady_clock::now();
    for (std::size_t k = 0; k < frames; ++k) std::memcpy(dst[k].data(), src[k].data(), samples * sizeof(std::uint16_t));
    benchmark::DoNotOptimize(dst.back().data());
    benchmark::ClobberMemory();
    best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count());
  }
  return best;
}

}  // namespace pmd::bench
