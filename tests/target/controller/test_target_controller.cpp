// pmdd's engine (controller::Controller, as pmdd.cpp builds it) on real
// backends in the target rig (tests/target/README.md): the drm display on
// bochs-drm, the gpiod trigger and stage I/O on gpio-sim, and the camera
// arv-fake-gv-camera-0.8 over the guest's loopback (GigE Vision, GVCP and
// GVSP through the kernel's UDP stack).
//
// The fake camera has no trigger input, so the test wires one: a bridge
// thread reads every level the kernel sets on the trigger line (the
// gpio_value tracepoint, the rig's way of seeing outputs) and, on each
// rising edge, sends the camera its TriggerSoftware command, which is what
// an opto-isolated Line0 does on a real camera. This is also why the
// controller runs in the test's process and not as the pmdd binary: the
// bridge talks to the camera through the controller's own connection (a
// GigE Vision camera takes commands from its one controlling application).
//
// The fake camera's frames are its own test pattern, not our fringes, so
// the measurement fails at processing (a 3xx fault). What is checked is
// everything before: the capture sequence completes with every frame
// matched to its pattern (one pulse on the line per pattern, frame ids in
// step, no retry), and a door opened mid-run aborts it with the hardware
// safe (screen dark in qemu's own screendump, trigger line idle, vacuum
// off).
#include <gtest/gtest.h>

#include <poll.h>
#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <thread>

#include <nlohmann/json.hpp>

#include "calibration_sample.hpp"
#include "controller/controller.hpp"
#include "dataset/calibration_file.hpp"
#include "hal/registry.hpp"
#include "must.hpp"
#include "process.hpp"
#include "rig_env.hpp"

namespace pmd::controller {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
using test::must;
using test::rig_env;
namespace fs = std::filesystem;

constexpr int kTriggerLine = 0, kVacuumLine = 2, kWaferLine = 4, kDoorLine = 5;
const std::string kTracing = "/sys/kernel/tracing";

std::string sim_line(int offset, const char* attr) {
  return rig_env("PMD_GPIOSIM_SYSFS") + "/sim_gpio" + std::to_string(offset) + "/" + attr;
}
int line_value(int offset) { return std::stoi(test::read_file_text(sim_line(offset, "value"))); }
void pull(int offset, bool up) { ASSERT_TRUE(test::write_file_text(sim_line(offset, "pull"), up ? "pull-up" : "pull-down")); }

// The trigger line's rising edges, each turned into the camera's
// TriggerSoftware command (see the top of the file).
class TriggerBridge {
 public:
  explicit TriggerBridge(hal::Camera& camera) : camera_(camera) {
    const int gpio = std::stoi(rig_env("PMD_GPIOSIM_BASE")) + kTriggerLine;
    key_ = "gpio_value: " + std::to_string(gpio) + " set ";
    EXPECT_TRUE(test::write_file_text(kTracing + "/events/gpio/gpio_value/filter", "gpio == " + std::to_string(gpio)));
    EXPECT_TRUE(test::write_file_text(kTracing + "/trace", ""));
    EXPECT_TRUE(test::write_file_text(kTracing + "/events/gpio/gpio_value/enable", "1"));
    fd_ = ::open((kTracing + "/trace_pipe").c_str(), O_RDONLY | O_NONBLOCK);
    EXPECT_GE(fd_, 0) << "trace_pipe";
    thread_ = std::thread([this] { run(); });
  }
  ~TriggerBridge() {
    stop_ = true;
    thread_.join();
    if (fd_ >= 0) ::close(fd_);
    (void)test::write_file_text(kTracing + "/events/gpio/gpio_value/enable", "0");
  }
  int rising_edges() const { return edges_; }
  int commands_failed() const { return failed_; }

