// Item 7, the verification step (paper section 6.1, Fig. 20): a concave
// 500 mm-radius, 150 mm reference sphere, rendered through the simulated
// section 6.1 rig whose panel sags by 3.8 mm PV (Fig. 19), decoded and
// reconstructed (RC, SLIH, 0.5 mm grid) with the geometry the calibration
// measured: screen pose and sag from twelve mirror poses, the stage frame
// from a reference flat. Nothing of the simulated truth reaches the
// reconstruction except, in the first test, the camera intrinsics
// (the last test calibrates those from checkerboard images too).
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

#include "board_sim.hpp"
#include "pmd-lab/plot_files.hpp"
#include "calib_sim.hpp"
#include "metrology/analysis/maps.hpp"
#include "metrology/calibration/screen_calibration.hpp"
#include "metrology/calibration/stage.hpp"
#include "metrology/analysis/verification.hpp"
#include "pipeline/measure.hpp"
#include "sim/render.hpp"

namespace pmd {
namespace {
using namespace calibtest;

constexpr double kRadiusMm = 500.0, kApertureMm = 150.0, kEdgeExclusionMm = 3.0;
constexpr double kSphereRigFlatThicknessMm = 10.0;

// The rig, its measurements (mirror poses traced with 0.02 screen px of
// phase noise; the flat and the sphere rendered with 0.3 % read noise).
struct Bench {
  sim::Scene rig = sim::default_scene(kApertureMm);
  ScreenModel panel;  // what the calibration is told: size and pitch, no sag
  std::vector<PoseObservations> poses;
  DecodeResult flat, sphere;
  Bench() {
    rig.screen.sag = injected_sag(rig.screen, 3.8);
    panel = rig.screen;
    panel.sag.reset();
    const auto specs = twelve_poses();
    for (int k = 0; k < 12; ++k)
      poses.push_back(traced_observations(mirror_scene(rig, specs[static_cast<std::size_t>(k)]), 8, 0.02,
                                          900 + static_cast<std::uint64_t>(k), "pose" + std::to_string(k)));
    sim::Scene f = rig;
    f.surface = std::make_shared<sim::Plane>(kSphereRigFlatThicknessMm, 0.0, 0.0);
    f.wafer.diameter_mm = 300.0;
    f.wafer.notch = true;
    f.render.read_noise_fs = 0.003;
    f.render.seed = 91;
    flat = render_and_decode(f);
    sim::Scene s = rig;
    s.surface = std::make_shared<sim::Sphere>(kRadiusMm, 0.0);  // concave: centre above
    s.wafer.diameter_mm = kApertureMm;
    s.wafer.notch = false;
    s.render.read_noise_fs = 0.003;
    s.render.seed = 92;
    sphere = render_and_decode(s);
  }
};

const Bench& bench() {
  static const Bench b;
  return b;
}

// A full calibration with the given intrinsics (their world pose unused):
// screen pose and sag, then the stage frame from the flat.
struct Calibrated {
  CameraModel camera;  // intrinsics as given, pose from the stage calibration
  ScreenModel screen;
};

// A step that fails ends the test (gtest reports the exception).
template <typename T>
T& must(Expected<T>& e, const char* what) {
  if (!e.ok()) throw std::runtime_error(std::string(what) + ": " + e.error().message());
  return *e;
}

Calibrated calibrate(const CameraModel& intrinsics) {
  const Bench& b = bench();
  auto sc_or = calibrate_screen(intrinsics, b.panel, b.poses);
  const ScreenCalibration& sc = must(sc_or, "calibrate_screen");
  auto st_or = calibrate_stage(sc.camera, sc.screen, stage_observation("flat", b.flat, kSphereRigFlatThicknessMm));
  const StageCalibration& st = must(st_or, "calibrate_stage");
  Calibrated c{sc.camera, sc.screen};
  c.camera.R_wc = st.R_wc;
  c.camera.t_wc = st.t_wc;
  return c;
}

// PMD_CALIB_DEMO_DIR=dir writes the residual maps for docs/calibration.md.
void write_demo_picture(const SphereVerification& v, const char* what, const char* file) {
  const char* dir = std::getenv("PMD_CALIB_DEMO_DIR");
  if (!dir || !file) return;
  HeatmapOptions o;
  o.wafer_diameter_mm = kApertureMm;
  o.title = std::string("reference sphere residual, ") + what;
  o.unit = "um";
  o.scale = 1000.0;
  o.symmetric = true;
  o.width_px = 480;
  ASSERT_TRUE(write_heatmap_png(v.residual_mm, o, std::string(dir) + "/" + file).ok());
}

SphereVerification measure(const char* what, const CameraModel& camera, const ScreenModel& screen,
                           const char* demo_file = nullptr) {
  ProcessOptions o;
  o.diameter_mm = kApertureMm;
  o.grid_mm = 0.5;
  auto m = process_decoded(bench().sphere, camera, screen, o);
  auto v_or = verify_reference_sphere(apply_edge_exclusion(must(m, what).height, kApertureMm, kEdgeExclusionMm),
                                      kRadiusMm);
  SphereVerification& v = must(v_or, what);
  std::printf("%s: radius %.3f mm (%+.4f %%), residual PV %.4f um, RMS %.4f um, %zu nodes, %s\n", what,
              v.fit.radius_mm, v.radius_error_pct, v.pv_um, v.rms_um, v.fit.samples,
              v.passed() ? "passes" : v.failures.front().c_str());
  write_demo_picture(v, what, demo_file);
  return std::move(v);
}

// Must show: radius within 0.1 %, residual PV <= 0.48 um with the
// compensation, and measurably worse without it.
TEST(ReferenceSphere, WithSagCompensationMeetsThePaper) {
  const Bench& b = bench();
  const SphereVerification truth = measure("true geometry", b.rig.camera, b.rig.screen);
  const Calibrated c = calibrate(b.rig.camera);
  const SphereVerification with = measure("calibrated, sag compensated", c.camera, c.screen, "sphere_residual.png");
  EXPECT_TRUE(with.passed());
  EXPECT_LE(std::abs(with.radius_error_pct), 0.1);
  EXPECT_LE(with.pv_um, 0.48);
  EXPECT_LE(with.rms_um, 0.045);
  // The calibration costs little against the true geometry (phase noise only).
  EXPECT_LE(with.pv_um, 3.0 * truth.pv_um + 0.05);

  // Sag compensation off in the reconstruction, the same calibration
  // otherwise (the paper's Fig. 20e against 20f).
  ScreenModel flat_panel = c.screen;
  flat_panel.sag.reset();
  const SphereVerification without = measure("calibrated, sag compensation off", c.camera, flat_panel,
                                                "sphere_residual_without_sag.png");
  EXPECT_GT(without.pv_um, 5.0 * with.pv_um);
  EXPECT_GT(without.rms_um, 5.0 * with.rms_um);
  EXPECT_GT(std::abs(without.radius_error_pct), 5.0 * std::abs(with.radius_error_pct));
  EXPECT_FALSE(without.passed());
}

// The whole chain: intrinsics from the 25 simulated checkerboard views too.
// Camera ray errors enter every slope at half their angle (0.02 px is
// ~4e-6 rad, a few tenths of a micrometre over the 150 mm sphere), so this
// is where the quality of step 1 shows.
TEST(ReferenceSphere, WholeChainFromCheckerboardImages) {
  const CameraModel truth = bench().rig.camera;
  const auto& images = standard_board_images(truth);
  auto cam = calibrate_camera(images, standard_board());
  ASSERT_TRUE(cam.ok()) << cam.error().message();
  const Calibrated c = calibrate(cam->camera);
  const SphereVerification v = measure("whole chain (board intrinsics)", c.camera, c.screen,
                                        "sphere_residual_board_camera.png");
  std::printf("board intrinsics: fx %+.3f px, cx %+.3f px, cy %+.3f px off\n", cam->camera.K(0, 0) - truth.K(0, 0),
              cam->camera.K(0, 2) - truth.K(0, 2), cam->camera.K(1, 2) - truth.K(1, 2));
  EXPECT_TRUE(v.passed());
  EXPECT_LE(std::abs(v.radius_error_pct), 0.1);
  EXPECT_LE(v.pv_um, 0.48);
}

TEST(ReferenceSphere, BadToleranceOrRadiusNamesTheField) {
  Map m(Grid{-5, -5, 1, 1, 10, 10});
  for (int j = 0; j < 10; ++j)
    for (int i = 0; i < 10; ++i) m(i, j) = 0.001 * (i * i + j * j);
  EXPECT_EQ(verify_reference_sphere(m, 0.0).error().field, "nominal_radius_mm");
  EXPECT_EQ(verify_reference_sphere(m, NAN).error().field, "nominal_radius_mm");
  SphereTolerance t;
  t.max_pv_um = -1;
  EXPECT_EQ(verify_reference_sphere(m, 500.0, t).error().field, "max_pv_um");
  // Concave data against a convex nominal: a sign failure, not a radius error.
  auto v = verify_reference_sphere(m, -500.0);
  ASSERT_TRUE(v.ok());
  ASSERT_FALSE(v->passed());
  EXPECT_NE(v->failures.front().find("other sign"), std::string::npos);
  ASSERT_EQ(v->exceeded.size(), v->failures.size());  // one name per failure line
  EXPECT_EQ(v->exceeded.front(), "max_radius_error_pct");
  EXPECT_FALSE(verify_reference_sphere(Map(Grid{-5, -5, 1, 1, 10, 10}), 500.0).ok());  // no valid node
}

}  // namespace
}  // namespace pmd
