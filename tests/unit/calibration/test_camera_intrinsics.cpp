// Step 1: camera intrinsics from simulated checkerboard images of the
// paper's camera (1920x1200, 5.86 um, 16 mm lens, k1 = -0.05).
#include <chrono>
#include <cstdio>
#include <cstdlib>

#include <Eigen/SVD>

#include <gtest/gtest.h>

#include "board_sim.hpp"
#include "calib_sim.hpp"
#include "dataset/images.hpp"
#include "metrology/calibration/screen_calibration.hpp"
#include "sim/scene.hpp"

namespace pmd {
namespace {
using namespace calibtest;

TEST(CameraIntrinsics, RecoversThePaperCameraAndListsUndetectedImages) {
  const CameraModel truth = sim::default_scene().camera;
  const CheckerboardSpec board = standard_board();
  std::vector<BoardImage> images = standard_board_images(truth);
  BoardImage blank;
  blank.name = "lens_cap.png";
  blank.image = Image<std::uint16_t>(truth.width, truth.height, 12);
  images.insert(images.begin() + 3, blank);

  // PMD_CALIB_DEMO_DIR=dir writes the images for docs/calibration.md.
  if (const char* demo = std::getenv("PMD_CALIB_DEMO_DIR")) {
    for (const BoardImage& b : images) {
      ASSERT_TRUE(write_frame_png(std::string(demo) + "/" + b.name, b.image, 8).ok());
    }
  }
  const auto t0 = std::chrono::steady_clock::now();
  auto r = calibrate_camera(images, board);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(r.ok()) << r.error().message();
  const CameraCalibration& c = *r;
  std::printf("calibrate_camera: %.2f s, rms %.3f px\n", secs, c.rms_px);
  std::printf("fx %.3f (truth %.3f, std %.3f) fy %.3f (std %.3f) cx %.3f (%.3f, std %.3f) cy %.3f (%.3f, std %.3f)\n",
              c.camera.K(0, 0), truth.K(0, 0), c.std.fx, c.camera.K(1, 1), c.std.fy, c.camera.K(0, 2), truth.K(0, 2),
              c.std.cx, c.camera.K(1, 2), truth.K(1, 2), c.std.cy);
  std::printf("k1 %.5f (std %.5f) k2 %.4f (std %.4f) p1 %.6f p2 %.6f k3 %.3f (std %.3f)\n", c.camera.dist[0],
              c.std.dist[0], c.camera.dist[1], c.std.dist[1], c.camera.dist[2], c.camera.dist[3], c.camera.dist[4],
              c.std.dist[4]);
  // The image that did not detect is listed, in input order, not dropped.
  ASSERT_EQ(c.views.size(), images.size());
  EXPECT_FALSE(c.views[3].detected);
  ASSERT_EQ(c.undetected(), std::vector<std::string>{"lens_cap.png"});
  bool warned = false;
  for (const auto& w : c.warnings) warned |= w.find("lens_cap.png") != std::string::npos;
  EXPECT_TRUE(warned);

  EXPECT_LT(c.rms_px, 0.2);
  // Within 4 sigma of the reported uncertainty (and the uncertainty small).
  EXPECT_LT(std::abs(c.camera.K(0, 0) - truth.K(0, 0)), std::max(4 * c.std.fx, 0.5));
  EXPECT_LT(std::abs(c.camera.K(1, 1) - truth.K(1, 1)), std::max(4 * c.std.fy, 0.5));
  EXPECT_LT(std::abs(c.camera.K(0, 2) - truth.K(0, 2)), std::max(4 * c.std.cx, 0.5));
  EXPECT_LT(std::abs(c.camera.K(1, 2) - truth.K(1, 2)), std::max(4 * c.std.cy, 0.5));
  EXPECT_LT(c.std.fx, 2.0);
  EXPECT_GT(c.std.fx, 0.0);
  // The ray bundle: what the PMD geometry uses. A rigid rotation of the
  // camera frame is absorbed by the screen and mirror poses, so compare the
  // rays after the best rotation (Kabsch), as angles in pixels (times f).
  std::vector<Eigen::Vector3d> rt, rc;
  for (int y = 0; y < truth.height; y += 40)
    for (int x = 0; x < truth.width; x += 40) {
      rt.push_back(pixel_ray_camera(truth, Eigen::Vector2d(x, y)));
      rc.push_back(pixel_ray_camera(c.camera, Eigen::Vector2d(x, y)));
    }
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < rt.size(); ++i) H += rc[i] * rt[i].transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Matrix3d Rb = svd.matrixV() * svd.matrixU().transpose();
  double worst = 0, ss = 0;
  for (std::size_t i = 0; i < rt.size(); ++i) {
    const double a = std::acos(std::clamp((Rb * rc[i]).dot(rt[i]), -1.0, 1.0)) * truth.K(0, 0);
    worst = std::max(worst, a);
    ss += a * a;
  }
  std::printf("ray bundle vs truth after the best rotation: RMS %.3f px, max %.3f px\n",
              std::sqrt(ss / static_cast<double>(rt.size())), worst);
  EXPECT_LT(std::sqrt(ss / static_cast<double>(rt.size())), 0.05);

