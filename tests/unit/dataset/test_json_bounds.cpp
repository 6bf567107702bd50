// Every size read from a JSON file is bounded before it is used, and each
// refusal names the field and why (metrology/core/limits.hpp).
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>

#include <gtest/gtest.h>

#include "alloc_probe.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/dataset.hpp"
#include "json/json_fields.hpp"
#include "metrology/core/limits.hpp"
#include "sim/scene.hpp"

namespace pmd {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;

// A valid measurement dataset: 64 x 48 camera, 640 x 360 panel, one
// period per axis of 3 steps.
json base_dataset() {
  json frames = json::array();
  for (const char* axis : {"u", "v"})
    for (int n = 0; n < 3; ++n)
      frames.push_back({{"file", std::string("frames/") + axis + std::to_string(n) + ".png"},
                        {"axis", axis},
                        {"period_px", std::string(axis) == "u" ? 680.0 : 400.0},
                        {"step", n},
                        {"steps", 3}});
  return {{"format", "pmd-dataset/1"},
          {"camera",
           {{"width", 64}, {"height", 48}, {"bit_depth", 12}, {"K", {800, 0, 31.5, 0, 800, 23.5, 0, 0, 1}},
            {"dist", {0, 0, 0, 0, 0}}, {"R_wc", {1, 0, 0, 0, -1, 0, 0, 0, -1}}, {"t_wc_mm", {0, 0, 700}}}},
          {"screen",
           {{"width_px", 640}, {"height_px", 360}, {"pitch_mm", {0.25, 0.25}}, {"R_sc", {1, 0, 0, 0, 1, 0, 0, 0, 1}},
            {"t_sc_mm", {-100, -60, 400}}}},
          {"wafer", {{"diameter_mm", 150.0}}},
          {"frames", frames}};
}

// The error of dataset_from_json after `change`; fails the test if the
// dataset is accepted.
Error refusal(const std::function<void(json&)>& change) {
  json j = base_dataset();
  change(j);
  const auto r = dataset_from_json(j);
  if (r.ok()) {
    ADD_FAILURE() << "accepted";
    return {};
  }
  return r.error();
}

bool says(const Error& e, const std::string& what) { return e.reason.find(what) != std::string::npos; }

TEST(DatasetBounds, BaseDatasetIsAccepted) {
  const auto r = dataset_from_json(base_dataset());
  ASSERT_TRUE(r.ok()) << r.error().message();
}

TEST(DatasetBounds, CameraSizeIsBounded) {
  // 2^31 - 1 does not fit our integers at all.
  Error e = refusal([](json& j) { j["camera"]["width"] = 2147483647; });
  EXPECT_EQ(e.field, "camera.width");
  // One side above 32768 px.
  e = refusal([](json& j) { j["camera"]["width"] = limits::kMaxImageSidePx + 1; });
  EXPECT_EQ(e.field, "camera.width");
  EXPECT_TRUE(says(e, "outside 1..32768 px")) << e.reason;
  // Both sides allowed, but 30000 x 30000 = 9e8 px is above 2^28 px.
  e = refusal([](json& j) { j["camera"]["width"] = j["camera"]["height"] = 30000; });
  EXPECT_EQ(e.field, "camera.height");
  EXPECT_TRUE(says(e, "900000000 px is above the limit of 268435456 px")) << e.reason;
  // At the limit: accepted (the check is on the size, not on the frames).
  json j = base_dataset();
  j["camera"]["width"] = 16384;
  j["camera"]["height"] = 16384;
  EXPECT_TRUE(dataset_from_json(j).ok());
}

TEST(DatasetBounds, ScreenSizeIsBounded) {
  const Error e = refusal([](json& j) { j["screen"]["height_px"] = 40000; });
  EXPECT_EQ(e.field, "screen.height_px");
  EXPECT_TRUE(says(e, "outside 1..32768 px")) << e.reason;
}

TEST(DatasetBounds, StepsAreBounded) {
  const Error e = refusal([](json& j) {
    for (json& f : j["frames"]) f["steps"] = 1000000000;
  });
  EXPECT_EQ(e.field, "frames[0].steps");
  EXPECT_TRUE(says(e, "above the limit of 64")) << e.reason;
  json j = base_dataset();
  for (json& f : j["frames"]) f["steps"] = limits::kMaxSteps;
  EXPECT_TRUE(dataset_from_json(j).ok());
}

TEST(DatasetBounds, PeriodsAreBounded) {
  Error e = refusal([](json& j) { j["frames"][1]["period_px"] = 1e300; });
  EXPECT_EQ(e.field, "frames[1].period_px");
  EXPECT_TRUE(says(e, "outside 2..1.04858e+06 px")) << e.reason;
  e = refusal([](json& j) { j["frames"][1]["period_px"] = 1.5; });
  EXPECT_EQ(e.field, "frames[1].period_px");
}

TEST(DatasetBounds, FrameCountIsBounded) {
  Error e = refusal([](json& j) {
    json many = json::array();
    for (std::size_t i = 0; i <= limits::kMaxFrames; ++i) many.push_back(j["frames"][i % 6]);
    j["frames"] = many;
  });
  EXPECT_EQ(e.field, "frames");
  EXPECT_TRUE(says(e, "1025 frames is above the limit of 1024")) << e.reason;
  // 1024 frames of 4096 x 2048 px are 2^33 samples (16 GiB), above 2^32.
  e = refusal([](json& j) {
    j["camera"]["width"] = 4096;
    j["camera"]["height"] = 2048;
    json many = json::array();
    for (std::size_t i = 0; i < limits::kMaxFrames; ++i) many.push_back(j["frames"][i % 6]);
    j["frames"] = many;
  });
  EXPECT_EQ(e.field, "frames");
  EXPECT_TRUE(says(e, "8589934592 samples, above the limit of 4294967296")) << e.reason;
}

TEST(DatasetBounds, WaferDiameterIsBounded) {
  const Error e = refusal([](json& j) { j["wafer"]["diameter_mm"] = 1e9; });
  EXPECT_EQ(e.field, "wafer.diameter_mm");
}

TEST(JsonBounds, NestingIsBounded) {
  const auto nested = [](int depth) { return std::string(static_cast<std::size_t>(depth), '[') + std::string(static_cast<std::size_t>(depth), ']'); };
  EXPECT_TRUE(jf::parse_json_text(nested(limits::kMaxJsonDepth), "t.json").ok());
  const auto r = jf::parse_json_text(nested(limits::kMaxJsonDepth + 1), "t.json");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "t.json");
  EXPECT_TRUE(says(r.error(), "deeper than 100 levels")) << r.error().reason;
  // Brackets inside strings are text, not nesting.
  EXPECT_TRUE(jf::parse_json_text("{\"a\": \"" + std::string(500, '[') + "\\\"[\"}", "t.json").ok());
}

