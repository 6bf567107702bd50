// The drm backend against bochs-drm in the target rig: a modeset, 48
// patterns flipped with their events in order, one pattern read back pixel
// for pixel from QEMU's own screendump, the original CRTC restored, and a
// second client holding DRM master refused with the documented error.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <unistd.h>
#include <xf86drm.h>
#include <xf86drmMode.h>


#include <nlohmann/json.hpp>

#include "hal/registry.hpp"
#include "metrology/fringe/pattern.hpp"
#include "must.hpp"
#include "rig_env.hpp"
#include "target_rig.hpp"

namespace pmd::hal {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
using test::must;

const json kConfig = json{{"display", {{"backend", "drm"}, {"device", "/dev/dri/card0"}}}};

struct CrtcState {
  std::uint32_t crtc = 0, fb = 0;
  bool mode_valid = false;
  int width = 0, height = 0;
};

// The CRTC driving the first connected connector, read without becoming
// master for longer than this call.
CrtcState crtc_state() {
  CrtcState s;
  const int fd = ::open("/dev/dri/card0", O_RDWR | O_CLOEXEC);
  if (fd < 0) return s;
  drmModeRes* res = drmModeGetResources(fd);
  for (int i = 0; res != nullptr && i < res->count_crtcs && s.crtc == 0; ++i) {
    drmModeCrtc* c = drmModeGetCrtc(fd, res->crtcs[i]);
    if (c != nullptr && c->mode_valid) {
      s = {c->crtc_id, c->buffer_id, true, c->mode.hdisplay, c->mode.vdisplay};
    }
    drmModeFreeCrtc(c);
  }
  drmModeFreeResources(res);
  ::close(fd);
  return s;
}

TEST(TargetDrm, PatternsFlipInOrderAndTheScreenShowsThemExactly) {
  PMD_REQUIRE_TARGET_RIG();
  const CrtcState before = crtc_state();
  ASSERT_TRUE(before.mode_valid) << "fbcon should have set a mode at boot";
  {
    Devices d = must(open_devices(kConfig), "open");
    const DisplayMode m = d.display->mode();
    ASSERT_GT(m.width, 0);
    ASSERT_FALSE(d.display->outputs().empty());
    EXPECT_TRUE(d.display->outputs().front().connected);
    FringeSequence seq;
    seq.periods_u_px = {static_cast<double>(m.width) * 1.1, 96, 32};
    seq.periods_v_px = {static_cast<double>(m.height) * 1.1, 96, 32};
    const auto frames = seq.frames();
    ASSERT_EQ(frames.size(), 48u);
    std::uint64_t last_seq = 0;
    std::chrono::nanoseconds last_time{0};
    for (const auto& f : frames) {
      const auto img = pattern_image(f, m.width, m.height, 2.2);
      const Flip flip = must(d.display->show({img.data(), m.width, m.height, static_cast<std::size_t>(m.width)}, 2000ms), "show");
      EXPECT_EQ(flip.sequence, last_seq + 1);
      EXPECT_GE(flip.vblank, last_time);
      last_seq = flip.sequence;
      last_time = flip.vblank;
    }
    // One pattern with structure along both axes, read back from QEMU.
    std::vector<std::uint8_t> img(static_cast<std::size_t>(m.width) * static_cast<std::size_t>(m.height));
    for (int y = 0; y < m.height; ++y)
      for (int x = 0; x < m.width; ++x) img[static_cast<std::size_t>(y) * static_cast<std::size_t>(m.width) + static_cast<std::size_t>(x)] = static_cast<std::uint8_t>((x * 7 + y * 13) & 0xff);
    must(d.display->show({img.data(), m.width, m.height, static_cast<std::size_t>(m.width)}, 2000ms), "show");
    const target::Screendump dump = target::screendump();
    ASSERT_TRUE(dump.ok()) << dump.error;
    ASSERT_EQ(dump.width, m.width);
    ASSERT_EQ(dump.height, m.height);
    std::size_t wrong = 0;
    for (int y = 0; y < m.height; ++y)
      for (int x = 0; x < m.width; ++x)
        if (dump.at(x, y) != 0x010101u * img[static_cast<std::size_t>(y) * static_cast<std::size_t>(m.width) + static_cast<std::size_t>(x)]) ++wrong;
    EXPECT_EQ(wrong, 0u) << "pixels that differ from the pattern";
    // Read back from the scan-out (what a simulated camera on this panel
    // sees): the pattern, every pixel; after dark(), a dark panel.
    const PanelImage shown = must(d.display->scanned_out(), "scanned out");
    ASSERT_EQ(shown.width, m.width);
    ASSERT_EQ(shown.height, m.height);
    EXPECT_TRUE(shown.grey == img) << "the scan-out read back is the pattern shown";
    must(d.display->dark(2000ms), "dark");
    EXPECT_TRUE(must(d.display->scanned_out(), "scanned out dark").dark());
  }
  const CrtcState after = crtc_state();
  EXPECT_EQ(after.fb, before.fb) << "the original framebuffer is back";
  EXPECT_EQ(after.width, before.width);
  EXPECT_EQ(after.height, before.height);
}

TEST(TargetDrm, SecondClientHoldingMasterIsRefused) {
  PMD_REQUIRE_TARGET_RIG();
  const int holder = ::open("/dev/dri/card0", O_RDWR | O_CLOEXEC);  // first opener: master
  ASSERT_GE(holder, 0);
  ASSERT_TRUE(drmIsMaster(holder));
  const auto d = open_devices(kConfig);
  ::close(holder);
  ASSERT_FALSE(d.ok());
  EXPECT_EQ(d.error().code, ErrorCode::kBusy);
  EXPECT_EQ(d.error().field, "display /dev/dri/card0");
  EXPECT_NE(d.error().reason.find("another process holds DRM master"), std::string::npos) << d.error().reason;
}

TEST(TargetDrm, BadInputNamesTheDevice) {
  PMD_REQUIRE_TARGET_RIG();
  auto d = open_devices(json{{"display", {{"backend", "drm"}, {"device", "/dev/dri/card7"}}}});
  ASSERT_FALSE(d.ok());
  EXPECT_EQ(d.error().code, ErrorCode::kNotFound);
  d = open_devices(json{{"display", {{"backend", "drm"}, {"mode", "123x45"}}}});
  ASSERT_FALSE(d.ok());
  EXPECT_EQ(d.error().field, "hardware.display.mode");
  d = open_devices(json{{"display", {{"backend", "drm"}, {"connector", "HDMI-A-9"}}}});
  ASSERT_FALSE(d.ok());
  EXPECT_NE(d.error().reason.find("no connector HDMI-A-9"), std::string::npos) << d.error().reason;
}

}  // namespace
}  // namespace pmd::hal