  // Square pixels: fx = fy exactly, the rest close to the free fit.
  CameraCalibrationOptions square;
  square.square_pixels = true;
  auto sq = calibrate_camera(images, board, square);
  ASSERT_TRUE(sq.ok()) << sq.error().message();
  std::printf("square pixels: fx = fy = %.3f (std %.3f), rms %.3f px\n", sq->camera.K(0, 0), sq->std.fx, sq->rms_px);
  EXPECT_EQ(sq->camera.K(0, 0), sq->camera.K(1, 1));
  EXPECT_GT(sq->std.fx, 0.0);
  EXPECT_LT(std::abs(sq->camera.K(0, 0) - truth.K(0, 0)), std::max(4 * sq->std.fx, 0.5));

  // The chain: the screen calibrated with these intrinsics (the inverse
  // method trusts them) against the one calibrated with the true ones.
  const sim::Scene rig = sim::default_scene();
  std::vector<PoseObservations> poses;
  const auto specs = twelve_poses();
  for (int k = 0; k < 12; ++k)
    poses.push_back(traced_observations(mirror_scene(rig, specs[static_cast<std::size_t>(k)]), 16, 0.02,
                                        700 + static_cast<std::uint64_t>(k), "pose" + std::to_string(k)));
  ScreenCalibrationOptions so;
  so.fit_sag = false;
  auto s_true = calibrate_screen(rig.camera, rig.screen, poses, so);
  auto s_board = calibrate_screen(c.camera, rig.screen, poses, so);
  ASSERT_TRUE(s_true.ok() && s_board.ok());
  // The camera frame is defined by the intrinsics (a principal point 0.5 px
  // off is a 0.01 deg rotation of it): compare in the truth's frame, through
  // the best rotation of the ray bundles above.
  const Eigen::Matrix3d R_aligned = Rb * s_board->screen.R_sc;
  const Eigen::Vector3d t_aligned = Rb * s_board->screen.t_sc;
  std::printf("screen pose with the board intrinsics: t error %.3f mm, rotation error %.4f deg in its own camera frame; "
              "%.3f mm, %.4f deg in the truth's (true intrinsics: %.4f mm, %.5f deg); residual RMS %.4f vs %.4f "
              "screen px\n",
              (s_board->screen.t_sc - rig.screen.t_sc).norm(), rotation_error_deg(s_board->screen.R_sc, rig.screen.R_sc),
              (t_aligned - rig.screen.t_sc).norm(), rotation_error_deg(R_aligned, rig.screen.R_sc),
              (s_true->screen.t_sc - rig.screen.t_sc).norm(), rotation_error_deg(s_true->screen.R_sc, rig.screen.R_sc),
              s_board->bundle.residuals[0].rms_px, s_true->bundle.residuals[0].rms_px);
  // The rotation meets the screen target; the translation (0.08 mm here)
  // follows the intrinsics' errors and is reported (keeping only the mirror
  // pixels inside the region the board corners covered made it worse, 0.13
  // mm, in a trial). What it costs a measurement is asserted on the
  // reference sphere (ReferenceSphere.WholeChainFromCheckerboardImages).
  EXPECT_LE(rotation_error_deg(R_aligned, rig.screen.R_sc), 0.005);
}

}  // namespace
}  // namespace pmd

namespace pmd {
namespace {

// Images of different sizes come from different camera settings: an error
// naming the odd one, before any detection. No image that detects: an
// error listing them.
TEST(CameraIntrinsics, BadInputNamesTheImages) {
  const CheckerboardSpec board{9, 6, 25.0};
  std::vector<BoardImage> imgs(3);
  for (std::size_t i = 0; i < imgs.size(); ++i) {
    imgs[i].name = "img" + std::to_string(i) + ".png";
    imgs[i].image = Image<std::uint16_t>(64, 48, 100);
  }
  imgs[2].image = Image<std::uint16_t>(80, 48, 100);
  auto r = calibrate_camera(imgs, board);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "img2.png");
  EXPECT_NE(r.error().reason.find("camera settings"), std::string::npos);
  imgs.pop_back();
  r = calibrate_camera(imgs, board);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().code, ErrorCode::kDegenerate);
  EXPECT_NE(r.error().reason.find("not detected: img0.png, img1.png"), std::string::npos) << r.error().message();
  EXPECT_FALSE(calibrate_camera(imgs, CheckerboardSpec{6, 6, 25.0}).ok());  // square boards are ambiguous
  EXPECT_FALSE(calibrate_camera(imgs, CheckerboardSpec{9, 6, 0.0}).ok());
}

}  // namespace
}  // namespace pmd
