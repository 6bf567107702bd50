// The simulated tool through the HAL: patterns on the sim display, a
// trigger pulse, and the sim camera's frame, which must be what
// firmware/sim renders for that pattern, bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "hal/registry.hpp"
#include "hal/sim/backend.hpp"
#include "hal/sim/world.hpp"
#include "must.hpp"
#include "sim/render.hpp"
#include "sim/scene.hpp"
#include "sim_test_util.hpp"

namespace pmd::hal {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
using test::must;

// A config whose sim world is `scene`, written where the config can name it.
class SimTool : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("pmd_hal_sim_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir_);
    scene_ = pmd::sim::testing::small_scene(300, 8);
    std::ofstream(dir_ / "scene.json") << pmd::sim::scene_to_json(scene_).dump();
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  json config(const std::string& trigger_source = "Line0") const {
    return json{{"sim", {{"scene", (dir_ / "scene.json").string()}, {"vblank_hz", 240}}},
                {"display", {{"backend", "sim"}}},
                {"camera", {{"backend", "sim"}, {"pixel_format", "Mono12"}, {"buffers", 4}, {"trigger", {{"source", trigger_source}}}}},
                {"trigger", {{"backend", trigger_source == "Software" ? "camera-software" : "sim"}}},
                {"stage", {{"backend", "sim"}}}};
  }

  std::filesystem::path dir_;
  pmd::sim::Scene scene_;
};

TEST_F(SimTool, CaptureSequenceIsBitIdenticalToTheSimulator) {
  Devices d = must(open_devices(config()), "open");
  const pmd::sim::RenderedSequence truth = must(pmd::sim::render(scene_), "reference render");
  const DisplayMode mode = d.display->mode();
  ASSERT_EQ(mode.width, scene_.screen.width_px);
  must(d.trigger->arm(), "arm");
  must(d.camera->start(), "start");
  const auto frames = scene_.sequence.frames();
  ASSERT_EQ(frames.size(), 48u);  // 3 periods x 2 axes x 8 steps
  std::uint64_t last_flip = 0;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    const auto codes = pattern_image(frames[k], mode.width, mode.height, scene_.render.precomp_gamma);
    const Flip flip = must(d.display->show({codes.data(), mode.width, mode.height, static_cast<std::size_t>(mode.width)}, 1000ms), "show");
    EXPECT_EQ(flip.sequence, last_flip + 1);
    last_flip = flip.sequence;
    must(d.trigger->fire(), "fire");
    Frame f = must(d.camera->next_frame(2000ms), "frame");
    EXPECT_EQ(f.info().frame_id, k);
    const Image<std::uint16_t> counts = must(to_counts(f), "unpack");
    ASSERT_EQ(counts.data, truth.images[k].data) << "frame " << k;
  }
  EXPECT_EQ(d.trigger->count(), 48u);
  EXPECT_EQ(d.camera->stats().delivered, 48u);
  EXPECT_EQ(d.camera->stats().underruns, 0u);
}

