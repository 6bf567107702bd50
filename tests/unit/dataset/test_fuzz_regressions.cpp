// Inputs the fuzz targets (tests/fuzz) found to fail, kept as unit tests.
#include <gtest/gtest.h>

#include "dataset/calibration_file.hpp"

namespace pmd {
namespace {

using nlohmann::json;

json bare_camera_file() {
  return {{"format", kCameraFileFormat}, {"width", 1920}, {"height", 1200},
          {"K", {800, 0, 959.5, 0, 800, 599.5, 0, 0, 1}}, {"dist", {0, 0, 0, 0, 0}}, {"rms_px", 0.1},
          {"std", {{"fx", 0}, {"fy", 0}, {"cx", 0}, {"cy", 0}, {"k1", 0}, {"k2", 0}, {"p1", 0}, {"p2", 0}, {"k3", 0}}}};
}

// fuzz_camera_json: a camera.json without "created" (optional) was written
// back with "created": "", which the reader refuses.
TEST(FuzzRegressions, CameraFileWithoutCreatedReadsBack) {
  const auto c = camera_file_from_json(bare_camera_file(), "camera.json");
  ASSERT_TRUE(c.ok()) << c.error().message();
  const auto back = camera_file_from_json(camera_file_to_json(*c), "camera.json");
  EXPECT_TRUE(back.ok()) << back.error().message();
}

// The same run showed the file named twice in a bad "created".
TEST(FuzzRegressions, BadCreatedNamesTheFileOnce) {
  json j = bare_camera_file();
  j["created"] = "";
  const auto c = camera_file_from_json(j, "camera.json");
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().field, "camera.json: created");
}

}  // namespace
}  // namespace pmd
