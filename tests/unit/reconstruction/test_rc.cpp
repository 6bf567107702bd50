// RC slopes and iteration, and OC, on ray-traced truth (exact screen
// coordinates of the section 6.1 rig, sim::trace_all), so what is tested is
// the reconstruction's geometry, not the decoder's noise.
#include <cmath>
#include <cstdio>
#include <memory>

#include <gtest/gtest.h>

#include "metrology/reconstruction/oc.hpp"
#include "metrology/reconstruction/rc.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"
#include "sim/trace.hpp"

namespace pmd {
namespace {

struct Traced {
  sim::Scene scene;
  sim::TruthMaps truth;
  ScreenCoordinates uv() const { return {&truth.u, &truth.v}; }
};

Traced traced(sim::SurfacePtr surface, double diameter_mm = 100.0) {
  Traced t;
  t.scene = sim::default_scene(diameter_mm);
  t.scene.surface = std::move(surface);
  t.truth = sim::trace_all(t.scene);
  return t;
}

// A slope error e moves the reflected ray by 2e, hence the screen point by
// about 2 e L (L ~ 500 mm to the panel): 1 urad is 0.004 screen px at the
// 0.245 mm pitch, five times below the 0.02 px decode noise of the
// calibration tests. The geometry must be at least that exact.
constexpr double kSlopeTol = 1e-6;

TEST(RcSlopes, TiltedPlaneAtItsTrueHeightsGivesItsSlopes) {
  const double z0 = 0.2, sx = 2e-3, sy = -1e-3;
  const Traced t = traced(std::make_shared<sim::Plane>(z0, sx, sy));
  const Grid g = Grid::centered(100.0, 1.0);
  Map z(g);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) z(i, j) = z0 + sx * g.x(i) + sy * g.y(j);
  Map mx, my;
  rc_slopes(t.uv(), t.scene.camera, t.scene.screen, z, &mx, &my);
  int inside = 0, outside_valid = 0;
  double worst = 0;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double r = std::hypot(g.x(i), g.y(j));
      if (r < 45.0) {
        ASSERT_TRUE(mx.valid(i, j) && my.valid(i, j)) << g.x(i) << ", " << g.y(j);
        worst = std::max({worst, std::abs(mx(i, j) - sx), std::abs(my(i, j) - sy)});
        ++inside;
      }
      if (r > 52.0 && mx.valid(i, j)) ++outside_valid;
    }
  EXPECT_GT(inside, 6000);
  EXPECT_LE(worst, kSlopeTol);
  EXPECT_EQ(outside_valid, 0) << "slopes where the camera sees no wafer";

  // At heights 1 mm off the slopes are wrong: the height-slope ambiguity
  // that the RC iteration resolves. (The check above can fail.)
  Map z_off = z;
  for (double& h : z_off.v) h += 1.0;
  rc_slopes(t.uv(), t.scene.camera, t.scene.screen, z_off, &mx, &my);
  const int ic = g.nx / 2 + 30, jc = g.ny / 2;
  ASSERT_TRUE(mx.valid(ic, jc));
  EXPECT_GT(std::abs(mx(ic, jc) - sx), 100 * kSlopeTol);
}

TEST(Rc, RecoversABowlFromTheSupportPlane) {
  // R = 10 m concave, 100 mm: 0.125 mm sag, starting from z = 0.
  const double R = 10000.0;
  const Traced t = traced(std::make_shared<sim::Sphere>(R));
  RcOptions o = RcOptions::for_wafer(100.0, 1.0);
  // The change shrinks ~40x a round from 0.12 mm: below the 1 nm tolerance
  // in the fifth.
  o.max_rounds = 6;
  IntegrationCache cache;
  auto r = reconstruct_rc(t.uv(), t.scene.camera, t.scene.screen, o, &cache);
  ASSERT_TRUE(r.ok()) << r.error().message();
  for (const RcRound& k : r->rounds)
    std::printf("round %d: max change %.3g um, %zu nodes\n", k.round, k.max_change_mm * 1e3, k.nodes);
  EXPECT_TRUE(r->converged);
  EXPECT_GE(r->rounds.size(), 2u);
  // Rounds after the first reuse the factorization (same grid, same mask).
  for (std::size_t k = 1; k < r->rounds.size(); ++k) EXPECT_TRUE(r->rounds[k].cache_hit) << k;
  double lo = INFINITY, hi = -INFINITY;
  int n = 0;
  const Grid& g = o.grid;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      if (std::hypot(g.x(i), g.y(j)) > 45.0) continue;
      ASSERT_TRUE(r->height.valid(i, j));
      const double rr = g.x(i) * g.x(i) + g.y(j) * g.y(j);
      const double e = r->height(i, j) - (R - std::sqrt(R * R - rr));
      lo = std::min(lo, e);
      hi = std::max(hi, e);
      ++n;
    }
  EXPECT_GT(n, 6000);
  // Exact data: a fifth of the paper's 0.48 um PV on a measured sphere.
  EXPECT_LE(hi - lo, 0.48e-3 / 5) << "height error PV " << (hi - lo) * 1e3 << " um";
}

TEST(Rc, BadInputsNameTheirField) {
  const Traced t = traced(std::make_shared<sim::Plane>());
  RcOptions o = RcOptions::for_wafer(100.0, 1.0);
  auto field_of = [&](const RcOptions& opt, ScreenCoordinates uv) {
    auto r = reconstruct_rc(uv, t.scene.camera, t.scene.screen, opt);
    return r.ok() ? std::string("(accepted)") : r.error().field;
  };
  RcOptions bad = o;
  bad.max_rounds = 0;
  EXPECT_EQ(field_of(bad, t.uv()), "iterations");
  bad = o;
  bad.grid.dx_mm = 0;
  EXPECT_EQ(field_of(bad, t.uv()), "grid.dx_mm");
  bad = o;
  bad.grid.nx = 1;
  EXPECT_EQ(field_of(bad, t.uv()), "grid");
  bad = o;
  bad.seed_z_mm = NAN;
  EXPECT_EQ(field_of(bad, t.uv()), "seed");
  const Image<float> small(10, 10, 1.0f);
  EXPECT_EQ(field_of(o, {&small, &t.truth.v}), "u");
  const Image<float> none(t.truth.u.width, t.truth.u.height, NAN);
  EXPECT_EQ(field_of(o, {&none, &none}), "aperture");
}

TEST(Oc, TiltedPlaneHeightsAlongThePixelRays) {
  // The trapezoid rule integrates a plane exactly, so what is left is the
  // iteration: after its rounds the points lie on the plane to well within
  // the RC bowl's tolerance above.
  const double z0 = 0.0, sx = 1e-3, sy = 5e-4;
  const Traced t = traced(std::make_shared<sim::Plane>(z0, sx, sy));
  OcOptions o;
  o.aperture_mm = 60.0;
  o.rounds = 6;
  auto r = reconstruct_oc(t.uv(), t.scene.camera, t.scene.screen, o);
  ASSERT_TRUE(r.ok()) << r.error().message();
  ASSERT_GT(r->points.size(), 1000u);
  double worst = 0;
  for (const Eigen::Vector3d& p : r->points) worst = std::max(worst, std::abs(p.z() - (z0 + sx * p.x() + sy * p.y())));
  EXPECT_LE(worst, 0.48e-3 / 5) << "worst height error " << worst * 1e3 << " um";
}

}  // namespace
}  // namespace pmd
