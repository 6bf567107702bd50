// The controller on the simulated tool (docs/performance.md "Controller"):
// wafers per hour with processing of wafer N overlapping the capture of
// wafer N+1 against the same wafers one after the other (the baseline,
// overlap off), measured in the same run; the capture's share of a wafer;
// and the process's peak resident memory.
#include <benchmark/benchmark.h>
#include <sys/resource.h>
#include <unistd.h>

#include <filesystem>
#include <map>
#include <thread>
#include <vector>

#include "controller/controller.hpp"
#include "controller/decode_feed.hpp"
#include "controller/sequencer.hpp"
#include "dataset/images.hpp"
#include "metrology/fringe/pattern.hpp"

#include "bench_main.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace pmd::controller;

constexpr int kWafers = 3;

double peak_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;  // kB on Linux
}

// The frames of one sim-300-200 measurement, rendered once and kept, for
// the simulated camera to replay (hardware.sim.replay): the capture then
// costs the reading of 48 PNG files instead of the simulator's tracing and
// rendering, so the wafers per hour are pmdd's own with the simulator's
// cost set apart (all but the replay's file reading).
fs::path kept_frames(const fs::path& dir) {
  fs::remove_all(dir);
  ControllerConfig c;
  c.state_dir = dir;
  c.hardware = default_sim_hardware();
  auto ctl = Controller::create(c);
  if (!ctl.ok()) return {};
  Recipe r = default_sim_recipe(300);
  r.keep_raw_frames = true;
  if (!(*ctl)->store().put_recipe("frames-300", recipe_to_json(r).dump()).ok()) return {};
  StartRequest s;
  s.wafer_id = "sim-300-200";
  s.recipe = "frames-300";
  auto started = (*ctl)->start(s);
  if (!started.ok()) return {};
  auto m = (*ctl)->wait(started.id, 600s);
  if (!m.ok() || m->state != RecordState::kDone) return {};
  return dir / "results" / std::to_string(started.id) / "frames";
}

// Argument: 0 overlap off, 1 overlap on, 2 overlap on with the frames
// replayed.
void BM_WafersInARow(benchmark::State& state) {
  const bool overlap = state.range(0) >= 1, replay = state.range(0) == 2;
  const std::string tag = std::to_string(::getpid()) + "_" + std::to_string(state.range(0));
  const fs::path dir = fs::temp_directory_path() / ("pmd_bench_ctl_" + tag);
  const fs::path source = fs::temp_directory_path() / ("pmd_bench_ctl_frames_" + tag);
  fs::remove_all(dir);
  ControllerConfig c;
  c.state_dir = dir;
  c.hardware = default_sim_hardware();
  c.overlap = overlap;
  if (replay) {
    const fs::path frames = kept_frames(source);
    if (frames.empty()) return state.SkipWithError("could not keep the frames to replay");
    c.hardware["sim"]["replay"] = nlohmann::json::array({frames.string()});
  }
  auto ctl = Controller::create(c);
  if (!ctl.ok()) return state.SkipWithError(ctl.error().message().c_str());
  Controller& controller = **ctl;
  double capture_s = 0;
  for (auto _ : state) {
    auto sub = controller.subscribe(8192);
    std::vector<std::int64_t> ids;
    for (int k = 0; k < kWafers; ++k) {
      StartRequest r;
      r.wafer_id = "sim-300-200";
      // A start is refused (busy) while the previous wafer is still being
      // captured: the next one goes in as soon as the tool takes it.
      for (;;) {
        auto s = controller.start(r);
        if (s.ok()) {
          ids.push_back(s.id);
          break;
        }
        if (s.error->fault != Fault::kBusy) return state.SkipWithError(s.error->message().c_str());
        std::this_thread::sleep_for(20ms);
      }
    }
    for (auto id : ids) {
      auto m = controller.wait(id, 600s);
      if (!m.ok() || m->state != RecordState::kDone) return state.SkipWithError("a wafer failed");
    }
    std::map<std::int64_t, std::pair<std::chrono::system_clock::time_point, std::chrono::system_clock::time_point>> cap;
    while (auto e = sub->next(0ms)) {
      if (e->type != Event::Type::kProgress || e->step.rfind("capture ", 0) != 0) continue;
      auto& [first, last] = cap[e->measurement_id];
      if (e->step.rfind("capture 1/", 0) == 0) first = e->time;
      last = e->time;
    }
    for (const auto& [id, t] : cap) capture_s += std::chrono::duration<double>(t.second - t.first).count();
  }
  state.counters["wafers_per_hour"] =
      benchmark::Counter(static_cast<double>(kWafers) * static_cast<double>(state.iterations()) * 3600.0, benchmark::Counter::kIsRate);
  state.counters["capture_s_per_wafer"] = capture_s / (kWafers * static_cast<double>(state.iterations()));
  state.counters["peak_rss_mb"] = peak_rss_mb();
  state.SetLabel(replay ? "overlap on, frames replayed" : overlap ? "overlap on" : "overlap off (baseline)");
  ctl->reset();
  fs::remove_all(dir);
  fs::remove_all(source);
}
BENCHMARK(BM_WafersInARow)->Arg(0)->Arg(1)->Arg(2)->ArgName("overlap")->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

