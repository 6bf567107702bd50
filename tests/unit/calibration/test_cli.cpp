// pmd-lab calibrate camera | screen, run as a process on datasets written
// to disk: the happy path and the bad inputs it must survive (exit 2, one line
// naming the file or field, and no calibration file written).
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <tuple>

#include <gtest/gtest.h>

#include "board_sim.hpp"
#include "calib_sim.hpp"
#include "charuco_sim.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/dataset.hpp"
#include "dataset/images.hpp"
#include "sim/render.hpp"

#ifndef PMD_LAB_EXE
#error "PMD_LAB_EXE must name the pmd-lab binary"
#endif

namespace pmd {
namespace {

namespace fs = std::filesystem;
using namespace calibtest;

struct LabRun {
  int code = -1;
  std::string out, err;
};

LabRun pmd_lab(const std::string& args, const fs::path& dir) {
  const std::string cmd = std::string(PMD_LAB_EXE) + " " + args + " > " + (dir / "stdout.txt").string() + " 2> " +
                          (dir / "stderr.txt").string();
  const int st = std::system(cmd.c_str());
  LabRun r;
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  auto slurp = [](const fs::path& p) {
    std::ifstream in(p);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  };
  r.out = slurp(dir / "stdout.txt");
  r.err = slurp(dir / "stderr.txt");
  return r;
}

// The rig with the camera binned by 4 (480 x 300, same field of view): the
// process test needs files on disk, not the full resolution.
sim::Scene small_rig() {
  sim::Scene s = sim::default_scene();
  CameraModel& c = s.camera;
  c.width /= 4;
  c.height /= 4;
  c.K(0, 0) /= 4;
  c.K(1, 1) /= 4;
  c.K(0, 2) = (c.K(0, 2) + 0.5) / 4 - 0.5;
  c.K(1, 2) = (c.K(1, 2) + 0.5) / 4 - 0.5;
  s.render.blur_sigma_px = 0.5;
  s.render.read_noise_fs = 0.002;
  return s;
}

Status write_scene_dataset(const sim::Scene& s, const fs::path& dir, bool measurement = false) {
  PMD_TRY_ASSIGN(sim::RenderedSequence seq, sim::render(s, 2));
  Dataset ds;
  ds.camera = s.camera;
  ds.bit_depth = s.render.bit_depth;
  ds.screen = s.screen;
  if (measurement) ds.wafer = WaferInfo{s.wafer.diameter_mm, s.surface->height(0, 0), 0, 0};
  for (const FringeFrame& f : seq.frames) ds.frames.push_back({f, frame_file_name(f)});
  return write_dataset(dir, ds, seq.images);
}

class Cli : public ::testing::Test {
 protected:
  static fs::path root_;
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / ("pmd_calib_cli_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
    const sim::Scene rig = small_rig();
    const auto specs = twelve_poses();
    for (int k = 0; k < 4; ++k) {
      sim::Scene s = mirror_scene(rig, specs[static_cast<std::size_t>(k)]);
      s.render.seed = 20 + static_cast<std::uint64_t>(k);
      ASSERT_TRUE(write_scene_dataset(s, root_ / ("pose" + std::to_string(k))).ok());
    }
    // The same four poses in front of a panel that sags 0.5 mm PV (Fig. 19's shape).
    sim::Scene sagging = rig;
    sagging.screen.sag = injected_sag(rig.screen, 0.5);
    for (int k = 0; k < 4; ++k) {
      sim::Scene s = mirror_scene(sagging, specs[static_cast<std::size_t>(k)]);
      s.render.seed = 40 + static_cast<std::uint64_t>(k);
      ASSERT_TRUE(write_scene_dataset(s, root_ / ("sag" + std::to_string(k))).ok());
    }
    sim::Scene flat = rig;
    flat.surface = std::make_shared<sim::Plane>(10.0, 0.0, 0.0);
    flat.wafer.diameter_mm = 300;
    flat.wafer.notch = true;
    ASSERT_TRUE(write_scene_dataset(flat, root_ / "flat").ok());
    // The reference sphere of the verification step: concave, R 500 mm, 150 mm.
    sim::Scene sphere = rig;
    sphere.surface = std::make_shared<sim::Sphere>(500.0, 0.0);
    sphere.wafer.diameter_mm = 150;
    sphere.wafer.notch = false;
    ASSERT_TRUE(write_scene_dataset(sphere, root_ / "sphere", true).ok());
    sim::Scene dark = mirror_scene(rig, specs[0]);
    dark.reflectance = 0.0;  // mirror removed: nothing but the dark stage
    ASSERT_TRUE(write_scene_dataset(dark, root_ / "dark").ok());
    // Checkerboard images of the same camera, and one that shows no board.
    const RayMap map(rig.camera);
    const CheckerboardSpec board{9, 6, 25.0};
    std::uint64_t seed = 1;
    fs::create_directories(root_ / "boards");
    for (const auto& [R, t] : board_poses(board)) {
      const BoardImage b = render_board(map, board, R, t, seed, "");
      ASSERT_TRUE(write_frame_png(root_ / "boards" / board_name(seed), b.image, 8).ok());
      ++seed;
    }
    ASSERT_TRUE(write_frame_png(root_ / "boards" / "lens_cap.png", Image<std::uint16_t>(480, 300, 10), 8).ok());
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }
  // "b<k>.png", appended rather than "b" + std::string&&, which trips
  // GCC 12's -Wrestrict false positive at -O3 (GCC bug 105329).
  template <class Int>
  static std::string board_name(Int k) {
    return std::string("b").append(std::to_string(k)).append(".png");
  }
  static std::string p(const std::string& rel) { return (root_ / rel).string(); }
  static std::string boards() {
    std::string s;
    for (int k = 1; k <= 10; ++k) s.append(" ").append(p("boards/" + board_name(k)));
    return s + " " + p("boards/lens_cap.png");
  }
};
fs::path Cli::root_;

TEST_F(Cli, CameraThenScreenWithStage) {
  const fs::path d = root_ / "run_ok";
  fs::create_directories(d);
  LabRun r = pmd_lab("calibrate camera --board 9x6 --square-mm 25 --out " + (d / "camera.json").string() + boards(), d);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("lens_cap.png"), std::string::npos) << "undetected image must be reported: " << r.err;
  auto cam = read_camera_file(d / "camera.json");
  ASSERT_TRUE(cam.ok()) << cam.error().message();
  EXPECT_EQ(cam->images.size(), 11u);
  EXPECT_FALSE(cam->images.back().detected);
  std::printf("camera.json: fx %.2f (truth %.2f) +- %.2f, RMS %.3f px\n", cam->camera.K(0, 0), small_rig().camera.K(0, 0),
              cam->std.fx, cam->rms_px);

