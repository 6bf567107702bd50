// Raw frames as the tool stores them (keep_raw_frames, the simulator's
// datasets): one 16-bit frame of the default 300 mm scene with the
// simulated tool's 0.3 % read noise (firmware/sim/scenes/wafer300_pre.json),
// a u frame and a v frame (fringes across and along the rows), encoded to
// PNG and decoded again, against a memcpy of the frame in the same run.
// Reported: ms per frame, the ratio to the memcpy, and the PNG's size as a
// fraction of the raw counts.
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include <benchmark/benchmark.h>

#include "dataset/codecs.hpp"
#include "sim/render.hpp"
#include "sim/scene.hpp"

#include "bench_main.hpp"
#include "bench_memcpy.hpp"

namespace {

// Frame 4 (u, the coarsest period: 4080 px, step 4 of 8) and frame 29 (v,
// 2295 px, step 5 of 8) of the default sequence.
const pmd::Image<std::uint16_t>& frame(bool u) {
  static const auto frames = [] {
    pmd::sim::Scene s = pmd::sim::default_scene(300.0);
    s.render.read_noise_fs = 0.003;
    auto r = pmd::sim::Renderer::create(s, 2);
    if (!r.ok()) std::abort();
    const auto seq = s.sequence.frames();
    return std::vector<pmd::Image<std::uint16_t>>{r->render_frame(seq[4], 4), r->render_frame(seq[29], 29)};
  }();
  return frames[u ? 0 : 1];
}

// A frame's memcpy at the memory's pace: 48 frames' buffers (beyond the
// caches, as a capture is) copied, per frame.
double memcpy_s(const pmd::Image<std::uint16_t>& img) { return pmd::bench::memcpy_frames_s(img.data.size()) / 48.0; }

void counters(benchmark::State& state, const pmd::Image<std::uint16_t>& img, double total_s, std::size_t png_bytes) {
  const double base = memcpy_s(img);
  state.counters["memcpy_ms"] = 1e3 * base;
  state.counters["ratio_vs_memcpy"] = total_s / static_cast<double>(state.iterations()) / base;
  state.counters["png_fraction"] = static_cast<double>(png_bytes) / static_cast<double>(img.data.size() * sizeof(std::uint16_t));
}

void BM_EncodeFramePng(benchmark::State& state, bool u) {
  const auto& img = frame(u);
  double total_s = 0;
  std::size_t bytes = 0;
  for (auto _ : state) {
    const auto a = std::chrono::steady_clock::now();
    auto png = pmd::codec::encode_gray_png(pmd::view(img), 12, 1, "frame");
    total_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
    if (!png.ok()) {
      state.SkipWithError(png.error().message().c_str());
      return;
    }
    bytes = png->size();
    benchmark::DoNotOptimize(png->data());
  }
  counters(state, img, total_s, bytes);
}

void BM_DecodeFramePng(benchmark::State& state, bool u) {
  const auto& img = frame(u);
  auto png = pmd::codec::encode_gray_png(pmd::view(img), 12, 1, "frame");
  if (!png.ok()) {
    state.SkipWithError(png.error().message().c_str());
    return;
  }
  double total_s = 0;
  for (auto _ : state) {
    const auto a = std::chrono::steady_clock::now();
    auto back = pmd::codec::decode_gray_png(*png, img.width, img.height, "frame");
    total_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
    if (!back.ok() || back->data != img.data) {
      state.SkipWithError("the decoded frame differs from the encoded one");
      return;
    }
  }
  counters(state, img, total_s, png->size());
}

}  // namespace

BENCHMARK_CAPTURE(BM_EncodeFramePng, u, true)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);
BENCHMARK_CAPTURE(BM_EncodeFramePng, v, false)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);
BENCHMARK_CAPTURE(BM_DecodeFramePng, u, true)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);
BENCHMARK_CAPTURE(BM_DecodeFramePng, v, false)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);

PMD_BENCHMARK_MAIN()