// A real camera exposes at its trigger, however late it delivers: the
// simulated one must too. Every pattern is replaced on the panel right
// after its pulse, before the camera has rendered anything, and each frame
// must still be its own pattern's, bit for bit (a loaded machine
// delayed the rendering past the next pattern, and a capture that decoded
// 6 % of its pixels came out done).
TEST_F(SimTool, AFrameShowsThePanelAsItWasAtItsTriggerHoweverLateItIsRendered) {
  Devices d = must(open_devices(config()), "open");
  const pmd::sim::RenderedSequence truth = must(pmd::sim::render(scene_), "reference render");
  const DisplayMode mode = d.display->mode();
  must(d.trigger->arm(), "arm");
  must(d.camera->start(), "start");
  const auto frames = scene_.sequence.frames();
  const std::size_t n = 4;  // the camera's pool
  {
    // Every core busy at normal priority: the camera's rendering (in the
    // idle class, as the simulated hardware's work is) waits until the
    // panel has moved on and gone dark.
    std::atomic<bool> stop{false};
    std::vector<std::thread> busy;
    for (unsigned c = 0; c < std::max(2u, std::thread::hardware_concurrency()); ++c)
      busy.emplace_back([&] {
        while (!stop) {
        }
      });
    for (std::size_t k = 0; k < n; ++k) {
      const auto codes = pattern_image(frames[k], mode.width, mode.height, scene_.render.precomp_gamma);
      must(d.display->show({codes.data(), mode.width, mode.height, static_cast<std::size_t>(mode.width)}, 1000ms), "show");
      must(d.trigger->fire(), "fire");
    }
    must(d.display->dark(1000ms), "dark");  // the last pattern gone too
    stop = true;
    for (auto& t : busy) t.join();
  }
  std::vector<Frame> got;
  for (std::size_t k = 0; k < n; ++k) got.push_back(must(d.camera->next_frame(5000ms), "frame"));
  for (std::size_t k = 0; k < n; ++k) {
    const Image<std::uint16_t> counts = must(to_counts(got[k]), "unpack");
    EXPECT_EQ(counts.data, truth.images[k].data) << "frame " << k << " is not the pattern shown at its trigger";
  }
}

TEST_F(SimTool, SoftwareTriggerFiresTheCamera) {
  Devices d = must(open_devices(config("Software")), "open");
  must(d.trigger->arm(), "arm");
  must(d.camera->start(), "start");
  for (int k = 0; k < 3; ++k) must(d.trigger->fire(), "fire");
  for (std::uint64_t k = 0; k < 3; ++k) EXPECT_EQ(must(d.camera->next_frame(2000ms), "frame").info().frame_id, k);
  EXPECT_EQ(d.trigger->count(), 3u);
  // No pulse, no frame.
  const auto none = d.camera->next_frame(50ms);
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.error().code, ErrorCode::kTimeout);
}

TEST_F(SimTool, HeldBuffersGiveUnderrunsAndAGapInFrameIds) {
  Devices d = must(open_devices(config()), "open");
  must(d.trigger->arm(), "arm");
  must(d.camera->start(), "start");
  std::vector<Frame> held;
  for (int k = 0; k < 4; ++k) {  // the pool holds 4
    must(d.trigger->fire(), "fire");
    held.push_back(must(d.camera->next_frame(2000ms), "frame"));
  }
  must(d.trigger->fire(), "fire");  // nowhere to put it
  EXPECT_FALSE(d.camera->next_frame(200ms).ok());
  EXPECT_EQ(d.camera->stats().underruns, 1u);
  held.clear();
  must(d.trigger->fire(), "fire");
  EXPECT_EQ(must(d.camera->next_frame(2000ms), "frame").info().frame_id, 5u);  // 4 was lost, and the id says so
}

TEST_F(SimTool, UnpluggedCameraIsDeviceLostNotAHang) {
  Devices d = must(open_devices(config()), "open");
  must(d.camera->start(), "start");
  auto world = sim::world_of(d);
  ASSERT_TRUE(world);
  std::thread pull([&] {
    std::this_thread::sleep_for(50ms);
    world->unplug_camera();
  });
  const auto t0 = std::chrono::steady_clock::now();
  const auto f = d.camera->next_frame(10000ms);
  pull.join();
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.error().code, ErrorCode::kDeviceLost);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 5000ms);
  EXPECT_EQ(d.camera->software_trigger().error().code, ErrorCode::kDeviceLost);
}