  r = pmd_lab("calibrate screen --camera " + (d / "camera.json").string() + " --pose " + p("pose0") + " --pose " +
                  p("pose1") + " --pose " + p("pose2") + " --pose " + p("pose3") + " --stride 2 --stage " + p("flat") +
                  " --flat-thickness-mm 10 --out " + (d / "calibration.json").string(),
              d);
  ASSERT_EQ(r.code, 0) << r.err << r.out;
  auto cal = read_calibration_file(d / "calibration.json");
  ASSERT_TRUE(cal.ok()) << cal.error().message();
  EXPECT_TRUE(cal->has_stage);
  EXPECT_EQ(cal->mirrors.size(), 4u);
  EXPECT_EQ(cal->sources.size(), 6u);  // camera.json, 4 poses, the flat
  const sim::Scene rig = small_rig();
  const double t_err = (cal->screen.t_sc - rig.screen.t_sc).norm();
  std::printf("pmd-lab on 480x300 datasets with its own board calibration: screen t error %.3f mm, stage origin "
              "error %.3f mm (the camera's fx is %.2f %% off)\n",
              t_err, (cal->camera.t_wc - rig.camera.t_wc).norm(),
              100 * (cam->camera.K(0, 0) / rig.camera.K(0, 0) - 1));
  // The screen translation error with estimated intrinsics is what their
  // uncertainty explains, to first order: a focal length error scales the
  // reconstructed geometry (|t| sigma_f / f), a principal point error turns
  // the camera frame (|t| sigma_c / f). Within 3 sigma of that, plus the
  // 5-sigma bound of the true-intrinsics run below.
  const double f = cam->camera.K(0, 0), tn = cal->screen.t_sc.norm();
  const double sigma_t = tn * std::sqrt(std::pow(cam->std.fx / f, 2) + std::pow(cam->std.cx / f, 2) +
                                        std::pow(cam->std.cy / cam->camera.K(1, 1), 2));
  std::printf("intrinsics' 1-sigma propagated to the screen translation: %.3f mm (|t| %.1f mm)\n", sigma_t, tn);
  EXPECT_LE(t_err, 3 * sigma_t + 5 * cal->screen_translation_std_mm.norm() + 0.01);
  CalibrationPolicy pol;
  pol.verify_sources = true;
  pol.require_stage = true;
  EXPECT_TRUE(check_calibration(*cal, "calibration.json", pol).ok());
  EXPECT_TRUE(fs::exists(d / "calibration-residuals" / "pose_00_residual.png"));
  EXPECT_TRUE(fs::exists(d / "calibration-residuals" / "screen_residual.png"));

