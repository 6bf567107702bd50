// camera.json / calibration.json: round trip, validation, staleness,
// hashes (dataset/calibration_file).
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "dataset/calibration_assembly.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/dataset.hpp"
#include "dataset/files.hpp"
#include "calibration_sample.hpp"
#include "sim/scene.hpp"

namespace pmd {
namespace {

namespace fs = std::filesystem;

fs::path temp_dir(const std::string& tag) {
  const fs::path d = fs::temp_directory_path() / ("pmd_calib_file_" + tag + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

CalibrationFile sample() { return test::sample_calibration(); }

TEST(CalibrationFile, RoundTripsEveryField) {
  const fs::path d = temp_dir("rt");
  const CalibrationFile c = sample();
  ASSERT_TRUE(write_calibration_file(d / "cal.json", c).ok());
  auto r = read_calibration_file(d / "cal.json");
  ASSERT_TRUE(r.ok()) << r.error().message();
  EXPECT_TRUE(r->has_stage);
  EXPECT_LT((r->camera.K - c.camera.K).norm(), 1e-9);
  EXPECT_LT((r->camera.R_wc - c.camera.R_wc).norm(), 1e-12);
  EXPECT_LT((r->screen.t_sc - c.screen.t_sc).norm(), 1e-9);
  ASSERT_TRUE(r->screen.sag.has_value());
  EXPECT_EQ(r->screen.sag->z_mm, c.screen.sag->z_mm);
  ASSERT_EQ(r->mirrors.size(), 3u);
  EXPECT_EQ(r->mirrors[2].dataset, "poses/p2");
  EXPECT_NEAR(r->mirrors[1].distance_mm, 631.0, 1e-12);
  EXPECT_NEAR(r->screen_translation_std_mm.y(), 2e-3, 1e-15);
  ASSERT_TRUE(r->stage.has_value());
  EXPECT_EQ(r->stage->orientation, "notch");
  EXPECT_EQ(r->sources.size(), 2u);
  EXPECT_EQ(r->created, c.created);
  fs::remove_all(d);
}

TEST(CalibrationFile, InvalidFilesAreRefusedNamingTheField) {
  const nlohmann::json good = calibration_to_json(sample());
  struct Case {
    std::function<void(nlohmann::json&)> edit;
    std::string field;
  };
  const std::vector<Case> cases = {
      {[](nlohmann::json& j) { j["format"] = "pmd-calibration/2"; }, "format"},
      {[](nlohmann::json& j) { j["screen"]["R_sc"][0] = 2.0; }, "screen.R_sc"},
      {[](nlohmann::json& j) { j["mirrors"].erase(0); }, "mirrors"},
      {[](nlohmann::json& j) { j["mirrors"][1]["normal_c"] = {0, 0, 2}; }, "mirrors[1].normal_c"},
      {[](nlohmann::json& j) { j["mirrors"][0]["distance_mm"] = -3; }, "mirrors[0].distance_mm"},
      {[](nlohmann::json& j) { j["uncertainty"]["screen"]["translation_std_mm"][0] = -1; }, "uncertainty.screen"},
      {[](nlohmann::json& j) { j["sources"][1]["sha256"] = "xyz"; }, "sources[1].sha256"},
      {[](nlohmann::json& j) { j["created"] = "yesterday"; }, "created"},
      {[](nlohmann::json& j) { j["camera"]["K"] = nullptr; }, "camera.K"},
      {[](nlohmann::json& j) { j["screen"]["sag"]["z_mm"] = {1, 2}; }, "screen.sag.z_mm"},
      {[](nlohmann::json& j) { j["camera"].erase("R_wc"); j["camera"].erase("t_wc_mm"); }, "camera.R_wc"},
  };
  for (const Case& c : cases) {
    nlohmann::json j = good;
    c.edit(j);
    auto r = calibration_from_json(j, "cal.json");
    ASSERT_FALSE(r.ok()) << c.field;
    EXPECT_EQ(r.error().field.rfind("cal.json: " + c.field, 0), 0u) << r.error().message();
  }
  // And the writer refuses to write what it could not read back.
  CalibrationFile bad = sample();
  bad.mirrors.resize(2);
  const fs::path d = temp_dir("bad");
  EXPECT_FALSE(write_calibration_file(d / "cal.json", bad).ok());
  EXPECT_FALSE(fs::exists(d / "cal.json"));
  fs::remove_all(d);
}

TEST(CalibrationFile, StaleOrMismatchedCalibrationsAreRefused) {
  CalibrationFile c = sample();
  CalibrationPolicy p;
  p.now = *parse_iso8601_utc("2025-12-01T00:00:00Z");
  EXPECT_TRUE(check_calibration(c, "cal.json", p).ok());
  p.max_age_days = 7.0;
  Status s = check_calibration(c, "cal.json", p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "cal.json: created");
  EXPECT_NE(s.error().reason.find("stale"), std::string::npos) << s.error().message();
  p.max_age_days.reset();
  p.now = *parse_iso8601_utc("2025-11-01T00:00:00Z");
  EXPECT_FALSE(check_calibration(c, "cal.json", p).ok());  // created in the future
  p.now = *parse_iso8601_utc("2025-12-01T00:00:00Z");
  c.has_stage = false;
  c.stage.reset();
  p.require_stage = true;
  s = check_calibration(c, "cal.json", p);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().reason.find("--stage"), std::string::npos);

  Dataset ds;
  ds.camera = c.camera;
  ds.screen = c.screen;
  EXPECT_TRUE(check_calibration_matches(c, "cal.json", ds, "DS").ok());
  ds.camera.width = 2448;
  s = check_calibration_matches(c, "cal.json", ds, "DS");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "cal.json: camera.width");
  ds.camera.width = c.camera.width;
  ds.screen.pitch_u_mm = 0.25;
  EXPECT_FALSE(check_calibration_matches(c, "cal.json", ds, "DS").ok());

  // apply_calibration: camera and screen from the file; without a stage
  // frame the dataset keeps its own camera pose.
  Dataset d2;
  d2.camera = c.camera;
  d2.camera.R_wc = Eigen::Matrix3d::Identity();
  d2.camera.t_wc = Eigen::Vector3d(1, 2, 3);
  apply_calibration(c, d2);
  EXPECT_EQ(d2.camera.t_wc, Eigen::Vector3d(1, 2, 3));
  EXPECT_TRUE(d2.screen.sag.has_value());
}

TEST(CalibrationFile, DatasetHashFollowsTheBytesAndSourcesAreVerified) {
  const fs::path d = temp_dir("hash");
  const fs::path ds = d / "pose";
  fs::create_directories(ds / "frames");
  {
    std::ofstream(ds / "dataset.json") << R"({"format": "pmd-dataset/1", "frames": [{"file": "frames/a.png"}, {"file": "frames/b.png"}]})";
    std::ofstream(ds / "frames/a.png") << "AAAA";
    std::ofstream(ds / "frames/b.png") << "BBBB";
  }
  auto h1 = sha256_dataset(ds);
  ASSERT_TRUE(h1.ok()) << h1.error().message();
  EXPECT_EQ(h1->size(), 64u);
  // Moving the directory keeps the hash.
  fs::rename(ds, d / "moved");
  auto h2 = sha256_dataset(d / "moved");
  ASSERT_TRUE(h2.ok());
  EXPECT_EQ(*h1, *h2);
  // sha256 of a known string.
  {
    std::ofstream(d / "abc.txt") << "abc";
  }
  EXPECT_EQ(*sha256_file(d / "abc.txt"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");

  CalibrationFile c = sample();
  c.sources = {{"pose", (d / "moved").string(), *h2}};
  CalibrationPolicy p;
  p.now = *parse_iso8601_utc("2025-12-01T00:00:00Z");
  p.verify_sources = true;
  EXPECT_TRUE(check_calibration(c, "cal.json", p).ok());
  {
    std::ofstream(d / "moved/frames/b.png") << "BBBC";
  }
  Status s = check_calibration(c, "cal.json", p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "cal.json: sources[0].sha256");
  // A missing frame is an error naming it.
  fs::remove(d / "moved/frames/a.png");
  auto h3 = sha256_dataset(d / "moved");
  ASSERT_FALSE(h3.ok());
  EXPECT_NE(h3.error().field.find("a.png"), std::string::npos);
  fs::remove_all(d);
}

TEST(CalibrationFile, CameraFileRoundTrip) {
  const fs::path d = temp_dir("cam");
  CameraFile c;
  c.camera = sim::default_scene().camera;
  c.rms_px = 0.3;
  c.std = {1.5, 1.4, 2.0, 2.1, {0.004, 0.05, 1e-4, 1e-4, 0.3}};
  c.board.cols = 9;
  c.board.rows = 6;
  c.board.square_mm = 25;
  c.fit = CameraFitRecord{true, false, true};
  c.images = {{"a.png", true, 0.25}, {"lens_cap.png", false, 0}};
  BoardViewRecord v;
  v.image = "a.png";
  v.board_mm = {{0, 0, 0}, {25, 0, 0}, {0, 25, 0}};
  v.pixel = {{100.25, 200.5}, {130.125, 201}, {99.5, 231.75}};
  v.R = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  v.t_mm = {-40, 12.5, 600};
  c.views = {v};
  c.created = iso8601_utc(std::chrono::system_clock::now());
  ASSERT_TRUE(write_camera_file(d / "camera.json", c).ok());
  auto r = read_camera_file(d / "camera.json");
  ASSERT_TRUE(r.ok()) << r.error().message();
  EXPECT_LT((r->camera.K - c.camera.K).norm(), 1e-9);
  EXPECT_EQ(r->images.size(), 2u);
  EXPECT_FALSE(r->images[1].detected);
  EXPECT_NEAR(r->std.cx, 2.0, 1e-15);
  EXPECT_EQ(r->board.type, "checkerboard");
  EXPECT_EQ(r->board.cols, 9);
  EXPECT_EQ(r->board.rows, 6);
  EXPECT_EQ(r->board.square_mm, 25.0);
  ASSERT_TRUE(r->fit.has_value());
  EXPECT_TRUE(r->fit->square_pixels);
  EXPECT_FALSE(r->fit->fix_k3);
  EXPECT_TRUE(r->fit->fix_tangential);
  // The views, for calibrate screen --joint: exact (JSON keeps doubles).
  ASSERT_EQ(r->views.size(), 1u);
  EXPECT_EQ(r->views[0].image, "a.png");
  EXPECT_EQ(r->views[0].board_mm, v.board_mm);
  EXPECT_EQ(r->views[0].pixel, v.pixel);
  EXPECT_EQ(r->views[0].R, v.R);
  EXPECT_EQ(r->views[0].t_mm, v.t_mm);
  {
    // Views that do not hold together are refused naming the entry.
    const nlohmann::json good = nlohmann::json::parse(std::ifstream(d / "camera.json"));
    auto refused = [&](const char* key, nlohmann::json value) {
      nlohmann::json j = good;
      j["views"][0][key] = value;
      auto e = camera_file_from_json(j, "camera.json");
      return e.ok() ? std::string("accepted") : e.error().field + ": " + e.error().reason;
    };
    EXPECT_EQ(refused("pixel", {1, 2, 3}), "camera.json: views[0].pixel: must hold u v per corner");
    EXPECT_EQ(refused("pixel", {1, 2}), "camera.json: views[0].pixel: 1 corners for 3 in board_mm");
    EXPECT_EQ(refused("board_mm", {1, 2}), "camera.json: views[0].board_mm: must hold x y z per corner");
    EXPECT_EQ(refused("R", {2, 0, 0, 0, 1, 0, 0, 0, 1}),
              "camera.json: views[0].R: must be a rotation matrix (orthonormal, determinant +1)");
    EXPECT_EQ(refused("R", {-1, 0, 0, 0, 1, 0, 0, 0, 1}),
              "camera.json: views[0].R: must be a rotation matrix (orthonormal, determinant +1)");
    EXPECT_EQ(refused("t_mm", {1, 2}).rfind("camera.json: views[0].t_mm", 0), 0u);
  }
  {
    std::ofstream(d / "bad.json") << R"({"format": "pmd-camera/1", "width": 1920, "height": 1200, "K": [1,0,0, 0,1,0, 0,0,1], "dist": [0,0,0,0], "rms_px": 0.1, "std": {}})";
  }
  auto b = read_camera_file(d / "bad.json");
  ASSERT_FALSE(b.ok());
  EXPECT_EQ(b.error().field, (d / "bad.json").string() + ": dist");
  // The file is named once, whichever part of the reader refused.
  nlohmann::json j = nlohmann::json::parse(std::ifstream(d / "camera.json"));
  j["created"] = "yesterday";
  auto bc = camera_file_from_json(j, "camera.json");
  ASSERT_FALSE(bc.ok());
  EXPECT_EQ(bc.error().field, "camera.json: created");
  // A ChArUco board reads back as one; a board of another type is refused
  // naming board.type; a camera.json from before "type" is a checkerboard.
  CameraFile ch = c;
  ch.board = {"charuco", 0, 0, 12, 9, 30.0, 22.0, "5x5_100"};
  ch.fit.reset();
  const nlohmann::json cj = camera_file_to_json(ch);
  EXPECT_FALSE(cj.contains("fit"));
  auto chr = camera_file_from_json(cj, "camera.json");
  ASSERT_TRUE(chr.ok()) << chr.error().message();
  EXPECT_EQ(chr->board.type, "charuco");
  EXPECT_EQ(chr->board.squares_x, 12);
  EXPECT_EQ(chr->board.squares_y, 9);
  EXPECT_EQ(chr->board.marker_mm, 22.0);
  EXPECT_EQ(chr->board.dictionary, "5x5_100");
  EXPECT_FALSE(chr->fit.has_value());
  nlohmann::json other = cj;
  other["board"]["type"] = "circles";
  auto oe = camera_file_from_json(other, "camera.json");
  ASSERT_FALSE(oe.ok());
  EXPECT_EQ(oe.error().field, "camera.json: board.type");
  nlohmann::json no_marker = cj;
  no_marker["board"].erase("marker_mm");
  auto nm = camera_file_from_json(no_marker, "camera.json");
  ASSERT_FALSE(nm.ok());
  EXPECT_NE(nm.error().field.find("marker_mm"), std::string::npos) << nm.error().message();
  nlohmann::json old = j;
  old["created"] = c.created;
  old["board"].erase("type");
  old.erase("fit");
  auto oldr = camera_file_from_json(old, "camera.json");
  ASSERT_TRUE(oldr.ok()) << oldr.error().message();
  EXPECT_EQ(oldr->board.type, "checkerboard");
  EXPECT_EQ(oldr->board.cols, 9);
  nlohmann::json bad_fit = old;
  bad_fit["fit"] = {{"square_pixels", "yes"}};
  auto bf = camera_file_from_json(bad_fit, "camera.json");
  ASSERT_FALSE(bf.ok());
  EXPECT_EQ(bf.error().field, "camera.json: fit.square_pixels");
  fs::remove_all(d);
}

}  // namespace
}  // namespace pmd

namespace pmd {
namespace {

TEST(CalibrationAssembly, PosesMustMatchTheMirrorsAndSourcesAreHashed) {
  const fs::path d = temp_dir("assembly");
  ScreenCalibration cal;
  cal.camera = sim::default_scene().camera;
  cal.screen = sim::default_scene().screen;
  cal.mirrors.resize(2);
  cal.bundle.residuals.resize(2);
  cal.residuals_flat.resize(2);
  cal.bundle.uncertainty.mirror_normal_deg = {1e-4, 1e-4};
  cal.bundle.uncertainty.mirror_distance_mm = {1e-3, 1e-3};
  CalibrationRun run;
  run.camera_path = (d / "camera.json").string();
  run.pose_paths = {"p0", "p1", "p2"};
  auto bad = assemble_calibration(run, cal, std::nullopt);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().field, "pose_paths");
  // Two poses, but the camera file does not exist: its hash is the error.
  run.pose_paths = {"p0", "p1"};
  bad = assemble_calibration(run, cal, std::nullopt);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().code, ErrorCode::kNotFound);
  { std::ofstream(d / "camera.json") << "{}"; }
  for (const char* p : {"p0", "p1"}) {
    fs::create_directories(d / p);
    std::ofstream(d / p / "dataset.json") << "{}";
  }
  run.pose_paths = {(d / "p0").string(), (d / "p1").string()};
  auto cf = assemble_calibration(run, cal, std::nullopt);
  ASSERT_TRUE(cf.ok()) << cf.error().message();
  ASSERT_EQ(cf->sources.size(), 3u);
  EXPECT_EQ(cf->sources[0].role, "camera");
  EXPECT_EQ(cf->sources[0].sha256.size(), 64u);
  EXPECT_FALSE(cf->has_stage);
  EXPECT_EQ(cf->camera.R_wc, Eigen::Matrix3d::Identity());  // no stage: the camera frame is the world
  EXPECT_EQ(cf->mirrors[1].dataset, (d / "p1").string());
  fs::remove_all(d);
}

}  // namespace
}  // namespace pmd