TEST_F(SimTool, StageFollowsTheInterlockPhysicsAndEndsSafe) {
  std::shared_ptr<sim::World> world;
  {
    Devices d = must(open_devices(config()), "open");
    world = sim::world_of(d);
    StageIo& io = *d.stage;
    EXPECT_FALSE(must(io.input("vacuum_ok"), "vacuum_ok"));
    must(io.set_output("vacuum", true), "vacuum on");
    EXPECT_TRUE(must(io.input("vacuum_ok"), "vacuum_ok"));
    must(io.set_output("lift_pins", true), "pins up");
    EXPECT_FALSE(must(io.input("vacuum_ok"), "vacuum_ok"));  // the wafer is lifted off the chuck
    must(io.set_output("lift_pins", false), "pins down");
    world->set_wafer_present(false);
    EXPECT_FALSE(must(io.input("vacuum_ok"), "vacuum_ok"));
    // An edge wait that times out, and one that an operator satisfies.
    const Status late = io.wait_input("wafer_present", true, 30ms);
    ASSERT_FALSE(late.ok());
    EXPECT_EQ(late.error().code, ErrorCode::kTimeout);
    EXPECT_EQ(late.error().field, "stage sim: wafer_present");
    std::thread robot([&] {
      std::this_thread::sleep_for(30ms);
      world->set_wafer_present(true);
    });
    EXPECT_TRUE(io.wait_input("wafer_present", true, 5000ms).ok());
    robot.join();
    EXPECT_EQ(io.input("door").error().code, ErrorCode::kNotFound);
    EXPECT_EQ(io.set_output("door", true).error().code, ErrorCode::kNotFound);
    EXPECT_TRUE(must(io.output("vacuum"), "vacuum"));
  }
  // Closing the devices applied the safe state.
  EXPECT_FALSE(*world->output("vacuum"));
  EXPECT_FALSE(*world->output("lift_pins"));
}

// A display that keeps what it shows and gives it back as its scan-out,
// as the drm backend reads its CRTC's framebuffer: the simulated camera on
// a "real" panel (docs/hardware.md "A simulated camera on a real panel").
class ReadbackDisplay final : public Display {
 public:
  ReadbackDisplay(int width, int height) {
    mode_.width = width;
    mode_.height = height;
    mode_.refresh_hz = 60;
    mode_.name = std::to_string(width) + "x" + std::to_string(height);
  }
  std::vector<DisplayOutput> outputs() const override { return {DisplayOutput{"READBACK-1", true, {mode_}}}; }
  DisplayMode mode() const override { return mode_; }
  Expected<Flip> show(const GreyView& p, std::chrono::milliseconds) override {
    std::lock_guard lock(mu_);
    shown_.assign(p.data, p.data + static_cast<std::size_t>(p.width) * static_cast<std::size_t>(p.height));
    return Flip{++flips_, std::chrono::steady_clock::now().time_since_epoch()};
  }
  Status dark(std::chrono::milliseconds) override {
    std::lock_guard lock(mu_);
    shown_.clear();
    return Status::Ok();
  }
  Status restore() override { return dark({}); }
  Expected<PanelImage> scanned_out() const override {
    std::lock_guard lock(mu_);
    ++reads_;
    return PanelImage{mode_.width, mode_.height, shown_};
  }
  int reads() const {
    std::lock_guard lock(mu_);
    return reads_;
  }

 private:
  DisplayMode mode_;
  mutable std::mutex mu_;
  std::vector<std::uint8_t> shown_;
  std::uint64_t flips_ = 0;
  mutable int reads_ = 0;
};

Backends with_readback_display(int width, int height) {
  Backends b = builtin_backends();
  b.displays["readback"] = [=](const json&, const std::string&, OpenContext&) -> Expected<std::unique_ptr<Display>> {
    return std::unique_ptr<Display>(std::make_unique<ReadbackDisplay>(width, height));
  };
  return b;
}

