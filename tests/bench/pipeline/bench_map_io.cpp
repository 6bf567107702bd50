// Stored maps (docs/performance.md "Stored maps"): encoding and decoding a
// 601 x 601 float32 map (a 300 mm wafer at 0.5 mm) as the tool stores it,
// Deflate with the floating-point predictor, against the uncompressed TIFF
// (the baseline, in the same run): what compression costs per map, and
// what it saves. Two maps: a smooth height and a noisy curvature (the
// hardest to compress), NaN outside the wafer as in a result.
#include <benchmark/benchmark.h>

#include <cmath>
#include <limits>
#include <random>

#include "dataset/codecs.hpp"

#include "bench_main.hpp"

namespace {

pmd::Image<float> wafer_map(bool noisy) {
  constexpr int n = 601;
  pmd::Image<float> m(n, n);
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 1.0);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const double x = (i - 300) * 0.5, y = (j - 300) * 0.5, r2 = x * x + y * y;
      if (r2 > 150.0 * 150.0) {
        m(i, j) = std::numeric_limits<float>::quiet_NaN();
        continue;
      }
      // Height of a 72 m sphere (mm) or its curvature (1/mm) with 2 % noise.
      m(i, j) = noisy ? static_cast<float>(1.0 / 72000.0 * (1.0 + 0.02 * noise(rng))) : static_cast<float>(r2 / (2.0 * 72000.0));
    }
  return m;
}

void BM_EncodeMap(benchmark::State& state) {
  const pmd::Image<float> m = wafer_map(state.range(1) == 1);
  const int level = static_cast<int>(state.range(0));
  std::size_t bytes = 0;
  for (auto _ : state) {
    auto b = pmd::codec::encode_float_tiff(m, "map", level);
    if (!b.ok()) return state.SkipWithError(b.error().message().c_str());
    bytes = b->size();
    benchmark::DoNotOptimize(b->data());
  }
  state.counters["file_kb"] = static_cast<double>(bytes) / 1024.0;
  state.SetLabel(std::string(state.range(1) == 1 ? "curvature" : "height") + (level == 0 ? ", uncompressed (baseline)" : ""));
}

void BM_DecodeMap(benchmark::State& state) {
  const pmd::Image<float> m = wafer_map(state.range(1) == 1);
  const int level = static_cast<int>(state.range(0));
  auto b = pmd::codec::encode_float_tiff(m, "map", level);
  if (!b.ok()) return state.SkipWithError(b.error().message().c_str());
  for (auto _ : state) {
    auto d = pmd::codec::decode_float_tiff(*b, m.width, m.height, "map");
    if (!d.ok()) return state.SkipWithError(d.error().message().c_str());
    benchmark::DoNotOptimize(d->data.data());
  }
  state.SetLabel(std::string(state.range(1) == 1 ? "curvature" : "height") + (level == 0 ? ", uncompressed (baseline)" : ""));
}

BENCHMARK(BM_EncodeMap)->ArgsProduct({{0, 1, 6}, {0, 1}})->ArgNames({"zip_level", "noisy"})->Unit(benchmark::kMillisecond);
BENCHMARK(BM_DecodeMap)->ArgsProduct({{0, 1, 6}, {0, 1}})->ArgNames({"zip_level", "noisy"})->Unit(benchmark::kMillisecond);

}  // namespace

PMD_BENCHMARK_MAIN()
