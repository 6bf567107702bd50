// Calibration accuracy through the optical forward model.
// Five mirror poses rendered (1920x1200, 12 bit, lens blur 0.8 px, read
// noise 0.3 % of full scale) and decoded, on two rig geometries, then the
// whole screen calibration (closed form, inverse ray-trace adjustment, sag
// model selection) against the simulator's truth. The targets are the
// issue's: screen translation <= 0.02 mm, rotation <= 0.001 deg, every
// mirror normal <= 0.001 deg. Then the whole chain, intrinsics from
// rendered board images refined jointly with the mirror data
// (metrology/calibration/joint.hpp), to the 0.05 mm; and the joint
// adjustment alone from a perturbed start on exact geometry.
#include <chrono>
#include <cmath>
#include <cstdio>

#include <random>

#include <gtest/gtest.h>

#include "board_sim.hpp"
#include "calib_sim.hpp"
#include "metrology/calibration/joint.hpp"
#include "metrology/calibration/screen_calibration.hpp"
#include "metrology/fringe/decode.hpp"
#include "sim/rng.hpp"

namespace pmd {
namespace {
using namespace calibtest;

constexpr double kReadNoiseFs = 0.003;  // the 0.3 % intensity noise
constexpr double kMaxTranslationMm = 0.02;
constexpr double kMaxRotationDeg = 0.001;
constexpr double kMaxNormalDeg = 0.001;

struct RenderedPoses {
  std::vector<PoseObservations> poses;
  std::vector<MirrorPlane> truth;
};

// The first `count` of the twelve test poses (any prefix of three or more
// is tilted about both axes), rendered with their own noise seeds and
// decoded; correspondences every `stride` pixels.
RenderedPoses render_poses(const sim::Scene& rig, int count, int stride, std::uint64_t seed) {
  RenderedPoses out;
  const auto specs = twelve_poses();
  for (int k = 0; k < count; ++k) {
    sim::Scene s = mirror_scene(rig, specs[static_cast<std::size_t>(k)]);
    s.render.read_noise_fs = kReadNoiseFs;
    s.render.seed = seed + static_cast<std::uint64_t>(k);
    const DecodeResult d = render_and_decode(s);
    ObservationOptions oo;
    oo.stride_px = stride;
    PoseObservations o =
        test::must(observations_from_decode(d, "pose" + std::to_string(k), rig.screen.width_px, rig.screen.height_px, oo),
                   "observations");
    // The decode's own error against the traced truth: RMS and mean (a
    // mean is a bias that no number of pixels averages away).
    const sim::Tracer tracer(s);
    double ss = 0;
    Eigen::Vector2d sum(0, 0);
    int n = 0;
    for (std::size_t i = 0; i < o.size(); i += 5) {
      const auto t = tracer.trace(o.pixel[i]);
      if (!t || !t->on_panel) continue;
      const Eigen::Vector2d e = o.uv[i] - t->uv;
      ss += e.squaredNorm();
      sum += e;
      ++n;
    }
    std::printf("  pose %d: %zu correspondences, decoded - traced RMS %.4f screen px, mean (%.5f, %.5f)\n", k,
                o.size(), std::sqrt(ss / std::max(n, 1)), sum.x() / std::max(n, 1), sum.y() / std::max(n, 1));
    out.poses.push_back(std::move(o));
    out.truth.push_back(true_mirror(s));
  }
  return out;
}

struct PoseErrors {
  double t_mm = 0, rot_deg = 0, normal_deg = 0;
};

PoseErrors errors(const ScreenCalibration& r, const sim::Scene& rig, const std::vector<MirrorPlane>& truth) {
  PoseErrors e;
  e.t_mm = (r.screen.t_sc - rig.screen.t_sc).norm();
  e.rot_deg = rotation_error_deg(r.screen.R_sc, rig.screen.R_sc);
  for (std::size_t k = 0; k < truth.size(); ++k)
    e.normal_deg = std::max(e.normal_deg, normal_error_deg(r.mirrors[k].normal_c, truth[k].normal_c));
  return e;
}

// The central w x h pixels of the rig's camera (the principal point moves
// with the crop): the same geometry, fewer pixels to render.
[[maybe_unused]] sim::Scene crop_camera(sim::Scene s, int w, int h) {
  s.camera.K(0, 2) -= 0.5 * (s.camera.width - w);
  s.camera.K(1, 2) -= 0.5 * (s.camera.height - h);
  s.camera.width = w;
  s.camera.height = h;
  return s;
}

void expect_accurate(sim::Scene rig, const char* name, std::uint64_t seed) {
#ifdef __SANITIZE_ADDRESS__
  // Rendering 48 frames of 1920x1200 per pose is many times slower under
  // ASan: there three poses on the central 960 x 600 pixels, every 8th
  // pixel. They see a quarter of the mirror and have a 40th of the
  // correspondences of the full case,
  // so their statistical error is several times larger; the issue's
  // tolerances are asserted on the full case (the plain build) only, the
  // sanitized run checks the same code path against the calibration targets of docs/calibration.md.
  constexpr int kPoses = 3, kStride = 8;
  constexpr double kT = 0.05, kR = 0.005, kN = 0.005;
  rig = crop_camera(rig, 960, 600);
#else
  // Every 4th pixel: the adjustment's statistical error at 0.3 % noise is
  // then a quarter of the tolerances (measured, docs/calibration.md).
  constexpr int kPoses = 5, kStride = 4;
  constexpr double kT = kMaxTranslationMm, kR = kMaxRotationDeg, kN = kMaxNormalDeg;
#endif
  const auto t0 = std::chrono::steady_clock::now();
  std::printf("%s:\n", name);
  const RenderedPoses rp = render_poses(rig, kPoses, kStride, seed);
  const double render_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  auto r = calibrate_screen(rig.camera, rig.screen, rp.poses);
  ASSERT_TRUE(r.ok()) << r.error().message();
  const PoseErrors e = errors(*r, rig, rp.truth);
  const BundleUncertainty& U = r->bundle.uncertainty;
  double n_sd = 0;
  for (double v : U.mirror_normal_deg) n_sd = std::max(n_sd, v);
  std::printf("%s, %d poses, stride %d: screen t %.4f mm (1-sigma %.4f), rotation %.5f deg (1-sigma %.5f), worst normal %.5f deg "
              "(1-sigma %.5f); residual RMS %.4f screen px; sag degree %d; render+decode %.1f s, calibration %.2f s; "
              "correlated residuals: variance x%.2f over %d clusters\n",
              name, kPoses, kStride, e.t_mm, U.screen_translation_mm.norm(), e.rot_deg, U.screen_rotation_deg.norm(),
              e.normal_deg, n_sd, r->bundle.residuals[0].rms_px, r->sag_degree, render_s, r->time_s, U.correlation_inflation, U.clusters);
  EXPECT_LE(e.t_mm, kT) << name;
  EXPECT_LE(e.rot_deg, kR) << name;
  EXPECT_LE(e.normal_deg, kN) << name;
  EXPECT_EQ(r->sag_degree, 0) << name << ": the panels are flat; a fitted sag would be noise";
}

TEST(CalibrationAccuracy, FiveRenderedPosesSection61Rig) {
  expect_accurate(sim::default_scene(), "section 6.1 rig (camera 700 mm at 25 deg, panel 400 mm)", 1000);
}

TEST(CalibrationAccuracy, FiveRenderedPosesSecondRig) {
  // Closer camera at a steeper angle, farther panel turned 10 deg off the
  // specular ray: different magnification, incidence and lever arms.
  expect_accurate(rig_geometry(600.0, 32.0, 460.0, 10.0), "second rig (camera 600 mm at 32 deg, panel 460 mm, 10 deg)",
                  2000);
}

// The whole chain: intrinsics from 25 rendered checkerboard views, then
// the screen from the five rendered mirror poses through those
// intrinsics, then both refined jointly. The screen translation through
// the board intrinsics alone is 0.078 mm off (docs/calibration.md); the
// issue's target is 0.05 mm.
TEST(CalibrationAccuracy, WholeChainJointBoardAndMirrorRefinement) {
  const sim::Scene rig = sim::default_scene();
#ifdef __SANITIZE_ADDRESS__
  // 25 board images and five mirror poses of 1920 x 1200 take many minutes
  // under ASan: there three mirror poses and the 10 spread board views on
  // the full sensor. Fewer views leave the intrinsics (and so the screen)
  // worse determined; the 0.05 mm target is asserted in the plain build,
  // the sanitized run checks the joint adjustment's code path and that it
  // does not make the screen worse.
  constexpr int kPoses = 3;
  const bool full = false;
#else
  constexpr int kPoses = 5;
  const bool full = true;
#endif
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<BoardImage> images;
  if (full) {
    images = standard_board_images(rig.camera);
  } else {
    const RayMap map(rig.camera);
    std::uint64_t seed = 1;
    for (const auto& [R, t] : board_poses(standard_board()))
      images.push_back(render_board(map, standard_board(), R, t, seed, "board_" + std::to_string(seed) + ".png")), ++seed;
  }
  const double images_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const CameraCalibration cam = test::must(calibrate_camera(images, standard_board()), "camera calibration");
  const double camera_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() - images_s;
  const RenderedPoses rp = render_poses(rig, kPoses, 8, 1000);
  const double prep_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ScreenCalibrationOptions so;
  so.fit_sag = false;  // the panel is flat (FiveRenderedPoses* select no sag on it)
  const ScreenCalibration scr = test::must(calibrate_screen(cam.camera, rig.screen, rp.poses, so), "screen calibration");
  const JointCalibration joint =
      test::must(refine_jointly(cam, scr.screen, scr.mirrors, scr.bundle.uncertainty.sigma0, rp.poses), "joint refinement");

  const RayAlignment a0 = align_rays(cam.camera, rig.camera), a1 = align_rays(joint.camera, rig.camera);
  const double t0_mm = (a0.R * scr.screen.t_sc - rig.screen.t_sc).norm();
  const double r0_deg = rotation_error_deg(a0.R * scr.screen.R_sc, rig.screen.R_sc);
  const double t1_mm = (a1.R * joint.screen.t_sc - rig.screen.t_sc).norm();
  const double r1_deg = rotation_error_deg(a1.R * joint.screen.R_sc, rig.screen.R_sc);
  double n1_deg = 0;
  for (std::size_t k = 0; k < rp.truth.size(); ++k)
    n1_deg = std::max(n1_deg, normal_error_deg(a1.R * joint.mirrors[k].normal_c, rp.truth[k].normal_c));
  const JointUncertainty& U = joint.uncertainty;
  std::printf("board intrinsics: fx %+.3f px, cx %+.3f px, cy %+.3f px off; rays %.4f px RMS, %.3f px max\n",
              cam.camera.K(0, 0) - rig.camera.K(0, 0), cam.camera.K(0, 2) - rig.camera.K(0, 2),
              cam.camera.K(1, 2) - rig.camera.K(1, 2), a0.rms_px, a0.max_px);
  std::printf("joint intrinsics: fx %+.3f px (1-sigma %.3f), cx %+.3f px (%.3f), cy %+.3f px (%.3f) off; rays %.4f px "
              "RMS, %.3f px max\n",
              joint.camera.K(0, 0) - rig.camera.K(0, 0), U.intrinsics[0], joint.camera.K(0, 2) - rig.camera.K(0, 2),
              U.intrinsics[2], joint.camera.K(1, 2) - rig.camera.K(1, 2), U.intrinsics[3], a1.rms_px, a1.max_px);
  std::printf("screen in the truth's camera frame, %d poses: board intrinsics t %.4f mm, R %.5f deg; joint t %.4f mm "
              "(1-sigma %.4f mm), R %.5f deg (1-sigma %.5f deg), worst normal %.5f deg; sigma0 %.3f (board %.4f px, "
              "screen %.5f mm), board RMS %.4f px, mirror residual %.4f screen px; %d iterations; images+render %.1f s, "
              "joint %.1f s (board images %.1f s, camera calibration %.1f s)\n",
              kPoses, t0_mm, r0_deg, t1_mm, U.screen_translation_mm.norm(), r1_deg, U.screen_rotation_deg.norm(), n1_deg,
              U.sigma0, joint.board_sigma_px, joint.screen_sigma_mm, joint.board_rms_px, joint.residuals[0].rms_px,
              joint.summary.iterations, prep_s, joint.summary.time_s, images_s, camera_s);
  EXPECT_TRUE(joint.summary.converged) << joint.summary.message;
  EXPECT_LE(t1_mm, full ? 0.05 : t0_mm);
  EXPECT_LE(r1_deg, full ? 0.005 : r0_deg);
  EXPECT_LE(a1.rms_px, a0.rms_px);
}

// The joint adjustment itself, on exact geometry: board corners projected
// with the true camera plus 0.02 px of noise, mirror correspondences traced
// with 0.02 screen px, and a start whose intrinsics are off by what a poor
// board calibration leaves (fx +1.5 px, cx -1 px, cy +0.8 px, k1 +0.003)
// and whose screen is 0.5 mm off. Converging back to the truth within its
// own reported uncertainty checks the derivatives through the inverse
// distortion (implicit function theorem) and the weighting. Cheap: no
// rendering, so the sanitized build runs it in full.
TEST(CalibrationAccuracy, JointRefinementRecoversPerturbedIntrinsics) {
  const sim::Scene rig = sim::default_scene();
  const CameraModel& truth = rig.camera;
  const CheckerboardSpec b = standard_board();
  CameraCalibration start;
  start.camera = truth;
  start.camera.K(0, 0) += 1.5;
  start.camera.K(0, 2) -= 1.0;
  start.camera.K(1, 2) += 0.8;
  start.camera.dist[0] += 0.003;
  constexpr double kCornerNoisePx = 0.02;
  start.rms_px = kCornerNoisePx * std::sqrt(2.0);
  sim::Rng rng(5);
  auto views = board_poses_filling(truth, b);
  const auto spread = board_poses(b);
  views.insert(views.end(), spread.begin(), spread.end());
  for (std::size_t v = 0; v < views.size(); ++v) {
    BoardCorners bc;
    bc.name = "view" + std::to_string(v);
    for (int j = 0; j < b.rows; ++j)
      for (int i = 0; i < b.cols; ++i) {
        const Eigen::Vector3d X(i * b.square_mm, j * b.square_mm, 0.0);
        bc.board_mm.push_back(X);
        bc.pixel.push_back(project_camera(truth, views[v].first * X + views[v].second) +
                           kCornerNoisePx * Eigen::Vector2d(rng.normal(), rng.normal()));
      }
    start.corners.push_back(std::move(bc));
    start.board_poses.push_back({views[v].first, views[v].second});
  }
  std::vector<PoseObservations> poses;
  std::vector<MirrorPlane> mirrors;
  const auto specs = twelve_poses();
  for (int k = 0; k < 5; ++k) {
    const sim::Scene s = mirror_scene(rig, specs[static_cast<std::size_t>(k)]);
    poses.push_back(traced_observations(s, 16, 0.02, 40 + static_cast<std::uint64_t>(k), "pose" + std::to_string(k)));
    mirrors.push_back(true_mirror(s));
  }
  ScreenModel screen = rig.screen;
  screen.t_sc += Eigen::Vector3d(0.3, -0.3, 0.3);
  const JointCalibration j =
      test::must(refine_jointly(start, screen, mirrors, 0.02 * rig.screen.pitch_u_mm, poses), "joint refinement");
  const JointUncertainty& U = j.uncertainty;
  const double dfx = j.camera.K(0, 0) - truth.K(0, 0), dcx = j.camera.K(0, 2) - truth.K(0, 2),
               dcy = j.camera.K(1, 2) - truth.K(1, 2), dk1 = j.camera.dist[0] - truth.dist[0];
  const Eigen::Vector3d dt = j.screen.t_sc - rig.screen.t_sc;
  std::printf("joint from a perturbed start: fx %+.4f (1-sigma %.4f), cx %+.4f (%.4f), cy %+.4f (%.4f) px, k1 %+.6f "
              "(%.6f); screen t (%+.4f, %+.4f, %+.4f) mm (1-sigma %.4f, %.4f, %.4f), R %.5f deg; sigma0 %.3f, %d "
              "iterations\n",
              dfx, U.intrinsics[0], dcx, U.intrinsics[2], dcy, U.intrinsics[3], dk1, U.intrinsics[4], dt.x(), dt.y(),
              dt.z(), U.screen_translation_mm.x(), U.screen_translation_mm.y(), U.screen_translation_mm.z(),
              rotation_error_deg(j.screen.R_sc, rig.screen.R_sc), U.sigma0, j.summary.iterations);
  EXPECT_TRUE(j.summary.converged) << j.summary.message;
  // The noise levels given are the true ones: sigma0 near 1.
  EXPECT_NEAR(U.sigma0, 1.0, 0.1);
  // Within 4 sigma of the truth (the reported uncertainty is honest).
  EXPECT_LT(std::abs(dfx), 4 * U.intrinsics[0]);
  EXPECT_LT(std::abs(dcx), 4 * U.intrinsics[2]);
  EXPECT_LT(std::abs(dcy), 4 * U.intrinsics[3]);
  EXPECT_LT(std::abs(dk1), 4 * U.intrinsics[4]);
  // (Every 16th pixel only: the screen's 1-sigma here is several times the
  // five rendered poses', so the 0.02 mm is not the bound here.)
  for (int i = 0; i < 3; ++i) EXPECT_LT(std::abs(dt(i)), 4 * U.screen_translation_mm(i)) << "t axis " << i;
}

// The reported uncertainty when the residuals are correlated: five poses rendered once, then ten times a fresh smooth error
// field added to every pose's decoded coordinates (0.05 screen px RMS,
// correlated over about 10 camera px, like a decode's structured error or
// a mirror's figure) and calibrated. Over the ten, the RMS of the screen
// translation's error against the RMS of its reported 1-sigma: within a
// factor 1.5 with the cluster-robust covariance; the independent-residual
// one (the same fits, its variance divided by the reported inflation)
// claims several times too much certainty, which is what this guards.
TEST(CalibrationUncertainty, TheReportedSigmaFollowsTheErrorWhenResidualsAreCorrelated) {
  const sim::Scene rig = sim::default_scene();
  constexpr int kRuns = 10, kStride = 8;
  const RenderedPoses rp = render_poses(rig, 5, kStride, 4000);
  std::mt19937_64 rng(77);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> uniform(0.0, 2 * M_PI);
  double err2 = 0, robust2 = 0, independent2 = 0;
  for (int run = 0; run < kRuns; ++run) {
    std::vector<PoseObservations> poses = rp.poses;
    for (PoseObservations& p : poses) {
      // A random Fourier field per axis, 64 waves with wave vectors drawn
      // from N(0, 1/L^2) per component: a Gaussian field of covariance
      // exp(-r^2 / 2 L^2), L = 10 camera px. Errors correlated over the
      // whole image (a pose's own offset) are not what clusters can see;
      // the number of poses averages those (docs/calibration.md "Uncertainty").
      constexpr int kWaves = 64;
      constexpr double kRms = 0.05, kLengthPx = 10.0;
      struct Wave { double kx, ky, phase, amp; };
      std::vector<Wave> wu, wv;
      for (auto* w : {&wu, &wv})
        for (int m = 0; m < kWaves; ++m) {
          const double kx = normal(rng) / kLengthPx, ky = normal(rng) / kLengthPx;
          w->push_back({kx, ky, uniform(rng), kRms * std::sqrt(2.0 / kWaves) * normal(rng)});
        }
      for (std::size_t i = 0; i < p.size(); ++i) {
        double du = 0, dv = 0;
        for (const Wave& w : wu) du += w.amp * std::cos(w.kx * p.pixel[i].x() + w.ky * p.pixel[i].y() + w.phase);
        for (const Wave& w : wv) dv += w.amp * std::cos(w.kx * p.pixel[i].x() + w.ky * p.pixel[i].y() + w.phase);
        p.uv[i] += Eigen::Vector2d(du, dv);
      }
    }
    auto r = calibrate_screen(rig.camera, rig.screen, poses);
    ASSERT_TRUE(r.ok()) << r.error().message();
    const BundleUncertainty& U = r->bundle.uncertainty;
    const double e = (r->screen.t_sc - rig.screen.t_sc).norm(), sr = U.screen_translation_mm.norm();
    const double si = sr / std::sqrt(U.correlation_inflation);
    std::printf("run %d: screen t error %.4f mm, reported 1-sigma %.4f mm (independent residuals: %.4f), inflation x%.1f over %d clusters\n",
                run, e, sr, si, U.correlation_inflation, U.clusters);
    err2 += e * e;
    robust2 += sr * sr;
    independent2 += si * si;
  }
  const double observed = std::sqrt(err2 / kRuns), reported = std::sqrt(robust2 / kRuns), independent = std::sqrt(independent2 / kRuns);
  std::printf("RMS over %d runs: error %.4f mm, reported %.4f mm (ratio %.2f), independent-residual %.4f mm (ratio %.2f)\n", kRuns,
              observed, reported, observed / reported, independent, observed / independent);
  EXPECT_LE(observed / reported, 1.5);
  EXPECT_GE(observed / reported, 1.0 / 1.5);
  EXPECT_GT(observed / independent, 1.5);  // the case the sandwich is for
}

}  // namespace
}  // namespace pmd