  // With the true intrinsics the screen comes out right: what is left
  // above is the 480x300 board calibration, not the screen calibration.
  CameraFile truth;
  truth.camera = rig.camera;
  truth.created = iso8601_utc(std::chrono::system_clock::now());
  ASSERT_TRUE(write_camera_file(d / "truth.json", truth).ok());
  r = pmd_lab("calibrate screen --camera " + (d / "truth.json").string() + " --pose " + p("pose0") + " --pose " +
                  p("pose1") + " --pose " + p("pose2") + " --pose " + p("pose3") + " --stride 1 --out " +
                  (d / "cal_truth.json").string(),
              d);
  ASSERT_EQ(r.code, 0) << r.err;
  auto ct = read_calibration_file(d / "cal_truth.json");
  ASSERT_TRUE(ct.ok());
  EXPECT_FALSE(ct->has_stage);
  const double t2 = (ct->screen.t_sc - rig.screen.t_sc).norm();
  std::printf("pmd-lab with the true intrinsics: screen t error %.4f mm (1-sigma %.4f mm)\n", t2,
              ct->screen_translation_std_mm.norm());
  EXPECT_LT(t2, 5 * ct->screen_translation_std_mm.norm() + 0.01);
}

// calibrate screen --joint: the board corners kept in camera.json and the
// mirror data refined together (docs/calibration.md "Joint refinement").
// Compared in the truth's camera frame after the best rotation of the ray
// bundles (the gauge of the whole chain's accuracy test): the joint
// screen must be nearer the truth than the one through the board
// intrinsics alone, and within 4 of its own reported sigma.
TEST_F(Cli, JointRefinementThroughCameraJsonViews) {
  const fs::path d = root_ / "run_joint";
  fs::create_directories(d);
  LabRun r = pmd_lab("calibrate camera --board 9x6 --square-mm 25 --out " + (d / "camera.json").string() + boards(), d);
  ASSERT_EQ(r.code, 0) << r.err;
  auto cam = read_camera_file(d / "camera.json");
  ASSERT_TRUE(cam.ok()) << cam.error().message();
  ASSERT_EQ(cam->views.size(), 10u);  // the detected boards (lens_cap.png is not)
  EXPECT_EQ(cam->views.front().pixel.size(), 54u);
  EXPECT_EQ(cam->views.front().board_mm.size(), 54u);
  const std::string poses = " --pose " + p("pose0") + " --pose " + p("pose1") + " --pose " + p("pose2") + " --pose " +
                            p("pose3") + " --stride 2 --camera " + (d / "camera.json").string();
  r = pmd_lab("calibrate screen" + poses + " --out " + (d / "board.json").string(), d);
  ASSERT_EQ(r.code, 0) << r.err;
  r = pmd_lab("calibrate screen" + poses + " --joint --out " + (d / "joint.json").string(), d);
  ASSERT_EQ(r.code, 0) << r.err;
  std::printf("%s", r.out.c_str());
  EXPECT_NE(r.out.find("joint refinement of 10 board views and 4 poses"), std::string::npos) << r.out;
  auto b = read_calibration_file(d / "board.json");
  auto j = read_calibration_file(d / "joint.json");
  ASSERT_TRUE(b.ok() && j.ok());
  EXPECT_TRUE(b->method.at("joint").is_null());
  const nlohmann::json& jm = j->method.at("joint");
  ASSERT_TRUE(jm.is_object()) << j->method.dump();
  EXPECT_TRUE(jm.at("converged").get<bool>());
  EXPECT_EQ(jm.at("board_views").get<int>(), 10);
  // The file carries the refined intrinsics and their own 1-sigma.
  EXPECT_NE(j->camera.K(0, 2), cam->camera.K(0, 2));
  EXPECT_NE(j->camera_std.cx, cam->std.cx);
  EXPECT_GT(j->camera_std.cx, 0);

  const sim::Scene rig = small_rig();
  const RayAlignment ab = align_rays(b->camera, rig.camera), aj = align_rays(j->camera, rig.camera);
  const double tb = (ab.R * b->screen.t_sc - rig.screen.t_sc).norm();
  const double tj = (aj.R * j->screen.t_sc - rig.screen.t_sc).norm();
  std::printf("480x300, 10 boards, 4 poses: screen t %.4f mm off through the board intrinsics, %.4f mm after the joint "
              "refinement (1-sigma %.4f mm); rays %.4f -> %.4f px RMS\n",
              tb, tj, j->screen_translation_std_mm.norm(), ab.rms_px, aj.rms_px);
  EXPECT_LT(tj, tb);
  EXPECT_LT(aj.rms_px, ab.rms_px);
  EXPECT_LE(tj, 4 * j->screen_translation_std_mm.norm());

  // A camera.json without views (written by hand) and --joint with the 2D
  // comparison cost are refused before any decoding, and nothing is written.
  CameraFile hand;
  hand.camera = rig.camera;
  hand.rms_px = 0.03;
  hand.created = iso8601_utc(std::chrono::system_clock::now());
  ASSERT_TRUE(write_camera_file(d / "hand.json", hand).ok());
  const std::string out = (d / "refused.json").string();
  r = pmd_lab("calibrate screen --camera " + (d / "hand.json").string() + " --pose " + p("pose0") + " --pose " +
                  p("pose1") + " --pose " + p("pose2") + " --joint --out " + out,
              d);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("hand.json: views: has no board views"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  r = pmd_lab("calibrate screen" + poses + " --joint --method reprojection-2d --out " + out, d);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--joint"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

// --joint in front of a panel that sags (0.5 mm PV): the joint step runs
// without a sag, then rounds of the sag fit holding the refined camera and
// the joint refinement holding the sag. Measured against the screen
// through the board intrinsics (with its own sag fit).
TEST_F(Cli, JointRefinementOnASaggingPanel) {
  const fs::path d = root_ / "run_joint_sag";
  fs::create_directories(d);
  LabRun r = pmd_lab("calibrate camera --board 9x6 --square-mm 25 --out " + (d / "camera.json").string() + boards(), d);
  ASSERT_EQ(r.code, 0) << r.err;
  // Every 4th pixel in every build: at every 8th (tried under ASan, to
  // save its 4 minutes) the panel's points came 0.092 mm from the truth,
  // within their own 1-sigma of 0.093 mm but not the 0.05 mm asserted:
  // fewer correspondences, not another code path.
  const std::string stride = " --stride 4";
  const std::string poses = " --pose " + p("sag0") + " --pose " + p("sag1") + " --pose " + p("sag2") + " --pose " +
                            p("sag3") + stride + " --camera " + (d / "camera.json").string();
  r = pmd_lab("calibrate screen" + poses + " --out " + (d / "board.json").string(), d);
  ASSERT_EQ(r.code, 0) << r.err;
  r = pmd_lab("calibrate screen" + poses + " --joint --out " + (d / "joint.json").string(), d);
  ASSERT_EQ(r.code, 0) << r.err;
  std::printf("%s", r.out.c_str());
  auto b = read_calibration_file(d / "board.json");
  auto j = read_calibration_file(d / "joint.json");
  ASSERT_TRUE(b.ok() && j.ok());
  const sim::Scene rig = small_rig();
  const RayAlignment ab = align_rays(b->camera, rig.camera), aj = align_rays(j->camera, rig.camera);
  const double tb = (ab.R * b->screen.t_sc - rig.screen.t_sc).norm();
  const double tj = (aj.R * j->screen.t_sc - rig.screen.t_sc).norm();
  const SagGrid truth = injected_sag(rig.screen, 0.5);
  // The fitted sag against the truth at the truth's nodes, over the middle
  // of the panel (the poses see its centre; the rim is extrapolated).
  auto sag_rms = [&](const CalibrationFile& c) {
    if (!c.screen.sag) return std::numeric_limits<double>::infinity();
    double ss = 0, mean = 0;
    std::vector<double> dz;
    for (int jj = truth.ny / 4; jj <= 3 * truth.ny / 4; ++jj)
      for (int ii = truth.nx / 4; ii <= 3 * truth.nx / 4; ++ii) {
        const double u = truth.u0 + ii * truth.du, v = truth.v0 + jj * truth.dv;
        dz.push_back(c.screen.sag->at(u, v) - truth.z_mm[static_cast<std::size_t>(jj * truth.nx + ii)]);
      }
    for (double z : dz) mean += z / static_cast<double>(dz.size());
    for (double z : dz) ss += (z - mean) * (z - mean);  // a constant offset is the screen's distance, not its shape
    return std::sqrt(ss / static_cast<double>(dz.size()));
  };
  const double sb = sag_rms(*b), sj = sag_rms(*j);
  // What a measurement uses: where each screen pixel is in the camera frame
  // (pose and sag together, so a tilt the sag fit leaves to the pose does
  // not count twice), compared in the truth's frame over the middle of the panel.
  sim::Scene sagging = rig;
  sagging.screen.sag = truth;
  auto point_rms = [&](const CalibrationFile& c, const RayAlignment& a) {
    double ss = 0;
    int n = 0;
    for (int jj = truth.ny / 4; jj <= 3 * truth.ny / 4; ++jj)
      for (int ii = truth.nx / 4; ii <= 3 * truth.nx / 4; ++ii) {
        const double u = truth.u0 + ii * truth.du, v = truth.v0 + jj * truth.dv;
        ss += (a.R * screen_point_camera(c.screen, u, v) - screen_point_camera(sagging.screen, u, v)).squaredNorm();
        ++n;
      }
    return std::sqrt(ss / n);
  };
  const double pb = point_rms(*b, ab), pj = point_rms(*j, aj);
  std::printf("screen points %.4f mm RMS from the truth through the board intrinsics, %.4f mm after the joint refinement "
              "(%d sag rounds)\n",
              pb, pj, j->method.at("joint").at("sag_rounds").get<int>());
  std::printf("480x300, 10 boards, 4 poses, panel sag 0.5 mm PV: screen t %.4f mm off through the board intrinsics "
              "(sag %.4f mm RMS from the truth), %.4f mm after the joint refinement (1-sigma %.4f mm; sag %.4f mm RMS); "
              "rays %.4f -> %.4f px RMS\n",
              tb, sb, tj, j->screen_translation_std_mm.norm(), sj, ab.rms_px, aj.rms_px);
  // The screen translation alone is no measure here: the sag fit leaves
  // its plane part to the pose (t differs by that gauge, not by an error).
  // The panel's points are what a measurement uses; the 0.05 mm
  // target for the screen translation applies to them.
  EXPECT_LT(pj, pb);
  EXPECT_LT(pj, 0.05);
  EXPECT_LT(aj.rms_px, ab.rms_px);
  EXPECT_LT(sj, sb);
}

// calibrate camera --charuco: views that show part of a ChArUco board,
// square pixels (the simulated sensor's are), recorded in camera.json and
// held by calibrate screen --joint.
TEST_F(Cli, CharucoPartialViewsWithSquarePixelsThroughTheJointRefinement) {
  const fs::path d = root_ / "run_charuco";
  fs::create_directories(d / "charuco");
  const sim::Scene rig = small_rig();
  // 9 x 6 squares of 40 mm with 24 mm markers of 4x4 cells: at 0.8 mm per
  // pixel of the binned camera a marker cell is ~5 px, and the 8 mm margin
  // around a marker keeps it out of the corner refinement's 11 x 11 px
  // window (with 30 mm markers it was not: corners 0.56 px RMS off, k3 3.0).
  const CharucoSpec spec{9, 6, 40.0, 24.0, "4x4_50"};
  const CharucoTarget T = charuco_target(spec);
  const RayMap map(rig.camera);
  std::string images;
  const auto poses = charuco_poses_partial(rig.camera, spec);
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const BoardImage b = render_charuco(map, T, poses[i].first, poses[i].second, 300 + i, "");
    const fs::path f = d / "charuco" / board_name(i + 1);
    ASSERT_TRUE(write_frame_png(f, b.image, 8).ok());
    images.append(" ").append(f.string());
  }
  images.append(" ").append(p("boards/lens_cap.png"));
  const std::string board = " --charuco 9x6 --square-mm 40 --marker-mm 24 --dictionary 4x4_50";
  LabRun r = pmd_lab("calibrate camera" + board + " --square-pixels --out " + (d / "camera.json").string() + images, d);
  ASSERT_EQ(r.code, 0) << r.err;
  std::printf("%s", r.out.c_str());
  EXPECT_NE(r.err.find("lens_cap.png"), std::string::npos) << "undetected image must be reported: " << r.err;
  auto cam = read_camera_file(d / "camera.json");
  ASSERT_TRUE(cam.ok()) << cam.error().message();
  EXPECT_EQ(cam->board.type, "charuco");
  EXPECT_EQ(cam->board.squares_x, 9);
  EXPECT_EQ(cam->board.squares_y, 6);
  EXPECT_EQ(cam->board.marker_mm, 24.0);
  EXPECT_EQ(cam->board.dictionary, "4x4_50");
  ASSERT_TRUE(cam->fit.has_value());
  EXPECT_TRUE(cam->fit->square_pixels);
  EXPECT_FALSE(cam->fit->fix_k3);
  EXPECT_EQ(cam->images.size(), poses.size() + 1);
  // Partial views are kept as views: the board has 8 x 5 inner corners.
  const auto partial = std::count_if(cam->views.begin(), cam->views.end(), [](const BoardViewRecord& v) {
    return v.pixel.size() >= kMinBoardCorners && v.pixel.size() < 40;
  });
  std::printf("ChArUco: %zu of %zu views detected, %td of them partial\n", cam->views.size(), poses.size(), partial);
  EXPECT_GE(partial, 10);
  // Square pixels: one focal length. The estimate within 4 of its own
  // 1-sigma of the truth (the sensor's pixels are square: fx = fy there too).
  const Eigen::Matrix3d& K = cam->camera.K;
  const Eigen::Matrix3d& Kt = rig.camera.K;
  EXPECT_EQ(K(0, 0), K(1, 1));
  std::printf("charuco camera.json: f %.3f (truth %.3f) +- %.3f, cx %.3f (%.3f) +- %.3f, cy %.3f (%.3f) +- %.3f\n",
              K(0, 0), Kt(0, 0), cam->std.fx, K(0, 2), Kt(0, 2), cam->std.cx, K(1, 2), Kt(1, 2), cam->std.cy);
  EXPECT_LE(std::abs(K(0, 0) - Kt(0, 0)), 4 * cam->std.fx);
  EXPECT_LE(std::abs(K(0, 2) - Kt(0, 2)), 4 * cam->std.cx);
  EXPECT_LE(std::abs(K(1, 2) - Kt(1, 2)), 4 * cam->std.cy);

  // --joint holds fx = fy as camera.json says the fit did.
  r = pmd_lab("calibrate screen --pose " + p("pose0") + " --pose " + p("pose1") + " --pose " + p("pose2") +
                  " --pose " + p("pose3") + " --stride 4 --joint --camera " + (d / "camera.json").string() +
                  " --out " + (d / "joint.json").string(),
              d);
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = read_calibration_file(d / "joint.json");
  ASSERT_TRUE(j.ok()) << j.error().message();
  EXPECT_TRUE(j->method.at("joint").at("converged").get<bool>());
  EXPECT_EQ(j->camera.K(0, 0), j->camera.K(1, 1));
  EXPECT_NE(j->camera.K(0, 0), K(0, 0));  // refined, not copied
  EXPECT_EQ(j->camera_std.fx, j->camera_std.fy);
  const RayAlignment aj = align_rays(j->camera, rig.camera);
  const double tj = (aj.R * j->screen.t_sc - rig.screen.t_sc).norm();
  std::printf("ChArUco intrinsics, joint refinement with square pixels: screen t %.4f mm from the truth (1-sigma %.4f mm)\n",
              tj, j->screen_translation_std_mm.norm());
  EXPECT_LE(tj, 4 * j->screen_translation_std_mm.norm());

  // Bad boards: one line naming the option, no camera.json.
  const std::string out = (d / "refused.json").string();
  auto refused = [&](const std::string& args, const std::string& needle) {
    const LabRun rr = pmd_lab("calibrate camera" + args + " --out " + out + images, d);
    std::printf("exit %d: %s", rr.code, rr.err.c_str());
    EXPECT_EQ(rr.code, 2) << rr.err;
    EXPECT_NE(rr.err.find(needle), std::string::npos) << rr.err;
    EXPECT_EQ(std::count(rr.err.begin(), rr.err.end(), '\n'), 1) << rr.err;
    EXPECT_FALSE(fs::exists(out));
  };
  refused(" --charuco 9x6 --square-mm 40", "--marker-mm");
  refused(" --charuco 9x6 --square-mm 40 --marker-mm 45", "--marker-mm");
  refused(" --charuco 9x6 --square-mm 40 --marker-mm 30 --dictionary 4x4_5", "--dictionary");
  refused(" --charuco 9by6 --square-mm 40 --marker-mm 30", "--charuco");
  refused(" --charuco 2x6 --square-mm 40 --marker-mm 30", "--charuco");
  refused(" --square-mm 40", "--board");
  refused(" --board 8x5 --charuco 9x6 --square-mm 40", "--board");
  refused(" --board 8x5 --square-mm 40 --marker-mm 30", "--marker-mm");
}

TEST_F(Cli, BadInputIsRefusedWithOneLineAndNoFile) {
  const fs::path d = root_ / "run_bad";
  fs::create_directories(d);
  const std::string out = (d / "calibration.json").string();
  // A camera.json for the dataset's camera (truth intrinsics).
  CameraFile cf;
  cf.camera = small_rig().camera;
  cf.created = iso8601_utc(std::chrono::system_clock::now());
  ASSERT_TRUE(write_camera_file(d / "camera.json", cf).ok());
  const std::string cam = " --camera " + (d / "camera.json").string();
  auto expect_refused = [&](const LabRun& r, const std::string& needle) {
    std::printf("exit %d: %s", r.code, r.err.c_str());
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_FALSE(fs::exists(out));
  };
  // Too few poses.
  expect_refused(pmd_lab("calibrate screen" + cam + " --pose " + p("pose0") + " --pose " + p("pose1") + " --out " + out, d),
                 "under-determined");
  // A NaN-only decode names the dataset.
  expect_refused(pmd_lab("calibrate screen" + cam + " --pose " + p("pose0") + " --pose " + p("dark") + " --pose " +
                             p("pose2") + " --out " + out,
                         d),
                 p("dark"));
  // Nearly parallel: the same pose three times.
  expect_refused(pmd_lab("calibrate screen" + cam + " --pose " + p("pose0") + " --pose " + p("pose0") + " --pose " +
                             p("pose0") + " --stride 2 --out " + out,
                         d),
                 "nearly parallel");
  // Datasets from different camera settings: one pose refocused (K).
  const fs::path refocused = root_ / "pose2_refocused";
  if (!fs::exists(refocused)) {
    fs::copy(root_ / "pose2", refocused, fs::copy_options::recursive);
    std::ifstream in(refocused / "dataset.json");
    nlohmann::json j = nlohmann::json::parse(in);
    in.close();
    j["camera"]["K"][0] = j["camera"]["K"][0].get<double>() * 1.01;
    std::ofstream(refocused / "dataset.json") << j.dump(1);
  }
  expect_refused(pmd_lab("calibrate screen" + cam + " --pose " + p("pose0") + " --pose " + p("pose1") + " --pose " +
                             refocused.string() + " --out " + out,
                         d),
                 "different camera settings");
  // A camera calibration for another camera.
  CameraFile other = cf;
  other.camera = sim::default_scene().camera;
  ASSERT_TRUE(write_camera_file(d / "other.json", other).ok());
  expect_refused(pmd_lab("calibrate screen --camera " + (d / "other.json").string() + " --pose " + p("pose0") +
                             " --pose " + p("pose1") + " --pose " + p("pose2") + " --out " + out,
                         d),
                 "pose0/dataset.json: camera.width");
  // A missing dataset.
  expect_refused(pmd_lab("calibrate screen" + cam + " --pose " + p("nope") + " --pose " + p("pose1") + " --pose " +
                             p("pose2") + " --out " + out,
                         d),
                 "nope");
  // No corners anywhere: the images are listed.
  const std::string cam_out = (d / "cam2.json").string();
  LabRun r = pmd_lab("calibrate camera --board 9x6 --square-mm 25 --out " + cam_out + " " + p("boards/lens_cap.png") + " " +
                      p("boards/lens_cap.png"),
                  d);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("not detected: " + p("boards/lens_cap.png")), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(cam_out));
  r = pmd_lab("calibrate camera --board 9by6 --square-mm 25 --out " + cam_out + " " + p("boards/b1.png"), d);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--board"), std::string::npos) << r.err;
}

// Step 5: calibrate verify on the reference sphere. Within tolerance:
// exit 0 and PASS; out of tolerance: exit 3, one line naming
// verification.json and the exceeded figure, the result still written;
// bad arguments: exit 2 before any work, nothing written.
TEST_F(Cli, VerifyReferenceSphere) {
  const fs::path d = root_ / "run_verify";
  fs::create_directories(d);
  CameraFile truth;
  truth.camera = small_rig().camera;
  truth.created = iso8601_utc(std::chrono::system_clock::now());
  ASSERT_TRUE(write_camera_file(d / "truth.json", truth).ok());
  LabRun r = pmd_lab("calibrate screen --camera " + (d / "truth.json").string() + " --pose " + p("pose0") + " --pose " +
                         p("pose1") + " --pose " + p("pose2") + " --pose " + p("pose3") + " --out " +
                         (d / "cal.json").string(),
                     d);
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string base = "calibrate verify " + p("sphere") + " --calibration " + (d / "cal.json").string() +
                           " --radius-mm 500 --grid-mm 1 --edge-exclusion-mm 8";
  r = pmd_lab(base + " --max-radius-error-pct 1 --max-pv-um 20 --max-rms-um 5 --out " + (d / "loose").string(), d);
  std::printf("%s", r.out.c_str());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("PASS"), std::string::npos);
  std::ifstream in(d / "loose" / "verification.json");
  const nlohmann::json v = nlohmann::json::parse(in);
  EXPECT_TRUE(v.at("passed").get<bool>());
  EXPECT_NEAR(v.at("measured").at("radius_mm").get<double>(), 500.0, 5.0);
  EXPECT_EQ(v.at("calibration").at("sha256").get<std::string>(), *sha256_file(d / "cal.json"));
  EXPECT_TRUE(fs::exists(d / "loose" / "sphere_residual.png"));
  EXPECT_TRUE(fs::exists(d / "loose" / "sphere_residual.tif"));
  EXPECT_TRUE(fs::exists(d / "loose" / "height.tif"));