// With "panel": "display" the camera renders what the display reads back
// at the pulse: the same frames, bit for bit, as with the sim display.
TEST_F(SimTool, ACameraOnAPanelItReadsBackSeesWhatTheSimDisplayWouldShow) {
  const pmd::sim::RenderedSequence truth = must(pmd::sim::render(scene_), "reference render");
  json c = config();
  c["display"] = {{"backend", "readback"}};
  c["camera"]["panel"] = "display";
  const Backends b = with_readback_display(scene_.screen.width_px, scene_.screen.height_px);
  Devices d = must(open_devices(c, "hardware", b), "open");
  must(d.trigger->arm(), "arm");
  must(d.camera->start(), "start");
  const auto frames = scene_.sequence.frames();
  const DisplayMode mode = d.display->mode();
  for (std::size_t k = 0; k < 3; ++k) {
    const auto codes = pattern_image(frames[k], mode.width, mode.height, scene_.render.precomp_gamma);
    must(d.display->show({codes.data(), mode.width, mode.height, static_cast<std::size_t>(mode.width)}, 1000ms), "show");
    must(d.trigger->fire(), "fire");
    const Image<std::uint16_t> counts = must(to_counts(must(d.camera->next_frame(5000ms), "frame")), "unpack");
    EXPECT_EQ(counts.data, truth.images[k].data) << "frame " << k;
  }
  EXPECT_EQ(dynamic_cast<const ReadbackDisplay&>(*d.display).reads(), 1 + 3) << "once at open (the check), then once per pulse";
}

TEST_F(SimTool, ACameraOnARealPanelIsRefusedByItsFieldWhenItCannotBeOne) {
  const Backends b = with_readback_display(scene_.screen.width_px, scene_.screen.height_px);
  auto refused = [&](json c) {
    auto d = open_devices(c, "hardware", b);
    EXPECT_FALSE(d.ok());
    return d.ok() ? Error{} : d.error();
  };
  json c = config();
  c["camera"]["panel"] = "display";
  Error e = refused(c);  // the sim display cannot be read back
  EXPECT_EQ(e.field, "hardware.camera.panel");
  EXPECT_NE(e.reason.find("cannot be read back"), std::string::npos) << e.message();
  json no_display = c;
  no_display.erase("display");
  e = refused(no_display);
  EXPECT_EQ(e.field, "hardware.camera.panel");
  EXPECT_NE(e.reason.find("needs a display"), std::string::npos) << e.message();
  json other = c;
  other["camera"]["panel"] = "lcd";
  EXPECT_EQ(refused(other).field, "hardware.camera.panel");
  const Backends small = with_readback_display(640, 480);
  c["display"] = {{"backend", "readback"}};
  auto d = open_devices(c, "hardware", small);
  ASSERT_FALSE(d.ok());
  EXPECT_EQ(d.error().field, "hardware.camera.panel");
  EXPECT_NE(d.error().reason.find("is not the simulated panel's"), std::string::npos) << d.error().message();
  json gpio = config();
  gpio["camera"]["line0_gpio"] = -3;
  EXPECT_EQ(refused(gpio).field, "hardware.camera.line0_gpio");
  // A tracefs that is not there: the camera opens, and its start says why.
  gpio["camera"]["line0_gpio"] = 7;
  gpio["camera"]["tracefs"] = (dir_ / "no-tracefs").string();
  Devices t = must(open_devices(gpio, "hardware", b), "open with a Line0 GPIO");
  const Status s = t.camera->start();
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().code, ErrorCode::kNotFound) << s.error().message();
  EXPECT_NE(s.error().message().find("tracing instance"), std::string::npos) << s.error().message();
}

TEST_F(SimTool, BadInputToTheDevices) {
  Devices d = must(open_devices(config()), "open");
  const std::vector<std::uint8_t> small(16, 0);
  const auto shown = d.display->show({small.data(), 4, 4, 4}, 100ms);
  ASSERT_FALSE(shown.ok());
  EXPECT_EQ(shown.error().field, "pattern");
  EXPECT_EQ(d.trigger->fire().error().code, ErrorCode::kInvalidArgument);  // not armed
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono10p;
  EXPECT_EQ(d.camera->configure(s).error().field, "camera sim: PixelFormat");
  s.pixel_format = PixelFormat::kMono8;
  s.trigger.source = "Line7";
  EXPECT_EQ(d.camera->configure(s).error().field, "camera sim: TriggerSource");
  auto missing_scene = config();
  missing_scene["sim"]["scene"] = (dir_ / "nope.json").string();
  auto e = open_devices(missing_scene);
  ASSERT_FALSE(e.ok());
  EXPECT_NE(e.error().message().find("nope.json"), std::string::npos) << e.error().message();
}

}  // namespace
}  // namespace pmd::hal
