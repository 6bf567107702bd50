// test_target_rig: the rig seen from a C++ test binary (run by
// pmd_add_target_test in the guest): its environment, a KMS dumb-buffer
// pattern read back pixel for pixel through the screendump handshake, and a
// gpio-sim pull read through libgpiod. Outside the rig every test skips.
#include <gpiod.h>
#include <gtest/gtest.h>
#include <xf86drm.h>
#include <xf86drmMode.h>

#include <cerrno>
#include <cstring>
#include <fcntl.h>
#include <fstream>
#include <string>
#include <sys/mman.h>
#include <unistd.h>

#include "target_rig.hpp"

namespace {

using pmd::target::env;

#define REQUIRE_RIG() \
  if (!pmd::target::in_rig()) GTEST_SKIP() << "not in the target rig (tests/target/run.sh)"

TEST(TargetRig, EnvironmentNamesTheGpioSimChip) {
  REQUIRE_RIG();
  EXPECT_EQ(env("PMD_GPIOSIM_LINES"), "16");
  EXPECT_EQ(env("PMD_GPIOSIM_LABEL"), "pmd-sim");
  EXPECT_EQ(access(env("PMD_GPIOSIM_CHIP").c_str(), R_OK | W_OK), 0) << env("PMD_GPIOSIM_CHIP");
  EXPECT_EQ(access((env("PMD_GPIOSIM_SYSFS") + "/sim_gpio15/pull").c_str(), W_OK), 0);
  EXPECT_FALSE(env("PMD_TARGET_SHARE").empty());
}

// The pixel drawn at (x, y): R, G and B each vary, so a channel swap shows.
std::uint32_t pattern(std::uint32_t x, std::uint32_t y) {
  return (x & 0xffU) << 16 | (y & 0xffU) << 8 | ((x ^ y) & 0xffU);
}

TEST(TargetRig, KmsPatternEqualsQemuScreendump) {
  REQUIRE_RIG();
  const int fd = open("/dev/dri/card0", O_RDWR | O_CLOEXEC);
  ASSERT_GE(fd, 0) << "/dev/dri/card0: " << std::strerror(errno);
  drmModeRes* res = drmModeGetResources(fd);
  ASSERT_NE(res, nullptr);
  drmModeConnector* conn = nullptr;
  for (int i = 0; i < res->count_connectors && conn == nullptr; ++i) {
    drmModeConnector* c = drmModeGetConnector(fd, res->connectors[i]);
    if (c != nullptr && c->connection == DRM_MODE_CONNECTED && c->count_modes > 0) {
      conn = c;
    } else {
      drmModeFreeConnector(c);
    }
  }
  ASSERT_NE(conn, nullptr) << "no connected connector";
  const drmModeModeInfo mode = conn->modes[0];
  const std::uint32_t crtc_id = res->crtcs[0];
  drmModeCrtc* saved = drmModeGetCrtc(fd, crtc_id);
  ASSERT_NE(saved, nullptr);

  drm_mode_create_dumb create{};
  create.width = mode.hdisplay;
  create.height = mode.vdisplay;
  create.bpp = 32;
  ASSERT_EQ(drmIoctl(fd, DRM_IOCTL_MODE_CREATE_DUMB, &create), 0) << std::strerror(errno);
  std::uint32_t fb = 0;
  ASSERT_EQ(drmModeAddFB(fd, create.width, create.height, 24, 32, create.pitch, create.handle, &fb), 0);
  drm_mode_map_dumb map{};
  map.handle = create.handle;
  ASSERT_EQ(drmIoctl(fd, DRM_IOCTL_MODE_MAP_DUMB, &map), 0);
  void* mem = mmap(nullptr, create.size, PROT_READ | PROT_WRITE, MAP_SHARED, fd,
                   static_cast<off_t>(map.offset));
  ASSERT_NE(mem, MAP_FAILED);
  auto* bytes = static_cast<std::uint8_t*>(mem);
  for (std::uint32_t y = 0; y < create.height; ++y) {
    auto* row = reinterpret_cast<std::uint32_t*>(bytes + y * create.pitch);
    for (std::uint32_t x = 0; x < create.width; ++x) row[x] = pattern(x, y);
  }
  std::uint32_t connector_id = conn->connector_id;
  drmModeModeInfo m = mode;
  ASSERT_EQ(drmModeSetCrtc(fd, crtc_id, fb, 0, 0, &connector_id, 1, &m), 0) << std::strerror(errno);

  const pmd::target::Screendump shot = pmd::target::screendump();
  ASSERT_TRUE(shot.ok()) << shot.error;
  ASSERT_EQ(shot.width, static_cast<int>(create.width));
  ASSERT_EQ(shot.height, static_cast<int>(create.height));
  long differing = 0;
  for (int y = 0; y < shot.height; ++y) {
    for (int x = 0; x < shot.width; ++x) {
      if (shot.at(x, y) != pattern(static_cast<std::uint32_t>(x), static_cast<std::uint32_t>(y))) ++differing;
    }
  }
  EXPECT_EQ(differing, 0) << "of " << shot.width * shot.height << " pixels";

  // What was on the display before (fbdev emulation's framebuffer) goes back.
  EXPECT_EQ(drmModeSetCrtc(fd, saved->crtc_id, saved->buffer_id, saved->x, saved->y, &connector_id, 1,
                           &saved->mode),
            0);
  drmModeFreeCrtc(saved);
  munmap(mem, create.size);
  drmModeRmFB(fd, fb);
  drm_mode_destroy_dumb destroy{};
  destroy.handle = create.handle;
  drmIoctl(fd, DRM_IOCTL_MODE_DESTROY_DUMB, &destroy);
  drmModeFreeConnector(conn);
  drmModeFreeResources(res);
  close(fd);
}

TEST(TargetRig, GpioSimPullReadsThroughLibgpiod) {
  REQUIRE_RIG();
  gpiod_chip* chip = gpiod_chip_open(env("PMD_GPIOSIM_CHIP").c_str());
  ASSERT_NE(chip, nullptr) << env("PMD_GPIOSIM_CHIP") << ": " << std::strerror(errno);
  EXPECT_EQ(gpiod_chip_num_lines(chip), 16U);
  gpiod_line* line = gpiod_chip_find_line(chip, "pmd2");
  ASSERT_NE(line, nullptr) << "no line named pmd2";
  EXPECT_EQ(gpiod_line_offset(line), 2U);
  ASSERT_EQ(gpiod_line_request_input(line, "test_target_rig"), 0) << std::strerror(errno);
  const std::string pull = env("PMD_GPIOSIM_SYSFS") + "/sim_gpio2/pull";
  for (const char* p : {"pull-up", "pull-down", "pull-up"}) {
    std::ofstream(pull) << p;
    EXPECT_EQ(gpiod_line_get_value(line), std::string(p) == "pull-up" ? 1 : 0) << p;
  }
  gpiod_line_release(line);
  gpiod_chip_close(chip);
}

}  // namespace
