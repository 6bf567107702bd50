// The aravis backend against Aravis's own fake cameras: the in-process
// "Fake" interface (free-running; pixel formats, buffers, bad features) and
// arv-fake-gv-camera-0.8 over loopback, a real GigE Vision peer started
// here (software trigger, packet loss with resend, a camera killed
// mid-stream).
#include <gtest/gtest.h>

#include <csignal>
#include <thread>

#include <nlohmann/json.hpp>

#include "hal/config.hpp"
#include "hal/registry.hpp"
#include "must.hpp"
#include "process.hpp"

namespace pmd::hal {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
using test::must;

json fake_camera(const std::string& format = "Mono16") {
  return json{{"camera", {{"backend", "aravis"}, {"id", "Fake_1"}, {"interfaces", {"Fake"}}, {"pixel_format", format},
                          {"exposure_us", 1000}, {"buffers", 4}, {"roi", {0, 0, 64, 48}}, {"trigger", {{"enabled", false}}}}}};
}

TEST(AravisFake, FreeRunningFramesInTheFormatsItOffers) {
  Devices d = must(open_devices(fake_camera()), "open");
  Camera& cam = *d.camera;
  EXPECT_EQ(cam.info().id, "Fake_1");
  const auto& f = cam.info().formats;
  EXPECT_NE(std::find(f.begin(), f.end(), PixelFormat::kMono8), f.end());
  EXPECT_NE(std::find(f.begin(), f.end(), PixelFormat::kMono16), f.end());
  for (const char* format : {"Mono8", "Mono16"}) {
    SCOPED_TRACE(format);
    CameraSettings s = must(parse_camera_settings(fake_camera(format)["camera"], "c"), "settings");
    must(cam.configure(s), "configure");
    must(cam.start(), "start");
    std::uint64_t last_id = 0, last_ts = 0;
    for (int k = 0; k < 5; ++k) {
      Frame fr = must(cam.next_frame(3000ms), "frame");
      EXPECT_EQ(fr.info().width, 64);
      EXPECT_EQ(fr.info().height, 48);
      EXPECT_EQ(fr.info().format, *parse_pixel_format(format, "f"));
      if (k > 0) {
        EXPECT_GT(fr.info().frame_id, last_id);
        EXPECT_GT(fr.info().device_timestamp_ns, last_ts);
      }
      last_id = fr.info().frame_id;
      last_ts = fr.info().device_timestamp_ns;
      const Image<std::uint16_t> counts = must(to_counts(fr), "to_counts");
      // Aravis's own buffers: a Mono16 frame reads in place, as its copy.
      const auto in_place = counts_view(fr);
      EXPECT_EQ(in_place.has_value(), std::string(format) == "Mono16");
      if (in_place) {
        for (int y = 0; y < counts.height; ++y)
          for (int x = 0; x < counts.width; ++x) ASSERT_EQ((*in_place)(x, y), counts(x, y));
      }
    }
    must(cam.stop(), "stop");
  }
}

TEST(AravisFake, HeldBuffersAreUnderrunsAndFramesResumeWhenReturned) {
  Devices d = must(open_devices(fake_camera()), "open");
  Camera& cam = *d.camera;
  must(cam.start(), "start");
  std::vector<Frame> held;
  for (int k = 0; k < 4; ++k) held.push_back(must(cam.next_frame(3000ms), "frame"));
  const auto none = cam.next_frame(300ms);  // every buffer is held: nowhere to put a frame
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.error().code, ErrorCode::kTimeout);
  EXPECT_GT(cam.stats().underruns, 0u);
  held.clear();
  EXPECT_TRUE(cam.next_frame(3000ms).ok());
}

TEST(AravisFake, WhatTheCameraLacksIsNamedByFeature) {
  Devices d = must(open_devices(fake_camera()), "open");
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono12Packed;
  Status st = d.camera->configure(s);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.error().field, "camera Fake_1: PixelFormat");
  s.pixel_format = PixelFormat::kMono8;
  s.trigger.source = "Line5";
  st = d.camera->configure(s);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.error().field, "camera Fake_1: TriggerSource") << st.error().message();
  s.trigger.source = "Line0";
  s.roi = Roi{0, 0, 100000, 10};
  EXPECT_FALSE(d.camera->configure(s).ok());
}

TEST(AravisFake, CameraThatIsNotThereIsNotFound) {
  json c = fake_camera();
  c["camera"]["id"] = "NO-SUCH-CAMERA";
  const auto d = open_devices(c);
  ASSERT_FALSE(d.ok());
  EXPECT_EQ(d.error().code, ErrorCode::kNotFound);
  EXPECT_EQ(d.error().field, "hardware.camera.id");
  EXPECT_NE(d.error().reason.find("no camera \"NO-SUCH-CAMERA\""), std::string::npos) << d.error().reason;
}