TEST(JsonBounds, FileSizeIsCheckedBeforeReading) {
  const fs::path p = fs::temp_directory_path() / "pmd_json_bounds_big.json";
  std::ofstream(p) << "{}";
  // Sparse: the size is there, the bytes are never written or read.
  fs::resize_file(p, limits::kMaxJsonBytes + 1);
  test::AllocProbe probe;
  const auto r = jf::read_json_file(p);
  const std::size_t largest = probe.largest();
  fs::remove(p);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, p.string());
  EXPECT_TRUE(says(r.error(), "above the limit of 67108864 bytes")) << r.error().reason;
  EXPECT_LT(largest, std::size_t{1} << 20);
}

TEST(CalibrationBounds, CameraFileSizeIsBounded) {
  const json j{{"format", kCameraFileFormat}, {"width", 40000}, {"height", 1200},
               {"K", {800, 0, 959.5, 0, 800, 599.5, 0, 0, 1}}, {"dist", {0, 0, 0, 0, 0}}, {"rms_px", 0.1},
               {"std", {{"fx", 0}, {"fy", 0}, {"cx", 0}, {"cy", 0}, {"k1", 0}, {"k2", 0}, {"p1", 0}, {"p2", 0}, {"k3", 0}}}};
  const auto r = camera_file_from_json(j, "camera.json");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "camera.json: width");
  EXPECT_TRUE(says(r.error(), "outside 1..32768 px")) << r.error().reason;
}

TEST(SceneBounds, MapSurfaceIsBoundedBeforeItsValuesAreRead) {
  // 100000 x 100000 nodes with 4 values: the node count used to be
  // allocated (80 GB of doubles) before the values were counted.
  const json surface{{"type", "map"},
                     {"grid", {{"x0_mm", 0}, {"y0_mm", 0}, {"dx_mm", 1}, {"dy_mm", 1}, {"nx", 100000}, {"ny", 100000}}},
                     {"z_mm", {0, 0, 0, 0}}};
  test::AllocProbe probe;
  const auto r = sim::scene_from_json({{"wafer", {{"diameter_mm", 100}}}, {"surface", surface}});
  const std::size_t largest = probe.largest();
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "surface.grid.nx");
  EXPECT_TRUE(says(r.error(), "above the limit of 16777216")) << r.error().reason;
  EXPECT_LT(largest, std::size_t{1} << 20);

  // Within the node cap but not matching the values: refused, and what is
  // allocated is the values read, not the declared grid (4096 x 4096 doubles
  // = 128 MiB).
  json small = surface;
  small["grid"]["nx"] = small["grid"]["ny"] = 4096;
  test::AllocProbe probe2;
  const auto r2 = sim::scene_from_json({{"wafer", {{"diameter_mm", 100}}}, {"surface", small}});
  const std::size_t largest2 = probe2.largest();
  ASSERT_FALSE(r2.ok());
  EXPECT_EQ(r2.error().field, "surface.z_mm");
  EXPECT_LT(largest2, std::size_t{1} << 20);
}

TEST(SceneBounds, SequenceIsBounded) {
  const json plane{{"type", "plane"}};
  auto r = sim::scene_from_json({{"wafer", {{"diameter_mm", 100}}}, {"surface", plane}, {"sequence", {{"steps", 1000000000}}}});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "sequence.steps");
  r = sim::scene_from_json(
      {{"wafer", {{"diameter_mm", 100}}}, {"surface", plane}, {"sequence", {{"periods_u_px", {4080.0, 1e-3}}}}});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "sequence.periods_u_px");
}

}  // namespace
}  // namespace pmd
