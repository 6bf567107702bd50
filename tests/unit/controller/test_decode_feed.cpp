// DecodeFeed (frames straight from the camera's buffers,
// a strided view, no copy): a capture on the simulated tool whose Mono12
// frames are decoded in the camera's buffers gives the bits of a decode of
// their copies, holds at most buffers - 2 of the camera's buffers, and the
// camera never runs out of one.
#include <gtest/gtest.h>

#include <atomic>
#include <cstring>

#include "controller/controller.hpp"
#include "controller/decode_feed.hpp"
#include "controller/sequencer.hpp"
#include "hal/registry.hpp"
#include "must.hpp"

namespace pmd::controller {
namespace {

using test::must;

template <class T>
bool same_bytes(const Image<T>& a, const Image<T>& b) {
  return a.width == b.width && a.height == b.height && a.data.size() == b.data.size() &&
         std::memcmp(a.data.data(), b.data.data(), a.data.size() * sizeof(T)) == 0;
}

struct FeedRun {
  DecodeResult decoded, reference;
  std::size_t in_place = 0, copied = 0, peak_in_place = 0;
  hal::CameraStats camera;
};

// One capture of the built-in sequence; every frame also copied for the
// reference decode after the capture.
FeedRun capture_and_decode(int camera_buffers) {
  nlohmann::json hw = default_sim_hardware();
  hw["sim"]["vblank_hz"] = 240;
  hw["camera"]["buffers"] = camera_buffers;
  hal::Devices d = must(hal::open_devices(hw), "open");
  const hal::DisplayMode mode = d.display->mode();
  CapturePlan plan;
  plan.frames = default_sequence(mode.width, mode.height).frames();
  DecodeFeed feed(plan.frames, mode.width, mode.height, DecodeOptions{}, hal::BulkPriority{hal::BulkScheduling::kNice, 0}, camera_buffers);
  std::vector<Image<std::uint16_t>> copies(plan.frames.size());
  plan.on_frame = [&](std::size_t k, hal::Frame&& frame, int bit_depth) {
    copies[k] = must(hal::to_counts(frame), "copy");
    return feed.push(k, std::move(frame), bit_depth);
  };
  std::atomic<bool> cancel{false};
  auto captured = capture(d, plan, cancel, nullptr);
  if (!std::holds_alternative<Capture>(captured)) throw std::runtime_error(std::get<FaultError>(captured).message());
  const Capture& c = std::get<Capture>(captured);
  FeedRun r;
  r.decoded = must(feed.finish(), "decode during the capture");
  std::vector<CapturedFrame> frames;
  for (std::size_t k = 0; k < copies.size(); ++k) frames.push_back({c.shown[k], &copies[k]});
  r.reference = must(decode(frames, c.bit_depth, mode.width, mode.height), "decode of the copies");
  r.in_place = feed.frames_in_place();
  r.copied = feed.frames_copied();
  r.peak_in_place = feed.peak_in_place();
  r.camera = d.camera->stats();
  return r;
}

TEST(DecodeFeed, FramesDecodedInTheCameraBuffersGiveTheBitsOfTheirCopiesAndNeverStarveTheCamera) {
  for (int buffers : {8, 2}) {
    SCOPED_TRACE("camera buffers " + std::to_string(buffers));
    const FeedRun r = capture_and_decode(buffers);
    std::printf("%d buffers: %zu frames decoded in place, %zu copied, at most %zu buffers held; camera underruns %llu\n", buffers,
                r.in_place, r.copied, r.peak_in_place, static_cast<unsigned long long>(r.camera.underruns));
    EXPECT_EQ(r.in_place + r.copied, 48u);
    EXPECT_LE(r.peak_in_place, static_cast<std::size_t>(buffers - 2));
    if (buffers == 8) {
      EXPECT_GT(r.in_place, 0u) << "Mono12 frames are read in place";
    } else {
      EXPECT_EQ(r.in_place, 0u) << "the camera keeps its two buffers";
    }
    EXPECT_EQ(r.camera.underruns, 0u);
    EXPECT_TRUE(same_bytes(r.decoded.u, r.reference.u));
    EXPECT_TRUE(same_bytes(r.decoded.v, r.reference.v));
    EXPECT_TRUE(same_bytes(r.decoded.sigma_u, r.reference.sigma_u));
    EXPECT_TRUE(same_bytes(r.decoded.sigma_v, r.reference.sigma_v));
    EXPECT_TRUE(same_bytes(r.decoded.modulation, r.reference.modulation));
    EXPECT_TRUE(same_bytes(r.decoded.reject, r.reference.reject));
    EXPECT_GT(r.decoded.stats.valid, 0u);
  }
}

}  // namespace
}  // namespace pmd::controller