// arv-fake-gv-camera-0.8 on 127.0.0.1 (GVCP port 3956: one at a time, so
// these tests hold a CTest resource lock).
class AravisGigE : public ::testing::Test {
 protected:
  void start_camera(const std::vector<std::string>& extra = {}) {
    std::vector<std::string> argv{PMD_ARV_FAKE_GV_CAMERA, "-i", "127.0.0.1", "-s", serial_};
    argv.insert(argv.end(), extra.begin(), extra.end());
    camera_ = std::make_unique<test::ChildProcess>(argv);
    std::this_thread::sleep_for(300ms);  // UDP: nothing to poll; discovery below retries anyway
  }
  json config(int width = 256, int height = 128) const {
    return json{{"camera", {{"backend", "aravis"}, {"id", serial_}, {"pixel_format", "Mono16"}, {"buffers", 8},
                            {"roi", {0, 0, width, height}}, {"trigger", {{"source", "Software"}}}}},
                {"trigger", {{"backend", "camera-software"}}}};
  }
  Devices open(const json& c) {
    // Discovery is a broadcast; give the fake camera a moment to answer.
    for (int attempt = 0;; ++attempt) {
      auto d = open_devices(c);
      if (d.ok() || attempt == 20) return must(std::move(d), "open");
      std::this_thread::sleep_for(200ms);
    }
  }

  std::string serial_ = "PMD" + std::to_string(::getpid() % 100000);
  std::unique_ptr<test::ChildProcess> camera_;
};

TEST_F(AravisGigE, SoftwareTriggeredFramesAreCountedExactly) {
  start_camera();
  Devices d = open(config());
  EXPECT_EQ(d.camera->info().serial, serial_);
  must(d.trigger->arm(), "arm");
  must(d.camera->start(), "start");
  std::uint64_t last_id = 0, last_ts = 0;
  const int n = 20;
  for (int k = 0; k < n; ++k) {
    must(d.trigger->fire(), "fire");
    Frame f = must(d.camera->next_frame(3000ms), "frame " + std::to_string(k));
    if (k > 0) {
      EXPECT_EQ(f.info().frame_id, last_id + 1);
      EXPECT_GT(f.info().device_timestamp_ns, last_ts);
    }
    last_id = f.info().frame_id;
    last_ts = f.info().device_timestamp_ns;
  }
  // No trigger, no frame.
  const auto extra = d.camera->next_frame(500ms);
  ASSERT_FALSE(extra.ok());
  EXPECT_EQ(extra.error().code, ErrorCode::kTimeout);
  EXPECT_EQ(d.trigger->count(), static_cast<std::uint64_t>(n));
  EXPECT_EQ(d.camera->stats().delivered, static_cast<std::uint64_t>(n));
  EXPECT_EQ(d.camera->stats().incomplete, 0u);
}

// With 1 % of the stream's packets dropped (-r 10) the backend asks for
// each lost packet again. arv-fake-gv-camera (0.8.26, and Aravis's main
// branch) ignores the resend command (arvgvfakecamera.c has no handler for
// it), so a frame that lost a packet stays incomplete: it must be reported
// as such, never passed on as data, and every frame passed on is whole.
TEST_F(AravisGigE, LostPacketsAreAskedForAndIncompleteFramesNeverPassedOn) {
  start_camera({"-r", "10"});
  json c = config(256, 128);  // 51 packets a frame: about 40 % of frames lose one
  c["camera"]["frame_retention_ms"] = 200;
  Devices d = open(c);
  must(d.trigger->arm(), "arm");
  must(d.camera->start(), "start");
  const int n = 20;
  int whole = 0, incomplete = 0;
  for (int k = 0; k < n; ++k) {
    must(d.trigger->fire(), "fire");
    auto f = d.camera->next_frame(5000ms);
    if (f.ok()) {
      ++whole;
      EXPECT_EQ(f->bytes().size(), 256u * 128u * 2u);
    } else {
      ++incomplete;
      EXPECT_EQ(f.error().code, ErrorCode::kIo) << f.error().message();
      EXPECT_NE(f.error().reason.find("incomplete"), std::string::npos) << f.error().message();
    }
  }
  const CameraStats s = d.camera->stats();
  EXPECT_EQ(whole + incomplete, n);
  EXPECT_EQ(s.delivered, static_cast<std::uint64_t>(whole));
  EXPECT_EQ(s.incomplete, static_cast<std::uint64_t>(incomplete));
  EXPECT_GT(s.resend_requests, 0u);  // the backend asked for the lost packets
  EXPECT_GT(s.missing, 0u);
  EXPECT_GT(incomplete, 0);  // the loss happened (P(no loss in 20 x 51 packets at 1 %) < 1e-4)
}

TEST_F(AravisGigE, CameraKilledMidStreamIsDeviceLost) {
  start_camera();
  Devices d = open(config());
  must(d.trigger->arm(), "arm");
  must(d.camera->start(), "start");
  must(d.trigger->fire(), "fire");
  must(d.camera->next_frame(3000ms), "first frame");
  camera_->stop();  // SIGKILL
  const auto t0 = std::chrono::steady_clock::now();
  Error e;
  for (int k = 0; k < 10; ++k) {
    (void)d.trigger->fire();
    const auto f = d.camera->next_frame(500ms);
    if (!f.ok() && f.error().code == ErrorCode::kDeviceLost) {
      e = f.error();
      break;
    }
  }
  EXPECT_EQ(e.code, ErrorCode::kDeviceLost);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 30s);
  EXPECT_EQ(d.camera->next_frame(100ms).error().code, ErrorCode::kDeviceLost);  // and stays lost
}

}  // namespace
}  // namespace pmd::hal
