// Renders the default 300 mm scene's 48-frame sequence (tracing included)
// and, in the same run, copies the 48 frame buffers as a baseline.
// Reported: time per full render and the ratio render / memcpy.
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstring>
#include <vector>

#include <benchmark/benchmark.h>

#include "sim/render.hpp"
#include "sim/scene.hpp"

#include "bench_main.hpp"
#include "bench_memcpy.hpp"

namespace {

using pmd::sim::Scene;

Scene bench_scene() {
  Scene s = pmd::sim::default_scene(300.0);
  auto bow = std::make_shared<pmd::sim::Biconic>();
  bow->radius_x_mm = 60000;
  bow->radius_y_mm = 90000;
  s.surface = std::make_shared<pmd::sim::Sum>(std::vector<pmd::sim::SurfacePtr>{
      bow, std::make_shared<pmd::sim::Gaussian>(0.002, 3.0, Eigen::Vector2d(40, -25))});
  return s;
}

// Baseline: memcpy of 48 buffers of 1920x1200 uint16, seconds per pass.
double memcpy_48_s() { return pmd::bench::memcpy_frames_s(1920u * 1200u); }

void BM_RenderDefault300(benchmark::State& state, int threads, double noise, double full_well_e = 0.0) {
  Scene s = bench_scene();
  s.render.read_noise_fs = noise;
  s.render.full_well_e = full_well_e;
  double total_s = 0;
  for (auto _ : state) {
    const auto a = std::chrono::steady_clock::now();
    auto r = pmd::sim::render(s, threads);
    total_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
    if (!r.ok()) {
      state.SkipWithError(r.error().message().c_str());
      break;
    }
    benchmark::DoNotOptimize(r->images.data());
  }
  const double base = memcpy_48_s();
  state.counters["frames"] = 48;
  state.counters["memcpy48_ms"] = 1e3 * base;
  state.counters["ratio_vs_memcpy"] = total_s / static_cast<double>(state.iterations()) / base;
}

void BM_TraceDefault300(benchmark::State& state) {
  const Scene s = bench_scene();
  for (auto _ : state) {
    auto r = pmd::sim::Renderer::create(s, 2);
    benchmark::DoNotOptimize(r.ok());
  }
}

void BM_Memcpy48(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(memcpy_48_s());
}

}  // namespace

BENCHMARK_CAPTURE(BM_RenderDefault300, threads2, 2, 0.0)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);
BENCHMARK_CAPTURE(BM_RenderDefault300, threads1, 1, 0.0)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK_CAPTURE(BM_RenderDefault300, threads2_read_noise, 2, 0.003)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(2);
// The noise alone on one core: photon noise (20 000 e-) and 0.05 % read
// noise, the repeat study's noise (tests/accuracy/uncertainty.cpp).
BENCHMARK_CAPTURE(BM_RenderDefault300, threads1_photon_noise, 1, 0.0005, 20000.0)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(2);
BENCHMARK(BM_TraceDefault300)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);
BENCHMARK(BM_Memcpy48)->Unit(benchmark::kMillisecond)->UseRealTime();

PMD_BENCHMARK_MAIN()
