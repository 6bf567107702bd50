// Frames through the hardware layer (docs/performance.md "Hardware layer"):
//  - aravis: arv-fake-gv-camera-0.8 over loopback streaming 1920 x 1200
//    Mono16 free-running; frames per second, MB/s and frames dropped,
//    against a memcpy of the same bytes per frame (the baseline);
//  - sim: time from a trigger pulse to the rendered frame in the consumer's
//    hands.
#include <benchmark/benchmark.h>

#include <cstring>
#include <thread>
#include <unistd.h>
#include <vector>

#include <nlohmann/json.hpp>

#include "hal/registry.hpp"
#include "process.hpp"
#include "sim/scene.hpp"
#include "sim_test_util.hpp"

#include "bench_main.hpp"

namespace {

using namespace std::chrono_literals;
using nlohmann::json;

constexpr int kW = 1920, kH = 1200;
constexpr std::size_t kBytes = static_cast<std::size_t>(kW) * kH * 2;

void BM_MemcpyFrame(benchmark::State& state) {
  std::vector<std::byte> a(kBytes, std::byte{1}), b(kBytes);
  for (auto _ : state) {
    std::memcpy(b.data(), a.data(), kBytes);
    benchmark::DoNotOptimize(b.data());
    benchmark::ClobberMemory();
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * kBytes));
  state.counters["fps"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_MemcpyFrame)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_AravisGigEFrame(benchmark::State& state) {
  const std::string serial = "BENCH" + std::to_string(::getpid() % 10000);
  pmd::test::ChildProcess camera({PMD_ARV_FAKE_GV_CAMERA, "-i", "127.0.0.1", "-s", serial});
  std::this_thread::sleep_for(300ms);
  const json config{{"camera", {{"backend", "aravis"}, {"id", serial}, {"pixel_format", "Mono16"}, {"buffers", 16},
                                {"roi", {0, 0, kW, kH}}, {"frame_rate_hz", static_cast<double>(state.range(0))},
                                {"trigger", {{"enabled", false}}}}}};
  pmd::Expected<pmd::hal::Devices> d = pmd::Error{};
  for (int attempt = 0; attempt < 20; ++attempt) {
    d = pmd::hal::open_devices(config);
    if (d.ok()) break;
    std::this_thread::sleep_for(200ms);
  }
  if (!d.ok()) {
    state.SkipWithError(d.error().message().c_str());
    return;
  }
  pmd::hal::Camera& cam = *d->camera;
  if (!cam.start().ok()) {
    state.SkipWithError("start failed");
    return;
  }
  std::uint64_t first_id = 0, last_id = 0, frames = 0, errors = 0;
  for (auto _ : state) {
    auto f = cam.next_frame(2000ms);
    if (!f.ok()) {
      ++errors;
      continue;
    }
    benchmark::DoNotOptimize(f->bytes().data());
    if (frames == 0) first_id = f->info().frame_id;
    last_id = f->info().frame_id;
    ++frames;
  }
  const pmd::hal::CameraStats s = cam.stats();
  // Frame ids the camera sent that never reached us (the fake camera's ids
  // are 16-bit and wrap; a run here is far shorter than 65 536 frames).
  const std::uint64_t span = frames > 0 ? ((last_id - first_id) & 0xffff) + 1 : 0;
  state.SetBytesProcessed(static_cast<std::int64_t>(frames * kBytes));
  state.counters["fps"] = benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
  state.counters["dropped"] = static_cast<double>(span - frames);
  state.counters["errors"] = static_cast<double>(errors);
  state.counters["incomplete"] = static_cast<double>(s.incomplete);
  state.counters["missing_pkts"] = static_cast<double>(s.missing);
}
BENCHMARK(BM_AravisGigEFrame)->Arg(10)->Arg(25)->Arg(50)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(100);

void BM_SimTriggerToFrame(benchmark::State& state) {
  const pmd::sim::Scene scene = pmd::sim::testing::small_scene(300, static_cast<int>(state.range(0)));
  char dir[] = "/tmp/pmd_bench_hal_XXXXXX";
  if (::mkdtemp(dir) == nullptr) {
    state.SkipWithError("mkdtemp");
    return;
  }
  const std::string file = std::string(dir) + "/scene.json";
  {
    FILE* f = std::fopen(file.c_str(), "w");
    const std::string text = pmd::sim::scene_to_json(scene).dump();
    std::fwrite(text.data(), 1, text.size(), f);
    std::fclose(f);
  }
  auto d = pmd::hal::open_devices(json{{"sim", {{"scene", file}}},
                                       {"camera", {{"backend", "sim"}, {"pixel_format", "Mono16"}}},
                                       {"trigger", {{"backend", "sim"}, {"width_us", 1}}}});
  std::remove(file.c_str());
  ::rmdir(dir);
  if (!d.ok()) {
    state.SkipWithError(d.error().message().c_str());
    return;
  }
  (void)d->trigger->arm();
  (void)d->camera->start();
  for (auto _ : state) {
    (void)d->trigger->fire();
    auto f = d->camera->next_frame(5000ms);
    if (!f.ok()) state.SkipWithError(f.error().message().c_str());
    benchmark::DoNotOptimize(f);
  }
  state.counters["pixels"] = static_cast<double>(scene.camera.width) * scene.camera.height;
}
// Binning 1 is the full 1920 x 1200 camera; 4 is 480 x 300.
BENCHMARK(BM_SimTriggerToFrame)->Arg(4)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

PMD_BENCHMARK_MAIN()
