// Paper section 4.2 / Table 1: RC versus OC on a simulated sphere.
//
// Rebuilt from the text; every assumption is listed in docs/accuracy.md:
// camera centre (180, 20, 400) mm looking at the origin, rolled 4 deg about
// its axis (the paper's Euler angles (180, 24, 4) deg put a camera there
// looking down at 24 deg); f = 12 mm, 3.5 um pixels, 720 x 720, no
// distortion; the screen is the plane z = 300 mm (0.1 mm "pixels"); the
// surface under test a concave sphere R = 250 mm, 150 mm diameter, apex at
// z = 0; initial heights z = 0; the reconstruction region 70 x 50 mm,
// sampled by 300 x 200 grid nodes (RC) or by the camera pixels that see it
// (OC). Screen coordinates are the exact ray-traced ones (no phase noise),
// so what is measured is the reconstruction strategy itself.
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "metrology/geometry/rotation.hpp"
#include "metrology/reconstruction/oc.hpp"
#include "metrology/reconstruction/rc.hpp"
#include "sim/scene.hpp"
#include "sim/trace.hpp"

namespace pmd {
namespace {

sim::Scene section42_scene() {
  sim::Scene s;
  s.camera.width = s.camera.height = 720;
  const double f_px = 12.0 / 0.0035;
  s.camera.K << f_px, 0, 359.5, 0, f_px, 359.5, 0, 0, 1;
  const Eigen::Vector3d eye(180, 20, 400);
  const Eigen::Matrix3d look = look_at_R(eye, {0, 0, 0}, {0, -1, 0});
  const Eigen::Matrix3d roll = Eigen::AngleAxisd(deg2rad(4.0), Eigen::Vector3d::UnitZ()).toRotationMatrix();
  s.camera.R_wc = roll * look;
  s.camera.t_wc = -s.camera.R_wc * eye;
  // Screen plane z = 300 mm, axes along world x and y, 0.1 mm pixels.
  s.screen.width_px = s.screen.height_px = 5000;
  s.screen.pitch_u_mm = s.screen.pitch_v_mm = 0.1;
  const Eigen::Vector3d origin_w(-400, -250, 300);
  s.screen.R_sc = s.camera.R_wc;
  s.screen.t_sc = s.camera.R_wc * origin_w + s.camera.t_wc;
  s.wafer.diameter_mm = 150;
  s.wafer.notch = false;
  s.wafer.edge_exclusion_mm = 0;
  s.surface = std::make_shared<sim::Sphere>(250.0, 0.0);
  return s;
}

struct Errors {
  std::vector<double> pv_um;
};

TEST(Section42, RcBeatsOcAndThePublishedFigure) {
  const sim::Scene scene = section42_scene();
  const sim::TruthMaps truth = sim::trace_all(scene);
  ASSERT_GT(truth.panel_pixels, 100000);
  const ScreenCoordinates uv{&truth.u, &truth.v};

  // RC, one round at a time so every round's error is visible (Table 1).
  RcOptions rc;
  rc.grid = Grid{-35.0, -25.0, 70.0 / 299.0, 50.0 / 199.0, 300, 200};
  rc.aperture_mm = 150;
  rc.integrator = Integrator::kTfli;  // the paper's Southwell integration
  rc.tolerance_mm = 0;
  std::vector<double> rc_pv, oc_pv;
  IntegrationCache cache;
  for (int rounds = 1; rounds <= 5; ++rounds) {
    rc.max_rounds = rounds;
    auto r = reconstruct_rc(uv, scene.camera, scene.screen, rc, &cache);
    ASSERT_TRUE(r.ok()) << r.error().message();
    double lo = INFINITY, hi = -INFINITY;
    std::size_t n = 0;
    for (int j = 0; j < rc.grid.ny; ++j)
      for (int i = 0; i < rc.grid.nx; ++i) {
        const double z = r->height(i, j);
        if (!std::isfinite(z)) continue;
        const double e = z - scene.surface->height(rc.grid.x(i), rc.grid.y(j));
        lo = std::min(lo, e);
        hi = std::max(hi, e);
        ++n;
      }
    EXPECT_EQ(n, static_cast<std::size_t>(300 * 200));
    rc_pv.push_back((hi - lo) * 1000.0);
  }
  for (int rounds = 1; rounds <= 5; ++rounds) {
    OcOptions oc;
    oc.aperture_mm = 150;
    oc.x_min_mm = -35;
    oc.x_max_mm = 35;
    oc.y_min_mm = -25;
    oc.y_max_mm = 25;
    oc.rounds = rounds;
    auto r = reconstruct_oc(uv, scene.camera, scene.screen, oc);
    ASSERT_TRUE(r.ok()) << r.error().message();
    double lo = INFINITY, hi = -INFINITY;
    for (const Eigen::Vector3d& P : r->points) {
      const double e = P.z() - scene.surface->height(P.x(), P.y());
      lo = std::min(lo, e);
      hi = std::max(hi, e);
    }
    oc_pv.push_back((hi - lo) * 1000.0);
  }
  std::printf("round  RC PV (um)   OC PV (um)   [paper: RC 373.1 8.04 0.1 0.0916 0.0915; OC 344.8 9.13 0.49 0.35 0.348]\n");
  for (std::size_t k = 0; k < rc_pv.size(); ++k) std::printf("%5zu  %10.4g   %10.4g\n", k + 1, rc_pv[k], oc_pv[k]);

  // Table 1 after 4 rounds: RC 0.0916 um; RC at least as good as OC.
  EXPECT_LE(rc_pv[3], 0.0916);
  EXPECT_LE(rc_pv[3], oc_pv[3]);
  // The first round carries the slope-height ambiguity: the iteration is
  // what removes it (orders of magnitude from round 1 to round 4).
  EXPECT_GT(rc_pv[0], 1000.0 * rc_pv[3]);
}

}  // namespace
}  // namespace pmd