  EXPECT_TRUE(v.at("screen_sag_compensation").get<bool>());
  r = pmd_lab(base + " --no-sag --max-radius-error-pct 1 --max-pv-um 20 --max-rms-um 5 --out " +
                  (d / "no_sag").string(),
              d);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("(sag compensation off)"), std::string::npos) << r.out;
  std::ifstream in2(d / "no_sag" / "verification.json");
  EXPECT_FALSE(nlohmann::json::parse(in2).at("screen_sag_compensation").get<bool>());

  r = pmd_lab(base + " --max-pv-um 0.0001 --out " + (d / "tight").string(), d);
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("verification.json"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("residual PV"), std::string::npos) << r.err;
  // One line of verdict; warnings (e.g. a bow reference point moved off
  // the sphere's incomplete edge cells) are lines of their own.
  std::size_t verdict_lines = 0;
  std::istringstream lines(r.err);
  for (std::string line; std::getline(lines, line);)
    if (line.rfind("pmd-lab: warning:", 0) != 0) ++verdict_lines;
  EXPECT_EQ(verdict_lines, 1u) << r.err;
  EXPECT_TRUE(fs::exists(d / "tight" / "verification.json"));

  for (const auto& [args, needle] : std::vector<std::pair<std::string, std::string>>{
           {" --radius-mm 0", "--radius-mm: must be finite and non-zero"},
           {" --max-pv-um -1", "--max-pv-um: must be >= 0"},
           {" --max-rms-um nan", "--max-rms-um: must be >= 0"}}) {
    const std::string cmd = "calibrate verify " + p("sphere") + " --calibration " + (d / "cal.json").string() +
                            (args.find("radius") == std::string::npos ? " --radius-mm 500" : "") + args + " --out " +
                            (d / "bad").string();
    r = pmd_lab(cmd, d);
    std::printf("exit %d: %s", r.code, r.err.c_str());
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(d / "bad"));
  }
  r = pmd_lab("calibrate verify " + p("sphere") + " --calibration " + (d / "missing.json").string() +
                  " --radius-mm 500 --out " + (d / "bad").string(),
              d);
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("missing.json"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(d / "bad"));
}

