// ChArUco boards: views that show only part of the board
// are detected (dataset/charuco.hpp, OpenCV's aruco) and calibrate the
// camera (calibrate_camera_from_corners) on the section 6.1 camera.
#include <chrono>
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "calib_sim.hpp"
#include "charuco_sim.hpp"
#include "metrology/calibration/screen_calibration.hpp"
#include "dataset/charuco.hpp"
#include "metrology/calibration/camera_intrinsics.hpp"
#include "sim/scene.hpp"

namespace pmd {
namespace {
using namespace calibtest;

TEST(Charuco, PartialViewsDetectAndCalibrateTheCamera) {
  const CameraModel truth = sim::default_scene().camera;
  const CharucoSpec spec = standard_charuco();
  const auto all = test::must(charuco_corners(spec), "corners");
  auto poses = charuco_poses_partial(truth, spec);
  const auto t0 = std::chrono::steady_clock::now();
#ifdef __SANITIZE_ADDRESS__
  // 17 rendered 1920 x 1200 views take many minutes under ASan: there the
  // four views toward the image corners and one whole view. Five views
  // determine the intrinsics too loosely for the bounds on the ray bundle
  // and the image corners' reach, which are asserted in the plain build
  // only; detection and the calibration's code path are checked in both.
  constexpr bool kFull = false;
  poses = {poses[0], poses[4], poses[10], poses[14], poses[15]};
  std::vector<BoardImage> images;
  {
    const CharucoTarget T = charuco_target(spec);
    const RayMap map(truth);
    for (std::size_t i = 0; i < poses.size(); ++i)
      images.push_back(render_charuco(map, T, poses[i].first, poses[i].second, 100 + i, "charuco_" + std::to_string(i + 1) + ".png"));
  }
#else
  constexpr bool kFull = true;
  std::vector<BoardImage> images = standard_charuco_images(truth);
#endif
  const double render_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  BoardImage blank;
  blank.name = "lens_cap.png";
  blank.image = Image<std::uint16_t>(truth.width, truth.height, 12);
  images.push_back(blank);

  // Detection: every corner found lies at the true projection of the board
  // point its id names (a wrong id would be a whole square, ~130 px, off).
  std::vector<BoardCorners> views;
  int partial = 0;
  double ss = 0, worst = 0;
  std::size_t n = 0;
  // How close the corners come to the image's four corners (where the
  // distortion is largest): the nearest corner to each.
  double reach[4] = {1e9, 1e9, 1e9, 1e9};
  const Eigen::Vector2d image_corner[4] = {
      {0, 0}, {truth.width - 1.0, 0}, {0, truth.height - 1.0}, {truth.width - 1.0, truth.height - 1.0}};
  for (std::size_t i = 0; i < images.size(); ++i) {
    BoardCorners bc = test::must(detect_charuco(images[i], spec), "detect");
    if (i < poses.size()) {
      const auto& [R, t] = poses[i];
      for (std::size_t k = 0; k < bc.size(); ++k) {
        const double e = (project_camera(truth, R * bc.board_mm[k] + t) - bc.pixel[k]).norm();
        ss += e * e;
        worst = std::max(worst, e);
        ++n;
        for (int c = 0; c < 4; ++c) reach[c] = std::min(reach[c], (bc.pixel[k] - image_corner[c]).norm());
      }
      if (bc.size() >= kMinBoardCorners && bc.size() < all.size()) ++partial;
      std::printf("  %s: %zu of %zu corners\n", bc.name.c_str(), bc.size(), all.size());
    }
    views.push_back(std::move(bc));
  }
  const double rms = std::sqrt(ss / static_cast<double>(std::max<std::size_t>(n, 1)));
  std::printf("ChArUco: %zu views rendered in %.1f s, %d partial; %zu corners, %.4f px RMS, %.3f px max from the "
              "truth; nearest corner to the image corners %.0f, %.0f, %.0f, %.0f px\n",
              poses.size(), render_s, partial, n, rms, worst, reach[0], reach[1], reach[2], reach[3]);
  EXPECT_TRUE(views.back().size() == 0) << "a blank image detects nothing";
  EXPECT_GE(partial, kFull ? 12 : 4) << "the views are meant to show part of the board";
  EXPECT_LT(worst, 0.5);
  // The checkerboard images of board_sim.hpp (same rendering) detect at
  // 0.025 px RMS (docs/calibration.md); ChArUco corners are refined the
  // same way (cornerSubPix).
  EXPECT_LT(rms, 0.05);
  // The checkerboard set of the other tests (board_sim.hpp: 25 views, the
  // whole board in every view) reaches the image corners this far: its
  // inner corners projected with the true camera.
  double board_reach[4] = {1e9, 1e9, 1e9, 1e9};
  {
    const CheckerboardSpec b = standard_board();
    auto cb = board_poses_filling(truth, b);
    const auto spread = board_poses(b);
    cb.insert(cb.end(), spread.begin(), spread.end());
    for (const auto& [R, t] : cb)
      for (int j = 0; j < b.rows; ++j)
        for (int i = 0; i < b.cols; ++i) {
          const Eigen::Vector2d p = project_camera(truth, R * Eigen::Vector3d(i * b.square_mm, j * b.square_mm, 0) + t);
          for (int c = 0; c < 4; ++c) board_reach[c] = std::min(board_reach[c], (p - image_corner[c]).norm());
        }
  }
  std::printf("checkerboard set: nearest corner to the image corners %.0f, %.0f, %.0f, %.0f px\n", board_reach[0],
              board_reach[1], board_reach[2], board_reach[3]);
  if (kFull) {
    for (int c = 0; c < 4; ++c) EXPECT_LT(reach[c], board_reach[c]) << "partial views reach further into image corner " << c;
  }

  // Intrinsics from the partial views.
  const CameraCalibration c = test::must(calibrate_camera_from_corners(views, truth.width, truth.height), "calibrate");
  ASSERT_EQ(c.views.size(), images.size());
  EXPECT_FALSE(c.views.back().detected);
  EXPECT_EQ(c.undetected(), std::vector<std::string>{"lens_cap.png"});
  const RayAlignment a = align_rays(c.camera, truth);
  std::printf("ChArUco intrinsics: rms %.4f px; fx %+.3f px (std %.3f), fy %+.3f (std %.3f), cx %+.3f (std %.3f), cy "
              "%+.3f (std %.3f) off; rays %.4f px RMS, %.3f px max after the best rotation\n",
              c.rms_px, c.camera.K(0, 0) - truth.K(0, 0), c.std.fx, c.camera.K(1, 1) - truth.K(1, 1), c.std.fy,
              c.camera.K(0, 2) - truth.K(0, 2), c.std.cx, c.camera.K(1, 2) - truth.K(1, 2), c.std.cy, a.rms_px,
              a.max_px);
  EXPECT_LT(c.rms_px, 0.1);
  EXPECT_LT(std::abs(c.camera.K(0, 0) - truth.K(0, 0)), std::max(4 * c.std.fx, 0.5));
  EXPECT_LT(std::abs(c.camera.K(0, 2) - truth.K(0, 2)), std::max(4 * c.std.cx, 0.5));
  EXPECT_LT(std::abs(c.camera.K(1, 2) - truth.K(1, 2)), std::max(4 * c.std.cy, 0.5));
  // The checkerboard test's bound on the ray bundle (CameraIntrinsics.*),
  // and at the worst pixel half of what the checkerboard set leaves there
  // (0.23 px, in the image corners: docs/calibration.md), which is what
  // views reaching the corners are for.
  if (kFull) {
    EXPECT_LT(a.rms_px, 0.05);
    EXPECT_LT(a.max_px, 0.5 * 0.23);
  }

  // What these intrinsics give the screen on their own (step 3 with the
  // intrinsics fixed, no joint refinement): twelve traced mirror poses with
  // 0.02 px phase noise, as CameraIntrinsics.* does for the checkerboard
  // set (0.078 mm there), compared in the truth's camera frame.
  const sim::Scene rig = sim::default_scene();
  std::vector<PoseObservations> mirror_poses;
  const auto specs = twelve_poses();
  for (int k = 0; k < 12; ++k)
    mirror_poses.push_back(traced_observations(mirror_scene(rig, specs[static_cast<std::size_t>(k)]), 16, 0.02,
                                               700 + static_cast<std::uint64_t>(k), "pose" + std::to_string(k)));
  ScreenCalibrationOptions so;
  so.fit_sag = false;
  const ScreenCalibration sc = test::must(calibrate_screen(c.camera, rig.screen, mirror_poses, so), "screen");
  const double t_mm = (a.R * sc.screen.t_sc - rig.screen.t_sc).norm();
  const double r_deg = rotation_error_deg(a.R * sc.screen.R_sc, rig.screen.R_sc);
  std::printf("screen through the ChArUco intrinsics alone: t %.4f mm, R %.5f deg in the truth's camera frame\n", t_mm,
              r_deg);
  // The whole-chain target, met here without the joint refinement
  // (the five views under ASan determine the intrinsics too loosely).
  if (kFull) {
    EXPECT_LE(t_mm, 0.05);
    EXPECT_LE(r_deg, 0.005);
  }
}

TEST(Charuco, RefusesBadBoardsByField) {
  CharucoSpec b = standard_charuco();
  EXPECT_TRUE(validate(b).ok());
  b.squares_x = 2;
  EXPECT_EQ(validate(b).error().field, "squares_x");
  b = standard_charuco();
  b.marker_mm = b.square_mm;
  EXPECT_EQ(validate(b).error().field, "marker_mm");
  b = standard_charuco();
  b.dictionary = "5x5_9";
  EXPECT_EQ(validate(b).error().field, "dictionary");
  b = standard_charuco();
  b.dictionary = "4x4_50";  // 54 white squares do not fit 50 markers
  EXPECT_EQ(validate(b).error().field, "dictionary");
  BoardImage empty;
  empty.name = "empty.png";
  EXPECT_EQ(detect_charuco(empty, standard_charuco()).error().field, "empty.png");
  // Corners given with mismatched counts name the view.
  std::vector<BoardCorners> v(1);
  v[0].name = "v0";
  v[0].pixel.resize(8);
  EXPECT_EQ(calibrate_camera_from_corners(v, 64, 48).error().field, "v0");
}

}  // namespace
}  // namespace pmd
