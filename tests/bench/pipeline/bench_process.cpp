// Full `process` of a 300 mm wafer at 0.5 mm (about 283k grid nodes) from
// decoded screen coordinates: 4 RC rounds, curvature, bow/warp/sphere, and
// Stoney stress against a second measurement. Cold (first factorization)
// and warm (cached factorization, the production case: same rig, same
// wafer size, same mask) side by side, with a same-run baseline: one pass
// over the decoded maps (read u and v, write one float per pixel).
#include <cstring>

#include <benchmark/benchmark.h>

#include "bench_min_time.hpp"
#include "metrology/analysis/curvature.hpp"
#include "metrology/analysis/stoney.hpp"
#include "metrology/reconstruction/rc.hpp"
#include "pipeline/measure.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"
#include "sim/trace.hpp"

#include <cmath>
#include <limits>

#include "bench_main.hpp"

namespace {

using namespace pmd;

struct Data {
  sim::Scene scene;
  DecodeResult decoded;
  ProcessOptions options;
};

const Data& data() {
  static const Data d = [] {
    Data out;
    out.scene = sim::default_scene(300.0);
    auto bow = std::make_shared<sim::Biconic>();
    bow->radius_x_mm = 60000.0;
    bow->radius_y_mm = 90000.0;
    out.scene.surface = bow;
    // The exact screen coordinates stand in for decoded ones: the cost of
    // the reconstruction does not depend on their noise.
    const sim::TruthMaps t = sim::trace_all(out.scene);
    out.decoded.u = t.u;
    out.decoded.v = t.v;
    // A uniform decoder sigma where decoded: what the uncertainty maps cost
    // does not depend on its value either.
    out.decoded.sigma_u = out.decoded.sigma_v = Image<float>(t.u.width, t.u.height, std::numeric_limits<float>::quiet_NaN());
    for (std::size_t k = 0; k < t.u.data.size(); ++k)
      if (std::isfinite(t.u.data[k]) && std::isfinite(t.v.data[k])) out.decoded.sigma_u.data[k] = out.decoded.sigma_v.data[k] = 0.01f;
    out.options.diameter_mm = 300.0;
    out.options.grid_mm = 0.5;
    return out;
  }();
  return d;
}

void BM_BaselinePassOverDecodedMaps(benchmark::State& state) {
  const Data& d = data();
  std::vector<float> out(d.decoded.u.size());
  for (auto _ : state) {
    for (std::size_t i = 0; i < out.size(); ++i) out[i] = d.decoded.u.data[i] + d.decoded.v.data[i];
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_BaselinePassOverDecodedMaps)->Unit(benchmark::kMillisecond);

void run_process(benchmark::State& state, bool warm, int window = CurvatureOptions{}.window,
                 int uncertainty_samples = ProcessOptions{}.uncertainty_samples) {
  const Data& d = data();
  ProcessOptions options = d.options;
  options.curvature.window = window;
  options.uncertainty_samples = uncertainty_samples;
  auto M = biaxial_modulus_pa("si100");
  const StoneyInputs in{*M, 0.775, 500e-6};
  IntegrationCache cache;
  if (warm) {
    auto m = process_decoded(d.decoded, d.scene.camera, d.scene.screen, options, &cache);
    if (!m.ok()) state.SkipWithError(m.error().message().c_str());
  }
  for (auto _ : state) {
    if (!warm) cache.clear();
    auto m = process_decoded(d.decoded, d.scene.camera, d.scene.screen, options, &cache);
    if (!m.ok()) {
      state.SkipWithError(m.error().message().c_str());
      break;
    }
    auto s = stoney_stress(m->curvature, m->curvature, in);
    benchmark::DoNotOptimize(s);
    state.counters["nodes"] = static_cast<double>(m->integration.samples_used);
    // Where the time goes, as the summary's timings give it: the RC rounds,
    // then the uncertainty, curvature and shape metrics (ms, last run).
    state.counters["reconstruct_ms"] = 1e3 * m->reconstruct_s;
    state.counters["analyse_ms"] = 1e3 * m->analyse_s;
    for (const RcRound& r : m->rounds) state.counters["round" + std::to_string(r.round) + "_ms"] = 1e3 * r.seconds;
  }
}

void BM_ProcessWarmCache(benchmark::State& state) { run_process(state, true); }
void BM_ProcessColdCache(benchmark::State& state) { run_process(state, false); }
BENCHMARK(BM_ProcessWarmCache)->Unit(benchmark::kMillisecond)->MinTime(pmd::bench::min_time(2.0));
BENCHMARK(BM_ProcessColdCache)->Unit(benchmark::kMillisecond)->Iterations(3);
// pmdd's default resolution, 5.5 mm: 11 nodes on the 0.5 mm grid (docs/analysis.md "Resolution").
void BM_ProcessWarmCacheDefaultResolution(benchmark::State& state) { run_process(state, true, 11); }
BENCHMARK(BM_ProcessWarmCacheDefaultResolution)->Unit(benchmark::kMillisecond)->MinTime(2.0);
// The same without the uncertainty maps: what they cost (docs/performance.md).
void BM_ProcessWarmCacheDefaultResolutionNoUncertainty(benchmark::State& state) { run_process(state, true, 11, 0); }
BENCHMARK(BM_ProcessWarmCacheDefaultResolutionNoUncertainty)->Unit(benchmark::kMillisecond)->MinTime(2.0);

// The curvature fit alone (window 5, and pmdd's 11), with the slopes'
// sigmas, on the slopes of one process: the largest part of the analysis.
const MeasurementResult& processed() {
  static const MeasurementResult m = [] {
    const Data& d = data();
    auto r = process_decoded(d.decoded, d.scene.camera, d.scene.screen, d.options);
    return r.ok() ? std::move(*r) : MeasurementResult{};
  }();
  return m;
}
void BM_CurvatureFromSlopes(benchmark::State& state) {
  const MeasurementResult& m = processed();
  CurvatureOptions o;
  o.window = static_cast<int>(state.range(0));
  for (auto _ : state) {
    auto c = curvature_from_slopes(m.slope_x, m.slope_y, o, &m.slope_x_sigma, &m.slope_y_sigma);
    if (!c.ok()) {
      state.SkipWithError(c.error().message().c_str());
      break;
    }
    benchmark::DoNotOptimize(c->mean.v.data());
  }
}
BENCHMARK(BM_CurvatureFromSlopes)->Arg(5)->Arg(11)->Unit(benchmark::kMillisecond);

// One RC step alone at the processed heights: the reprojection, the phase
// match and the slopes of every node; margin 0 (rounds 2 on) and the first
// round's margin, whose check reads the decoded cells around each node.
void BM_RcSlopes(benchmark::State& state) {
  const Data& d = data();
  const MeasurementResult& m = processed();
  const ScreenCoordinates uv{&d.decoded.u, &d.decoded.v};
  const double margin = state.range(0) != 0 ? RcOptions{}.mask_margin_px : 0.0;
  Map sx, sy;
  for (auto _ : state) {
    rc_slopes_with_margin(uv, d.scene.camera, d.scene.screen, m.height, margin, &sx, &sy);
    benchmark::DoNotOptimize(sx.v.data());
  }
}
BENCHMARK(BM_RcSlopes)->Arg(0)->Arg(1)->ArgName("margin")->Unit(benchmark::kMillisecond);

}  // namespace

PMD_BENCHMARK_MAIN()
