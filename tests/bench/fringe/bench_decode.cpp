// Decode + unwrap of a 1920x1200 sequence, 2 axes x 3 periods x 8 steps
// (48 frames), against a memcpy of the same frame bytes in the same run.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <numbers>
#include <random>
#include <thread>

#include <benchmark/benchmark.h>

#include "bench_min_time.hpp"
#include "metrology/fringe/decode.hpp"
#include "metrology/fringe/decode_kernels.hpp"

#include "bench_main.hpp"

namespace {

using namespace pmd;

constexpr int kW = 1920, kH = 1200;

struct Data {
  std::vector<FringeFrame> shown;
  std::vector<Image<std::uint16_t>> images;
  std::vector<CapturedFrame> captured;
};

const Data& data() {
  static const Data d = [] {
    Data out;
    const FringeSequence seq = default_sequence(3840, 2160);
    std::mt19937 rng(7);
    std::normal_distribution<float> noise(0.0f, 12.0f);
    for (const FringeFrame& f : seq.frames()) {
      Image<std::uint16_t> img(kW, kH);
      for (int y = 0; y < kH; ++y)
        for (int x = 0; x < kW; ++x) {
          const double a = f.axis == Axis::kU ? 200.0 + 1.7 * x : 150.0 + 1.6 * y;
          const double I = 3500.0 * f.value(a) + noise(rng);
          img(x, y) = static_cast<std::uint16_t>(std::clamp(I, 0.0, 4095.0));
        }
      out.shown.push_back(f);
      out.images.push_back(std::move(img));
    }
    for (std::size_t i = 0; i < out.shown.size(); ++i) out.captured.push_back({out.shown[i], &out.images[i]});
    return out;
  }();
  return d;
}

void BM_MemcpyFrames(benchmark::State& state) {
  const Data& d = data();
  std::vector<std::uint16_t> dst(static_cast<std::size_t>(kW) * kH);
  for (auto _ : state) {
    for (const auto& img : d.images) {
      std::memcpy(dst.data(), img.data.data(), img.data.size() * sizeof(std::uint16_t));
      benchmark::DoNotOptimize(dst.data());
      benchmark::ClobberMemory();
    }
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * 48 * kW * kH * 2);
}
BENCHMARK(BM_MemcpyFrames)->Unit(benchmark::kMillisecond)->MinTime(pmd::bench::min_time(1.0));

void BM_DecodeUnwrap(benchmark::State& state) {
  const Data& d = data();
  for (auto _ : state) {
    auto r = decode(d.captured, 12, 3840, 2160);
    benchmark::DoNotOptimize(r);
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * 48 * kW * kH * 2);
}
BENCHMARK(BM_DecodeUnwrap)->Unit(benchmark::kMillisecond)->MinTime(pmd::bench::min_time(2.0));

// The same decode in bands of rows on two threads (DecodeOptions::
// parallel_tasks): what the controller's second core gives one capture's
// decode when it has nothing else to do. Real time: two threads run.
void BM_DecodeUnwrapTwoThreads(benchmark::State& state) {
  const Data& d = data();
  DecodeOptions o;
  o.parallel_tasks = 2;
  o.parallel_for = [](int count, const std::function<void(int)>& task) {
    std::vector<std::thread> threads;
    for (int k = 1; k < count; ++k) threads.emplace_back(task, k);
    task(0);
    for (std::thread& t : threads) t.join();
  };
  for (auto _ : state) {
    auto r = decode(d.captured, 12, 3840, 2160, o);
    benchmark::DoNotOptimize(r);
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * 48 * kW * kH * 2);
}
BENCHMARK(BM_DecodeUnwrapTwoThreads)->Unit(benchmark::kMillisecond)->MinTime(pmd::bench::min_time(2.0))->UseRealTime();

// The same frames with a wafer's boundaries in them: dark outside a disc
// of 560 px radius and on 60 px dies at a 150 px pitch, 30 % of them (a
// patterned wafer at about 0.5 mm per pixel). Argument: extend_px (0 =
// the eroded mask only, 2 = the default edge extension), so the pair
// gives the extension's cost on a realistic boundary length.
const Data& wafer_data() {
  static const Data d = [] {
    Data out = data();
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> u01(0.0, 1.0);
    Image<std::uint8_t> dark(kW, kH, 0);
    for (int y = 0; y < kH; ++y)
      for (int x = 0; x < kW; ++x)
        if (std::hypot(x - 0.5 * kW, y - 0.5 * kH) > 560.0) dark(x, y) = 1;
    for (int by = 0; by < kH / 150; ++by)
      for (int bx = 0; bx < kW / 150; ++bx) {
        if (u01(rng) >= 0.3) continue;
        for (int y = by * 150 + 45; y < by * 150 + 105; ++y)
          for (int x = bx * 150 + 45; x < bx * 150 + 105; ++x) dark(x, y) = 1;
      }
    for (Image<std::uint16_t>& img : out.images)
      for (std::size_t p = 0; p < img.size(); ++p)
        if (dark.data[p]) img.data[p] = 40;
    out.captured.clear();
    for (std::size_t i = 0; i < out.shown.size(); ++i) out.captured.push_back({out.shown[i], &out.images[i]});
    return out;
  }();
  return d;
}

void BM_DecodeUnwrapWafer(benchmark::State& state) {
  const Data& d = wafer_data();
  DecodeOptions o;
  o.extend_px = static_cast<int>(state.range(0));
  std::size_t extended = 0;
  for (auto _ : state) {
    auto r = decode(d.captured, 12, 3840, 2160, o);
    extended = r->stats.extended;
    benchmark::DoNotOptimize(r);
  }
  state.counters["extended_px"] = static_cast<double>(extended);
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * 48 * kW * kH * 2);
}
BENCHMARK(BM_DecodeUnwrapWafer)->Arg(0)->Arg(2)->Unit(benchmark::kMillisecond)->MinTime(2.0);