// The sequencer's own cost (the target: overhead beyond frames x (frame
// period + settle), target <= 5 %). Baseline, in the same run on the same
// simulated devices: for each pattern of the built-in recipe, show it (the
// flip), wait the settle time, fire and take the frame (the camera's
// frame time), timed as one run with the patterns made before it: what the
// hardware takes. Then capture() itself, which adds the pattern's making,
// the interlock reads, the frame checks and the conversion to counts.
void BM_CaptureOverhead(benchmark::State& state) {
  auto devices = pmd::hal::open_devices(default_sim_hardware());
  if (!devices.ok()) return state.SkipWithError(devices.error().message().c_str());
  pmd::hal::Devices& d = *devices;
  const Recipe recipe = default_sim_recipe(300);
  const pmd::hal::DisplayMode mode = d.display->mode();
  pmd::FringeSequence seq = pmd::default_sequence(mode.width, mode.height);
  seq.steps = recipe.steps;
  CapturePlan plan;
  plan.frames = seq.frames();
  plan.settle = std::chrono::milliseconds(static_cast<int>(recipe.settle_ms));
  double hardware_s = 0, capture_s = 0;
  for (auto _ : state) {
    // The hardware alone, timed as one run (so the flips fall on the
    // panel's vblanks as they do in a capture): two patterns made before
    // it, shown in turn (the simulated camera's render does not depend on
    // what the panel shows).
    const std::vector<std::uint8_t> patterns[2] = {pmd::pattern_image(plan.frames.front(), mode.width, mode.height, plan.precomp_gamma),
                                                   pmd::pattern_image(plan.frames.back(), mode.width, mode.height, plan.precomp_gamma)};
    if (!d.trigger->arm().ok() || !d.camera->start().ok()) return state.SkipWithError("arm/start");
    const auto h0 = std::chrono::steady_clock::now();
    for (std::size_t k = 0; k < plan.frames.size(); ++k) {
      const auto& pattern = patterns[k % 2];
      auto flip = d.display->show({pattern.data(), mode.width, mode.height, static_cast<std::size_t>(mode.width)}, 2000ms);
      if (!flip.ok()) return state.SkipWithError(flip.error().message().c_str());
      std::this_thread::sleep_until(std::chrono::steady_clock::time_point(
          std::chrono::duration_cast<std::chrono::steady_clock::duration>(flip->vblank + plan.settle)));
      if (!d.trigger->fire().ok()) return state.SkipWithError("fire");
      auto frame = d.camera->next_frame(10000ms);
      if (!frame.ok()) return state.SkipWithError(frame.error().message().c_str());
    }
    hardware_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - h0).count();
    (void)d.trigger->disarm();
    (void)d.camera->stop();
    // The sequencer; with decode:1, as pmdd runs it for a recipe that does
    // not keep its frames: each frame goes to a DecodeFeed, whose thread
    // folds the groups while the capture goes on.
    // With decode:2, as pmdd runs it for a recipe that keeps its frames:
    // the feed's thread also writes each frame as a PNG before it folds it.
    std::atomic<bool> cancel{false};
    std::unique_ptr<DecodeFeed> feed;
    const fs::path spool = fs::temp_directory_path() / ("pmd_bench_spool_" + std::to_string(::getpid()));
    if (state.range(0) >= 1) {
      DecodeFeed::Keep keep;
      if (state.range(0) == 2) {
        fs::create_directories(spool);
        keep = [&spool](std::size_t k, pmd::ImageView<std::uint16_t> image, int bit_depth) {
          return pmd::write_frame_png(spool / ("frame_" + std::to_string(k) + ".png"), image, bit_depth);
        };
      }
      feed = std::make_unique<DecodeFeed>(plan.frames, mode.width, mode.height, pmd::DecodeOptions{}, pmd::hal::BulkPriority{},
                                          pmd::hal::CameraSettings{}.buffers, std::move(keep));
      plan.on_frame = [f = feed.get()](std::size_t k, pmd::hal::Frame&& frame, int bit_depth) {
        return f->push(k, std::move(frame), bit_depth);
      };
    }
    const auto t0 = std::chrono::steady_clock::now();
    auto r = capture(d, plan, cancel, nullptr);
    capture_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (std::holds_alternative<FaultError>(r)) return state.SkipWithError(std::get<FaultError>(r).message().c_str());
    if (feed && !feed->finish().ok()) return state.SkipWithError("decode during the capture failed");
    if (feed) {
      state.counters["frames_held_peak"] = static_cast<double>(feed->peak_frames_held());
      state.counters["frames_queued_peak"] = static_cast<double>(feed->peak_queued());
      state.counters["frames_in_place"] = static_cast<double>(feed->frames_in_place());
    }
    feed.reset();
    fs::remove_all(spool);
    plan.on_frame = nullptr;
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["frames"] = static_cast<double>(plan.frames.size());
  state.counters["hardware_s"] = hardware_s / n;
  state.counters["capture_s"] = capture_s / n;
  state.counters["overhead_pct"] = 100.0 * (capture_s / hardware_s - 1.0);
  state.SetLabel(state.range(0) == 2   ? "frames decoded and written during the capture (pmdd, keep_raw_frames)"
                 : state.range(0) == 1 ? "frames decoded during the capture (pmdd)"
                                       : "frames held by the capture");
}
// What the sequencer does per pattern beyond the hardware: make the
// panel's pattern, convert the camera's frame to counts.
void BM_PatternImage(benchmark::State& state) {
  const pmd::FringeSequence seq = pmd::default_sequence(3840, 2160);
  const auto frames = seq.frames();
  std::size_t k = 0;
  for (auto _ : state) benchmark::DoNotOptimize(pmd::pattern_image(frames[k++ % frames.size()], 3840, 2160, 2.2));
}
BENCHMARK(BM_PatternImage)->Unit(benchmark::kMillisecond);

void BM_InterlockRead(benchmark::State& state) {
  auto devices = pmd::hal::open_devices(default_sim_hardware());
  if (!devices.ok()) return state.SkipWithError(devices.error().message().c_str());
  for (auto _ : state) benchmark::DoNotOptimize(check_interlocks(*devices->stage, {"door_closed", "wafer_present"}));
}
BENCHMARK(BM_InterlockRead)->Unit(benchmark::kMillisecond);

BENCHMARK(BM_CaptureOverhead)->Arg(0)->Arg(1)->Arg(2)->ArgName("decode")->Iterations(2)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace

PMD_BENCHMARK_MAIN()
