// Section 3 steps 2-3 on simulated truth: the paper's section 6.1 rig,
// 3 to 12 flat-mirror poses, exact correspondences traced through each
// mirror plus phase noise of 0.02 screen px (calib_sim.hpp).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include <gtest/gtest.h>

#include "calib_sim.hpp"
#include "metrology/calibration/screen_calibration.hpp"

namespace pmd {
namespace {
using namespace calibtest;

constexpr double kNoisePx = 0.02;

struct Truth {
  sim::Scene rig = sim::default_scene();
  std::vector<PoseObservations> poses;
  std::vector<MirrorPlane> mirrors;
  Truth(int n, int stride, std::uint64_t seed = 100, std::vector<MirrorPoseSpec> specs = twelve_poses()) {
    for (int k = 0; k < n; ++k) {
      const sim::Scene s = mirror_scene(rig, specs[static_cast<std::size_t>(k)]);
      poses.push_back(traced_observations(s, stride, kNoisePx, seed + static_cast<std::uint64_t>(k), "pose" + std::to_string(k)));
      mirrors.push_back(true_mirror(s));
    }
  }
};

struct Errors {
  double t_mm = 0, rot_deg = 0, normal_deg = 0, distance_mm = 0;
};

Errors errors(const Truth& tr, const ScreenModel& screen, const std::vector<MirrorPlane>& mirrors) {
  Errors e;
  e.t_mm = (screen.t_sc - tr.rig.screen.t_sc).norm();
  e.rot_deg = rotation_error_deg(screen.R_sc, tr.rig.screen.R_sc);
  for (std::size_t k = 0; k < mirrors.size(); ++k) {
    e.normal_deg = std::max(e.normal_deg, normal_error_deg(mirrors[k].normal_c, tr.mirrors[k].normal_c));
    e.distance_mm = std::max(e.distance_mm, std::abs(mirrors[k].distance_mm - tr.mirrors[k].distance_mm));
  }
  return e;
}

// Must show: 3 to 12 poses, 0.02 px phase noise: screen translation
// <= 0.05 mm, rotation <= 0.005 deg, mirror normals <= 0.005 deg; the
// intrinsics unchanged by the inverse adjustment. Default options (sag
// fitted: the true panel is flat, so the fitted sag must stay ~0).
class PoseCount : public ::testing::TestWithParam<int> {};

TEST_P(PoseCount, MeetsTheAccuracyTargetsWithDefaultOptions) {
  const int n = GetParam();
  const Truth tr(n, 8);
  const auto t0 = std::chrono::steady_clock::now();
  auto r = calibrate_screen(tr.rig.camera, tr.rig.screen, tr.poses);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(r.ok()) << r.error().message();
  ScreenModel closed = tr.rig.screen;
  closed.R_sc = r->closed_form->R_sc;
  closed.t_sc = r->closed_form->t_sc;
  const Errors cf = errors(tr, closed, r->closed_form->mirrors);
  const Errors e = errors(tr, r->screen, r->mirrors);
  const BundleUncertainty& U = r->bundle.uncertainty;
  std::printf("%2d poses: closed form t %.4f mm rot %.5f deg n %.5f deg | adjusted t %.5f mm rot %.6f deg n %.6f deg "
              "d %.5f mm | 1-sigma t %.5f mm rot %.6f deg n %.6f deg | sag degree %d | %.2f s\n",
              n, cf.t_mm, cf.rot_deg, cf.normal_deg, e.t_mm, e.rot_deg, e.normal_deg, e.distance_mm,
              U.screen_translation_mm.norm(), U.screen_rotation_deg.norm(), U.mirror_normal_deg[0],
              r->sag_degree, secs);
  EXPECT_LE(e.t_mm, 0.05);
  EXPECT_LE(e.rot_deg, 0.005);
  EXPECT_LE(e.normal_deg, 0.005);
  // The reported uncertainty is honest: errors within 5 sigma.
  EXPECT_LE(e.t_mm, 5 * U.screen_translation_mm.norm() + 1e-4);
  // Intrinsics held fixed: bit for bit.
  EXPECT_EQ(r->camera.K, tr.rig.camera.K);
  EXPECT_EQ(r->camera.dist, tr.rig.camera.dist);
  // A flat panel: the information criterion declines every sag model, so
  // noise is not fitted as panel deformation.
  EXPECT_EQ(r->sag_degree, 0);
  EXPECT_FALSE(r->screen.sag.has_value());
  ASSERT_FALSE(r->sag_models.empty());
  for (const auto& m : r->sag_models)
    if (m.degree > 0) {
      EXPECT_GT(m.bic, r->sag_models.front().bic) << "degree " << m.degree;
    }
  // Residuals at the noise floor: |r| RMS = sqrt(2) * 0.02 px.
  for (const PoseResiduals& p : r->bundle.residuals) EXPECT_NEAR(p.rms_px, std::sqrt(2.0) * kNoisePx, 0.004) << p.name;
}

INSTANTIATE_TEST_SUITE_P(ThreeToTwelve, PoseCount, ::testing::Values(3, 6, 12));

// Fig. 18a: a start 300 mm (and 8 deg, mirrors 3 deg / 40 mm) off the
// truth converges to the same answer as the closed-form start.
TEST(ScreenCalibration, ConvergesFrom300mmOff) {
  const Truth tr(12, 12);
  ScreenCalibrationOptions base;
  base.fit_sag = false;
  auto ref = calibrate_screen(tr.rig.camera, tr.rig.screen, tr.poses, base);
  ASSERT_TRUE(ref.ok()) << ref.error().message();

  ScreenCalibrationOptions o = base;
  ScreenModel init = tr.rig.screen;
  init.t_sc += Eigen::Vector3d(200, -150, 160);
  init.R_sc = Eigen::AngleAxisd(deg2rad(8), Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix() * init.R_sc;
  o.initial_screen = init;
  for (const MirrorPlane& m0 : tr.mirrors) {
    MirrorPlane m = m0;
    m.normal_c = (Eigen::AngleAxisd(deg2rad(3), Eigen::Vector3d::UnitX()) * m.normal_c).normalized();
    m.distance_mm += 40;
    o.initial_mirrors.push_back(m);
  }
  const double off = (init.t_sc - tr.rig.screen.t_sc).norm();
  ASSERT_GT(off, 290.0);
  // The start's residuals: hundreds of mm, as in Fig. 18a.
  const auto start_res = inverse_ray_residuals(tr.rig.camera, init, o.initial_mirrors, tr.poses);
  const PoseResiduals s0 = residual_stats("start", start_res[0], init);
  auto r = calibrate_screen(tr.rig.camera, tr.rig.screen, tr.poses, o);
  ASSERT_TRUE(r.ok()) << r.error().message();
  const Errors e = errors(tr, r->screen, r->mirrors);
  const double dt = (r->screen.t_sc - ref->screen.t_sc).norm();
  const double dr = rotation_error_deg(r->screen.R_sc, ref->screen.R_sc);
  std::printf("start %.1f mm off (pose 0 residual RMS %.1f mm): end t err %.5f mm, rot %.6f deg; "
              "vs closed-form start: %.2g mm, %.2g deg\n",
              off, s0.rms_mm, e.t_mm, e.rot_deg, dt, dr);
  EXPECT_GT(s0.rms_mm, 100.0);
  EXPECT_LT(dt, 1e-4);
  EXPECT_LT(dr, 1e-6);
  EXPECT_LE(e.t_mm, 0.05);
  EXPECT_LE(e.rot_deg, 0.005);
  EXPECT_LE(e.normal_deg, 0.005);
}

// One mirror pose: reported as under-determined, never returned as valid;
// the same for two (a one-parameter family, Fig. 3).
TEST(ScreenCalibration, OneOrTwoPosesAreUnderDetermined) {
  for (int n : {1, 2}) {
    const Truth tr(n, 16);
    // Closed form: refuses up front.
    auto a = calibrate_screen(tr.rig.camera, tr.rig.screen, tr.poses);
    ASSERT_FALSE(a.ok());
    EXPECT_EQ(a.error().code, ErrorCode::kDegenerate);
    EXPECT_NE(a.error().message().find("under-determined"), std::string::npos) << a.error().message();
    // Even from a start next to the truth, the adjustment finds the rank
    // deficiency and refuses.
    ScreenCalibrationOptions o;
    o.fit_sag = false;
    o.initial_screen = tr.rig.screen;
    o.initial_screen->t_sc += Eigen::Vector3d(5, -5, 5);
    o.initial_mirrors = tr.mirrors;
    auto b = calibrate_screen(tr.rig.camera, tr.rig.screen, tr.poses, o);
    ASSERT_FALSE(b.ok());
    EXPECT_EQ(b.error().code, ErrorCode::kDegenerate);
    EXPECT_NE(b.error().message().find("under-determined"), std::string::npos) << b.error().message();
    EXPECT_NE(b.error().message().find("pose0"), std::string::npos) << b.error().message();
    std::printf("%d pose(s): %s\n", n, b.error().message().c_str());
  }
}

// Nearly parallel poses (tilts within 0.2 deg): an error naming the poses,
// not a calibration.
TEST(ScreenCalibration, NearlyParallelPosesAreRefusedByName) {
  const std::vector<MirrorPoseSpec> specs{{0, 0, 0}, {0.1, 0.05, 10}, {-0.1, 0.1, -10}};
  const Truth tr(3, 16, 7, specs);
  auto r = calibrate_screen(tr.rig.camera, tr.rig.screen, tr.poses);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().code, ErrorCode::kDegenerate);
  EXPECT_NE(r.error().message().find("nearly parallel"), std::string::npos) << r.error().message();
  EXPECT_NE(r.error().message().find("pose0, pose1, pose2"), std::string::npos) << r.error().message();
  // Tilted about one axis only: the normals are coplanar.
  const std::vector<MirrorPoseSpec> single{{0, 0, 0}, {4, 0, 5}, {-4, 0, -5}, {2, 0, 8}};
  const Truth t2(4, 16, 9, single);
  auto r2 = calibrate_screen(t2.rig.camera, t2.rig.screen, t2.poses);
  ASSERT_FALSE(r2.ok());
  EXPECT_NE(r2.error().message().find("single axis"), std::string::npos) << r2.error().message();
}

// A NaN-only decode (mirror removed, panel off): an error naming the pose.
TEST(ScreenCalibration, NanOnlyDecodeIsAnErrorNamingThePose) {
  const CameraModel cam = sim::default_scene().camera;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const Image<float> u(cam.width, cam.height, nan), v(cam.width, cam.height, nan);
  auto o = observations_from_maps(u, v, "datasets/pose_07", 3840, 2160);
  ASSERT_FALSE(o.ok());
  EXPECT_EQ(o.error().field, "datasets/pose_07");
  EXPECT_NE(o.error().reason.find("NaN-only"), std::string::npos);
  // An empty pose handed to the calibration directly.
  Truth tr(3, 16);
  tr.poses[1].pixel.clear();
  tr.poses[1].uv.clear();
  auto r = calibrate_screen(tr.rig.camera, tr.rig.screen, tr.poses);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "pose1");
}

// The analytic Jacobian (the default) and Ceres' automatic derivatives give
// the same adjustment, with and without the joint sag term.
TEST(ScreenCalibration, AnalyticJacobianMatchesAutodiff) {
  sim::Scene rig = sim::default_scene();
  rig.screen.sag = injected_sag(rig.screen, 1.0);
  std::vector<PoseObservations> poses;
  std::vector<MirrorPlane> start;
  const auto specs = twelve_poses();
  for (int k = 0; k < 4; ++k) {
    const sim::Scene s = mirror_scene(rig, specs[static_cast<std::size_t>(k)]);
    // std::string("p").append(...), not "p" + std::string&&: GCC 12's
    // -Wrestrict false positive at -O3 (GCC bug 105329).
    poses.push_back(traced_observations(s, 24, kNoisePx, 50 + static_cast<std::uint64_t>(k),
                                        std::string("p").append(std::to_string(k))));
    MirrorPlane m = true_mirror(s);
    m.distance_mm += 2;
    start.push_back(m);
  }
  ScreenModel s0 = rig.screen;
  s0.sag.reset();
  s0.t_sc += Eigen::Vector3d(3, -2, 4);
  for (int degree : {0, 4}) {
    BundleOptions a, b;
    a.sag_degree = b.sag_degree = degree;
    b.autodiff = true;
    auto ra = bundle_adjust(rig.camera, s0, start, poses, a);
    auto rb = bundle_adjust(rig.camera, s0, start, poses, b);
    ASSERT_TRUE(ra.ok() && rb.ok());
    EXPECT_LT((ra->screen.t_sc - rb->screen.t_sc).norm(), 1e-7) << degree;
    EXPECT_LT(rotation_error_deg(ra->screen.R_sc, rb->screen.R_sc), 1e-8) << degree;
    for (std::size_t k = 0; k < start.size(); ++k)
      EXPECT_NEAR(ra->mirrors[k].distance_mm, rb->mirrors[k].distance_mm, 1e-7);
    EXPECT_NEAR(ra->uncertainty.screen_translation_mm.norm(), rb->uncertainty.screen_translation_mm.norm(),
                1e-6 * ra->uncertainty.screen_translation_mm.norm());
    for (std::size_t k = 0; k < ra->sag_coefficients.size(); ++k)
      EXPECT_NEAR(ra->sag_coefficients[k], rb->sag_coefficients[k], 1e-8);
  }
}

// mrcal's test: the reported 1-sigma agrees with the scatter of solutions
// over independent noise draws.
TEST(ScreenCalibration, ReportedUncertaintyMatchesMonteCarlo) {
  const int trials = std::getenv("MC_TRIALS") ? std::atoi(std::getenv("MC_TRIALS")) : 24;
  std::vector<Eigen::Vector3d> t;
  Eigen::Vector3d reported = Eigen::Vector3d::Zero();
  ScreenCalibrationOptions o;
  o.fit_sag = false;
  o.coarse_factor = 1;
  for (int i = 0; i < trials; ++i) {
    const Truth tr(4, 32, 1000 + 10 * static_cast<std::uint64_t>(i));
    auto r = calibrate_screen(tr.rig.camera, tr.rig.screen, tr.poses, o);
    ASSERT_TRUE(r.ok()) << r.error().message();
    t.push_back(r->screen.t_sc - tr.rig.screen.t_sc);
    reported += r->bundle.uncertainty.screen_translation_mm / trials;
  }
  Eigen::Vector3d mean = Eigen::Vector3d::Zero(), var = Eigen::Vector3d::Zero();
  for (const auto& v : t) mean += v / trials;
  for (const auto& v : t) var += (v - mean).cwiseAbs2() / (trials - 1);
  const Eigen::Vector3d empirical = var.cwiseSqrt();
  std::printf("screen translation 1-sigma: reported (%.5f %.5f %.5f) mm, Monte Carlo (%.5f %.5f %.5f) mm\n",
              reported.x(), reported.y(), reported.z(), empirical.x(), empirical.y(), empirical.z());
  for (int k = 0; k < 3; ++k) {
    // 24 trials: the sample std is within +-40 % of the true one (~3 sigma).
    EXPECT_GT(empirical(k), 0.55 * reported(k)) << k;
    EXPECT_LT(empirical(k), 1.6 * reported(k)) << k;
  }
}

// The time of the twelve-pose calibration with sag (target <= 60 s) is
// measured by tests/bench/calibration/bench_calibration, not asserted here:
// a loaded or sanitized build must not fail a correct calibration.

}  // namespace
}  // namespace pmd
