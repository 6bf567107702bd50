// Screen calibration of the simulated section 6.1 rig (the target "in
// <= 60 s"): twelve mirror poses at pmd-lab's default sampling (every 8th
// camera pixel), 0.02 px phase noise, the joint sag fit with model choice.
// Same-run baseline: the same adjustment with the sag fit off, so the
// figure reads as the price of the sag model.
#include <benchmark/benchmark.h>

#include "calib_sim.hpp"
#include "metrology/calibration/screen_calibration.hpp"

#include "bench_main.hpp"

namespace {

using namespace pmd;
using namespace pmd::calibtest;

struct Poses {
  sim::Scene rig = sim::default_scene();
  std::vector<PoseObservations> poses;
};

const Poses& twelve() {
  static const Poses p = [] {
    Poses out;
    const auto specs = twelve_poses();
    for (std::size_t k = 0; k < specs.size(); ++k) {
      const sim::Scene s = mirror_scene(out.rig, specs[k]);
      out.poses.push_back(traced_observations(s, 8, 0.02, 100 + k, "pose" + std::to_string(k)));
    }
    return out;
  }();
  return p;
}

void run(benchmark::State& state, bool sag) {
  const Poses& p = twelve();
  ScreenCalibrationOptions o;
  o.fit_sag = sag;
  for (auto _ : state) {
    auto r = calibrate_screen(p.rig.camera, p.rig.screen, p.poses, o);
    if (!r.ok()) {
      state.SkipWithError(r.error().message().c_str());
      break;
    }
    benchmark::DoNotOptimize(r);
  }
}

void BM_BaselineTwelvePosesNoSag(benchmark::State& state) { run(state, false); }
void BM_TwelvePosesWithSag(benchmark::State& state) { run(state, true); }
BENCHMARK(BM_BaselineTwelvePosesNoSag)->Unit(benchmark::kSecond)->Iterations(2);
BENCHMARK(BM_TwelvePosesWithSag)->Unit(benchmark::kSecond)->Iterations(2);

}  // namespace

PMD_BENCHMARK_MAIN()