// Fiducials from a file fix the stage centre and orientation instead of
// the notch; a bad file names the entry, --fiducials needs --stage.
TEST_F(Cli, StageFromFiducialsFile) {
  const fs::path d = root_ / "run_fiducials";
  fs::create_directories(d);
  const sim::Scene rig = small_rig();
  CameraFile truth;
  truth.camera = rig.camera;
  truth.created = iso8601_utc(std::chrono::system_clock::now());
  ASSERT_TRUE(write_camera_file(d / "truth.json", truth).ok());
  nlohmann::json marks = nlohmann::json::array();
  for (const auto& [name, x, y] : std::vector<std::tuple<std::string, double, double>>{
           {"F1", -165, -60}, {"F2", 165, -60}, {"F3", 0, 170}}) {
    const Eigen::Vector2d px = project_world(rig.camera, Eigen::Vector3d(x, y, 0));
    marks.push_back({{"name", name}, {"world_xy_mm", {x, y}}, {"pixel", {px.x(), px.y()}}});
  }
  std::ofstream(d / "fid.json") << nlohmann::json{{"fiducials", marks}}.dump(2);
  nlohmann::json bad = marks;
  bad[1].erase("pixel");
  std::ofstream(d / "fid_bad.json") << nlohmann::json{{"fiducials", bad}}.dump(2);

  const std::string base = "calibrate screen --camera " + (d / "truth.json").string() + " --pose " + p("pose0") +
                           " --pose " + p("pose1") + " --pose " + p("pose2") + " --pose " + p("pose3");
  const std::string stage = " --stage " + p("flat") + " --flat-thickness-mm 10";
  LabRun r = pmd_lab(base + stage + " --fiducials " + (d / "fid.json").string() + " --out " + (d / "cal.json").string(), d);
  ASSERT_EQ(r.code, 0) << r.err;
  auto cal = read_calibration_file(d / "cal.json");
  ASSERT_TRUE(cal.ok()) << cal.error().message();
  ASSERT_TRUE(cal->stage.has_value());
  EXPECT_EQ(cal->stage->orientation, "fiducials");
  bool listed = false;
  for (const SourceRecord& s : cal->sources) listed |= s.role == "fiducials" && s.sha256 == *sha256_file(d / "fid.json");
  EXPECT_TRUE(listed);
  const Eigen::Vector3d origin_err = rig.camera.R_wc.transpose() * (cal->camera.t_wc - rig.camera.t_wc);
  std::printf("stage from the fiducials file (480x300): origin error %.3f mm\n", origin_err.norm());
  EXPECT_LT(origin_err.norm(), 0.5);

  const std::string out = (d / "cal_bad.json").string();
  r = pmd_lab(base + stage + " --fiducials " + (d / "fid_bad.json").string() + " --out " + out, d);
  std::printf("exit %d: %s", r.code, r.err.c_str());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("fid_bad.json: fiducials[1].pixel"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(fs::exists(out));
  std::ofstream(d / "fid_one.json") << nlohmann::json{{"fiducials", {marks[0]}}}.dump(2);
  r = pmd_lab(base + stage + " --fiducials " + (d / "fid_one.json").string() + " --out " + out, d);
  std::printf("exit %d: %s", r.code, r.err.c_str());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("fid_one.json: fiducials: needs at least 2 marks"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
  r = pmd_lab(base + " --fiducials " + (d / "fid.json").string() + " --out " + out, d);
  std::printf("exit %d: %s", r.code, r.err.c_str());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--fiducials: needs --stage"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace
}  // namespace pmd
