// Every fault path of the sequencer's capture, run through a camera that
// injects faults in front of the simulated one: a late frame, an
// incomplete frame, a frame of another pattern (an old trigger's), a
// camera that stops delivering. Each case asserts the retries, the code
// and that the hardware is left safe: the panel dark, the trigger idle,
// the camera stopped, the vacuum off (docs/decisions.md "Late frames").
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <map>
#include <memory>
#include <optional>
#include <thread>
#include <variant>
#include <vector>

#include "controller/controller.hpp"
#include "controller/faults.hpp"
#include "controller/sequencer.hpp"
#include "hal/registry.hpp"
#include "hal/sim/backend.hpp"
#include "hal/sim/world.hpp"
#include "must.hpp"

namespace pmd::controller {
namespace {

using namespace std::chrono_literals;
using test::must;

enum class Inject {
  kLate,        // the frame comes after the timeout: the sequencer sees a timeout, the frame stays in flight
  kIncomplete,  // the frame comes broken (a lost packet): an I/O error with its id
  kStale,       // an earlier frame comes again: an old trigger's, of another pattern
  kStop,        // from this attempt on, the camera delivers nothing
};

// The simulated camera with faults injected on chosen attempts. An attempt
// is one next_frame with a timeout (the sequencer's drain uses 0 ms), so
// attempt n is pattern n until a retry shifts them.
class FaultyCamera final : public hal::Camera {
 public:
  FaultyCamera(std::unique_ptr<hal::Camera> inner, std::map<int, Inject> script) : inner_(std::move(inner)), script_(std::move(script)) {}

  const hal::CameraInfo& info() const override { return inner_->info(); }
  Status configure(const hal::CameraSettings& s) override { return inner_->configure(s); }
  Status start() override {
    ++starts;
    if (start_error) return *start_error;
    return inner_->start();
  }
  Status stop() override {
    running_stopped_ = true;
    return inner_->stop();
  }
  Status software_trigger() override { return inner_->software_trigger(); }
  hal::CameraStats stats() const override { return inner_->stats(); }

  Expected<hal::Frame> next_frame(std::chrono::milliseconds timeout) override {
    if (timeout.count() == 0) return inner_->next_frame(timeout);
    running_stopped_ = false;
    const int attempt = attempts++;
    auto it = script_.find(attempt);
    if (stopped_ || (it != script_.end() && it->second == Inject::kStop)) {
      stopped_ = true;
      std::this_thread::sleep_for(timeout);
      return Error{ErrorCode::kTimeout, "camera", "no frame within " + std::to_string(timeout.count()) + " ms"};
    }
    if (it != script_.end() && it->second == Inject::kLate) {
      std::this_thread::sleep_for(timeout);  // the real frame waits in the camera, as a late one does
      return Error{ErrorCode::kTimeout, "camera", "no frame within " + std::to_string(timeout.count()) + " ms"};
    }
    if (it != script_.end() && it->second == Inject::kStale && !last_.empty()) {
      // The previous frame again: its id and its timestamp are an older
      // trigger's. The real one is taken and dropped first: left in the
      // camera, it could be read out after the retry's pulse and pass for
      // that pulse's frame (a weakness of the sequencer's check, named in
      // the note), which is not what this case tests.
      (void)inner_->next_frame(timeout);
      return hal::Frame(last_info_, std::span<const std::byte>(last_.data(), last_.size()), [] {});
    }
    auto f = inner_->next_frame(timeout);
    if (!f.ok()) return f;
    if (it != script_.end() && it->second == Inject::kIncomplete)
      return Error{ErrorCode::kIo, "camera: frame " + std::to_string(f->info().frame_id), "incomplete: 37 packets missing"};
    last_info_ = f->info();
    last_.assign(f->bytes().begin(), f->bytes().end());
    return f;
  }

  bool stopped_by_sequencer() const { return running_stopped_; }
  int attempts = 0;
  int starts = 0;
  std::optional<Error> start_error;  // what start() returns instead of starting