 private:
  void run() {
    std::string pending;
    char buf[4096];
    while (!stop_) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 50) <= 0) continue;
      const ssize_t n = ::read(fd_, buf, sizeof buf);
      if (n <= 0) continue;
      pending.append(buf, static_cast<std::size_t>(n));
      for (std::size_t nl; (nl = pending.find('\n')) != std::string::npos; pending.erase(0, nl + 1)) {
        const std::string line = pending.substr(0, nl);
        const auto k = line.find(key_);
        if (k == std::string::npos || k + key_.size() >= line.size()) continue;
        const bool high = line[k + key_.size()] == '1';
        if (high && !level_) {
          ++edges_;
          if (!camera_.software_trigger().ok()) ++failed_;
        }
        level_ = high;
      }
    }
  }

  hal::Camera& camera_;
  std::string key_;
  int fd_ = -1;
  bool level_ = false;
  std::atomic<int> edges_{0}, failed_{0};
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

class RigController : public ::testing::Test {
 protected:
  void SetUp() override {
    PMD_REQUIRE_TARGET_RIG();
    ASSERT_EQ(std::system(PMD_IP " link set lo up"), 0);
    camera_ = std::make_unique<test::ChildProcess>(std::vector<std::string>{PMD_ARV_FAKE_GV_CAMERA, "-i", "127.0.0.1", "-s", kSerial});
    dir_ = fs::path("/tmp") / ("pmd_rig_controller_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    pull(kWaferLine, true);  // a wafer on the chuck
    pull(kDoorLine, false);  // door_closed is active low: pulled down = closed
    const json hw{
        {"display", {{"backend", "drm"}, {"device", "/dev/dri/card0"}}},
        {"camera", {{"backend", "aravis"}, {"id", kSerial}, {"pixel_format", "Mono8"}, {"buffers", 8},
                    {"roi", {0, 0, 256, 128}}, {"trigger", {{"source", "Software"}}}}},
        {"trigger", {{"backend", "gpiod"}, {"chip", rig_env("PMD_GPIOSIM_CHIP")}, {"line", "pmd" + std::to_string(kTriggerLine)},
                     {"width_us", 100}}},
        {"stage", {{"backend", "gpiod"}, {"chip", rig_env("PMD_GPIOSIM_CHIP")},
                   {"outputs", {{"vacuum", {{"line", "pmd" + std::to_string(kVacuumLine)}}}}},
                   {"inputs", {{"wafer_present", {{"line", "pmd" + std::to_string(kWaferLine)}}},
                               {"door_closed", {{"line", "pmd" + std::to_string(kDoorLine)}, {"active_low", true}}}}}}}};
    // A calibration for this camera and panel: the sample's geometry with
    // the fake sensor's size and the display's mode (the controller refuses
    // one for another camera or screen).
    const ImageSize sensor = sensor_size(hw);
    ASSERT_GT(sensor.width, 0);
    CalibrationFile cal = test::sample_calibration();
    cal.camera.width = sensor.width;
    cal.camera.height = sensor.height;
    cal.screen.width_px = 1280;  // the rig's bochs-display mode (tests/target/README.md)
    cal.screen.height_px = 800;
    must(write_calibration_file(dir_ / "calibration.json", cal), "calibration");
    ControllerConfig c;
    c.state_dir = dir_ / "state";
    c.hardware = hw;
    c.calibration = dir_ / "calibration.json";
    c.frame_retries = 2;
    c.frame_timeout = 5000ms;
    controller_ = must(Controller::create(c), "create");
    Recipe r = default_sim_recipe(300);
    r.name = "rig";
    r.steps = 3;  // 2 axes x the panel's periods x 3 steps
    r.exposure_us = 1000;
    must(controller_->store().put_recipe(r.name, recipe_to_json(r).dump()), "put recipe");
    bridge_ = std::make_unique<TriggerBridge>(*controller_->devices().camera);
  }
  void TearDown() override {
    bridge_.reset();
    controller_.reset();
    camera_.reset();
    fs::remove_all(dir_);
  }

  // The sensor of the fake camera, once discovery finds it (a broadcast:
  // the camera may take a moment to answer).
  static ImageSize sensor_size(const json& hw) {
    const json cam_only{{"camera", hw["camera"]}};
    for (int attempt = 0; attempt < 50; ++attempt) {
      auto d = hal::open_devices(cam_only);
      if (d.ok()) return d->camera->info().sensor;
      std::this_thread::sleep_for(200ms);
    }
    return {};
  }

  std::int64_t start() {
    StartRequest r;
    r.wafer_id = "RIG-1";
    r.recipe = "rig";
    r.kind = MeasurementKind::kSingle;
    const StartOutcome s = controller_->start(r);
    EXPECT_TRUE(s.ok()) << (s.ok() ? "" : s.error->message());
    return s.id;
  }

  // The screen as qemu shows it: true if every pixel is black.
  static bool screen_dark() {
    const target::Screendump d = target::screendump();
    EXPECT_TRUE(d.error.empty()) << d.error;
    if (!d.error.empty()) return false;
    for (unsigned char v : d.rgb)
      if (v != 0) return false;
    return true;
  }

  inline static const std::string kSerial = "PMDRIG";
  fs::path dir_;
  std::unique_ptr<test::ChildProcess> camera_;
  std::unique_ptr<Controller> controller_;
  std::unique_ptr<TriggerBridge> bridge_;
};

TEST_F(RigController, CaptureSequenceCompletesWithEveryFrameMatchedToItsPattern) {
  auto events = controller_->subscribe(4096);
  const std::int64_t id = start();
  const MeasurementRecord m = must(controller_->wait(id, 180000ms), "wait");
  int captured = 0, total = 0;
  while (auto e = events->next(0ms)) {
    if (e->type != Event::Type::kProgress || e->measurement_id != id || e->step.rfind("capture ", 0) != 0) continue;
    ++captured;
    total = std::stoi(e->step.substr(e->step.find('/') + 1));
    EXPECT_EQ(e->step, "capture " + std::to_string(captured) + "/" + std::to_string(total)) << "each pattern once, in order";
  }
  EXPECT_GT(total, 0);
  EXPECT_EQ(captured, total) << "the capture completed: " << m.error_code << " " << m.error_message;
  // One pulse per pattern: no retry fired the line again.
  EXPECT_EQ(bridge_->rising_edges(), total);
  EXPECT_EQ(bridge_->commands_failed(), 0);
  EXPECT_EQ(controller_->devices().trigger->count(), static_cast<std::uint64_t>(total));
  // The fake camera's own picture has no fringes: processing says so.
  EXPECT_EQ(m.state, RecordState::kFailed);
  EXPECT_GE(m.error_code, 300);
  EXPECT_LT(m.error_code, 400) << m.error_message;
  std::printf("rig capture: %d patterns, then %d: %s\n", total, m.error_code, m.error_message.c_str());
  // Safe after the run.
  EXPECT_TRUE(screen_dark());
  EXPECT_EQ(line_value(kTriggerLine), 0);
  EXPECT_EQ(line_value(kVacuumLine), 0);
}

TEST_F(RigController, DoorOpenedMidRunAbortsWithTheHardwareSafe) {
  auto events = controller_->subscribe(4096);
  const std::int64_t id = start();
  // Mid-run: after a few patterns, the vacuum on and the screen lit.
  for (int i = 0; i < 1200; ++i) {
    auto e = events->next(100ms);
    if (e && e->type == Event::Type::kProgress && e->step.rfind("capture 4/", 0) == 0) break;
  }
  EXPECT_EQ(line_value(kVacuumLine), 1) << "the vacuum holds the wafer during the capture";
  pull(kDoorLine, true);  // the door opens
  const MeasurementRecord m = must(controller_->wait(id, 60000ms), "wait");
  EXPECT_EQ(m.state, RecordState::kFailed);
  EXPECT_EQ(m.error_code, code(Fault::kInterlockOpenedMidRun)) << m.error_message;
  EXPECT_NE(m.error_message.find("door_closed"), std::string::npos) << m.error_message;
  EXPECT_TRUE(screen_dark());
  EXPECT_EQ(line_value(kTriggerLine), 0);
  EXPECT_EQ(line_value(kVacuumLine), 0);
  EXPECT_EQ(controller_->status().state, State::kError);
  // Door closed again: reset, and the tool takes the next wafer.
  pull(kDoorLine, false);
  must(controller_->reset_error(), "reset");
  EXPECT_EQ(controller_->status().state, State::kReady);
  std::printf("rig door: %d %s\n", m.error_code, m.error_message.c_str());
}

}  // namespace
}  // namespace pmd::controller