// The fused per-row kernel alone (decode_kernels::fold) over the 48 frames
// of the default sequence, for each instruction set this CPU has (first
// argument: its index in decode_kernels::supported()), the rows read from
// memory (second argument 0) or the same four rows again and again, from
// the cache (1): its memory and its compute apart.
void BM_FoldKernel(benchmark::State& state) {
  const std::vector<decode_kernels::Isa> isas = decode_kernels::supported();
  const auto which = static_cast<std::size_t>(state.range(0));
  if (which >= isas.size()) return state.SkipWithError("this CPU does not have that instruction set");
  const decode_kernels::Isa isa = isas[which];
  const bool cached = state.range(1) == 1;
  const Data& d = data();
  constexpr int kSteps = 8, kGroups = 6;
  float cosd[kSteps], sind[kSteps];
  for (int n = 0; n < kSteps; ++n) {
    cosd[n] = static_cast<float>(std::cos(2 * std::numbers::pi * n / kSteps));
    sind[n] = static_cast<float>(std::sin(2 * std::numbers::pi * n / kSteps));
  }
  const auto w = static_cast<std::size_t>(kW);
  std::vector<float> prev(w), sw(w), swu(w), s2(w), mod(w * kH, 1e30f), coord(w * kH), sigma(w * kH);
  std::vector<std::uint32_t> bad(w);
  std::vector<std::uint8_t> reject(w * kH);
  for (auto _ : state) {
    for (int y = 0; y < kH; ++y) {
      const std::size_t off = static_cast<std::size_t>(y) * w;
      for (int g = 0; g < kGroups; ++g) {
        decode_kernels::Group k;
        k.steps = kSteps;
        k.cosd = cosd;
        k.sind = sind;
        k.max_count = 4095;
        k.period = 32;
        k.noise_gain = 1;
        k.order_residual = 0.25f;
        k.first = g % 3 == 0;
        k.last = g % 3 == 2;
        k.weight_scale = k.last ? 1.0f : 0.0f;  // the default: the finest period makes the coordinate
        k.start = 1920;
        k.min_modulation = 80;
        const std::uint16_t* rows[kSteps];
        const int yy = cached ? y % 4 : y;
        for (int n = 0; n < kSteps; ++n)
          rows[n] = d.images[static_cast<std::size_t>(g * kSteps + n)].data.data() + static_cast<std::size_t>(yy) * w;
        decode_kernels::fold(isa, rows, k,
                             {prev.data(), sw.data(), swu.data(), s2.data(), bad.data(), mod.data() + off, reject.data() + off,
                              coord.data() + off, sigma.data() + off},
                             kW);
      }
    }
    benchmark::DoNotOptimize(coord.data());
    benchmark::ClobberMemory();
  }
  state.SetLabel(std::string(decode_kernels::name(isa)) + (cached ? ", rows from cache" : ", rows from memory"));
}
BENCHMARK(BM_FoldKernel)->ArgsProduct({{0, 1, 2, 3}, {0, 1}})->Unit(benchmark::kMillisecond)->MinTime(pmd::bench::min_time(1.0));

}  // namespace

PMD_BENCHMARK_MAIN()