 private:
  std::unique_ptr<hal::Camera> inner_;
  std::map<int, Inject> script_;
  bool stopped_ = false;
  bool running_stopped_ = false;
  hal::FrameInfo last_info_{};
  std::vector<std::byte> last_;
};

struct FaultRun {
  hal::Devices devices;  // owns the camera below
  std::variant<Capture, FaultError> result;
  FaultyCamera* camera = nullptr;
  bool panel_dark = false, vacuum_on = true, trigger_fires = true;
  std::size_t patterns = 0;
};

// A capture of the first 8 patterns of the built-in sequence, with the
// faults of `script` and `retries` per pattern; then the state it left.
FaultRun capture_with(std::map<int, Inject> script, int retries = 2, std::optional<Error> start_error = {}) {
  nlohmann::json hw = default_sim_hardware();
  hw["sim"]["vblank_hz"] = 240;
  hal::Devices d = must(hal::open_devices(hw), "open");
  auto faulty = std::make_unique<FaultyCamera>(std::move(d.camera), std::move(script));
  FaultRun run;
  run.camera = faulty.get();
  run.camera->start_error = std::move(start_error);
  d.camera = std::move(faulty);
  const hal::DisplayMode mode = d.display->mode();
  CapturePlan plan;
  const auto all = default_sequence(mode.width, mode.height).frames();
  plan.frames.assign(all.begin(), all.begin() + 8);
  plan.frame_timeout = 2000ms;  // long enough for a loaded machine (CTest runs tests two at a time); the late and silent cases wait it out
  plan.retries = retries;
  std::atomic<bool> cancel{false};
  run.patterns = plan.frames.size();
  run.result = capture(d, plan, cancel, nullptr);
  auto world = hal::sim::world_of(d);
  run.panel_dark = world->expose().panel == nullptr;
  run.vacuum_on = must(world->output("vacuum"), "vacuum");
  run.trigger_fires = d.trigger->fire().ok();
  run.devices = std::move(d);
  return run;
}

void expect_safe(const FaultRun& r) {
  EXPECT_TRUE(r.panel_dark) << "the panel is dark";
  EXPECT_FALSE(r.vacuum_on) << "the vacuum is off";
  EXPECT_FALSE(r.trigger_fires) << "the trigger is disarmed";
  EXPECT_TRUE(r.camera->stopped_by_sequencer()) << "the acquisition is stopped";
}

TEST(SequencerFaults, ALateFrameIsRetriedAfterTheAcquisitionRestarts) {
  const FaultRun r = capture_with({{3, Inject::kLate}});
  ASSERT_TRUE(std::holds_alternative<Capture>(r.result)) << std::get<FaultError>(r.result).message();
  const Capture& c = std::get<Capture>(r.result);
  EXPECT_EQ(c.retries_used, 1);
  EXPECT_EQ(c.resyncs, 1) << "a timeout restarts the acquisition, dropping the late frame";
  EXPECT_EQ(c.shown.size(), r.patterns);
  EXPECT_EQ(r.camera->starts, 2);
  expect_safe(r);
}

TEST(SequencerFaults, AnIncompleteFrameIsRetriedWithoutARestart) {
  const FaultRun r = capture_with({{0, Inject::kIncomplete}, {5, Inject::kIncomplete}});
  ASSERT_TRUE(std::holds_alternative<Capture>(r.result)) << std::get<FaultError>(r.result).message();
  const Capture& c = std::get<Capture>(r.result);
  EXPECT_EQ(c.retries_used, 2);
  EXPECT_EQ(c.resyncs, 0);
  EXPECT_EQ(r.camera->starts, 1);
  EXPECT_EQ(c.shown.size(), r.patterns);
  expect_safe(r);
}

TEST(SequencerFaults, AFrameOfAnotherPatternIsRefusedAndThePatternShotAgain) {
  const FaultRun r = capture_with({{4, Inject::kStale}});
  ASSERT_TRUE(std::holds_alternative<Capture>(r.result)) << std::get<FaultError>(r.result).message();
  const Capture& c = std::get<Capture>(r.result);
  EXPECT_EQ(c.retries_used, 1);
  EXPECT_EQ(c.resyncs, 0);
  EXPECT_EQ(c.shown.size(), r.patterns);
  // Each image is its own pattern's: none is the stale copy of the one before.
  for (std::size_t k = 1; k < c.images.size(); ++k) EXPECT_NE(c.images[k].data, c.images[k - 1].data) << "pattern " << k + 1;
  expect_safe(r);
}

TEST(SequencerFaults, RetriesExhaustedEndTheRunWithTheLastFaultsCode) {
  {
    SCOPED_TRACE("incomplete three times");
    const FaultRun r = capture_with({{2, Inject::kIncomplete}, {3, Inject::kIncomplete}, {4, Inject::kIncomplete}});
    ASSERT_TRUE(std::holds_alternative<FaultError>(r.result));
    const FaultError& e = std::get<FaultError>(r.result);
    EXPECT_EQ(e.fault, Fault::kFrameIncomplete);
    EXPECT_NE(e.message().find("incomplete"), std::string::npos) << e.message();
    EXPECT_EQ(r.camera->attempts, 5) << "two good patterns, then 1 + 2 retries";
    expect_safe(r);
  }
  {
    SCOPED_TRACE("a stale frame three times");
    const FaultRun r = capture_with({{1, Inject::kStale}, {2, Inject::kStale}, {3, Inject::kStale}});
    ASSERT_TRUE(std::holds_alternative<FaultError>(r.result));
    EXPECT_EQ(std::get<FaultError>(r.result).fault, Fault::kFrameMismatch);
    EXPECT_NE(std::get<FaultError>(r.result).message().find("does not belong to pattern 2"), std::string::npos)
        << std::get<FaultError>(r.result).message();
    expect_safe(r);
  }
}

TEST(SequencerFaults, ACameraThatStopsDeliveringEndsTheRunAsATimeoutAfterItsRetries) {
  const auto t0 = std::chrono::steady_clock::now();
  const FaultRun r = capture_with({{6, Inject::kStop}}, 1);
  const auto took = std::chrono::steady_clock::now() - t0;
  ASSERT_TRUE(std::holds_alternative<FaultError>(r.result));
  const FaultError& e = std::get<FaultError>(r.result);
  EXPECT_EQ(e.fault, Fault::kFrameTimeout);
  EXPECT_EQ(code(e.fault), 202);
  EXPECT_EQ(r.camera->attempts, 8) << "six good patterns, then 1 + 1 retry";
  EXPECT_EQ(r.camera->starts, 3) << "each timeout restarts the acquisition";
  EXPECT_LT(took, 10s) << "the run ends; it does not wait on a camera that is gone";
  expect_safe(r);
}

TEST(SequencerFaults, ACameraThatCannotStartNamesWhy) {
  // Under an address-space limit the simulated camera's thread could not
  // start (pmdd_faults saw it): that is memory, pmdd's 604 in every step,
  // not the hardware's 208.
  struct Case {
    Error error;
    Fault fault;
  };
  for (const Case& c : {Case{{ErrorCode::kInternal, "camera", "out of memory (Resource temporarily unavailable)"}, Fault::kOutOfMemory},
                        Case{{ErrorCode::kDeviceLost, "camera", "gone"}, Fault::kCameraLost},
                        Case{{ErrorCode::kIo, "camera", "stream refused"}, Fault::kHardwareUnavailable}}) {
    SCOPED_TRACE(c.error.message());
    const FaultRun r = capture_with({}, 2, c.error);
    ASSERT_TRUE(std::holds_alternative<FaultError>(r.result));
    const FaultError& e = std::get<FaultError>(r.result);
    EXPECT_EQ(e.fault, c.fault);
    EXPECT_NE(e.message().find(c.error.reason), std::string::npos) << e.message();
    EXPECT_EQ(r.camera->attempts, 0) << "no frame asked of a camera that did not start";
    EXPECT_TRUE(r.panel_dark);
    EXPECT_FALSE(r.trigger_fires) << "the trigger is disarmed";
  }
}

}  // namespace
}  // namespace pmd::controller
