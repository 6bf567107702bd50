// End to end on simulated wafers: render 12-bit frames with 0.3 %
// read noise, decode, RC on a 0.5 mm grid, compare with the true surface.
// Height RMS error <= 50 nm after removing piston and tilt, best-fit radius
// within 0.2 %; a 150 mm, 2 m radius sphere within 0.1 % in radius.
#include <cmath>
#include <cstdio>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "metrology/analysis/maps.hpp"
#include "metrology/analysis/sphere.hpp"
#include "must.hpp"
#include "pipeline/measure.hpp"
#include "sim/render.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"

namespace pmd {
namespace {

struct Case {
  const char* name;
  double diameter_mm;
  bool notch;
  sim::SurfacePtr surface;
};

struct Outcome {
  double rms_nm = 0, pv_nm = 0, radius_true_mm = 0, radius_mm = 0;
  std::size_t nodes = 0;
  double valid_fraction = 0;
};

Outcome run_case(const Case& c, std::uint64_t seed, double noise_fs = 0.003) {
  sim::Scene s = sim::default_scene(c.diameter_mm);
  s.wafer.notch = c.notch;
  s.surface = c.surface;
  s.render.read_noise_fs = noise_fs;
  s.render.seed = seed;
  const sim::RenderedSequence r = test::must(sim::render(s), "render");
  std::vector<CapturedFrame> frames;
  for (std::size_t i = 0; i < r.frames.size(); ++i) frames.push_back({r.frames[i], &r.images[i]});
  ProcessOptions o;
  o.diameter_mm = c.diameter_mm;
  o.grid_mm = 0.5;
  o.seed_z_mm = s.surface->height(0, 0);
  const auto m = test::must(process_frames(frames, s.render.bit_depth, s.camera, s.screen, o), "process");
  Outcome out;
  out.valid_fraction = m.valid_fraction;
  // Error over the quality area (3 mm edge exclusion), piston and tilt removed.
  const Map rec = apply_edge_exclusion(m.height, c.diameter_mm, 3.0);
  Map truth(rec.grid), err(rec.grid);
  for (int j = 0; j < rec.grid.ny; ++j)
    for (int i = 0; i < rec.grid.nx; ++i) {
      if (!rec.valid(i, j)) continue;
      truth(i, j) = s.surface->height(rec.grid.x(i), rec.grid.y(j));
      err(i, j) = rec(i, j) - truth(i, j);
    }
  const Plane plane = test::must(fit_plane(err), "fit_plane");
  double ss = 0, lo = INFINITY, hi = -INFINITY;
  for (int j = 0; j < rec.grid.ny; ++j)
    for (int i = 0; i < rec.grid.nx; ++i) {
      if (!err.valid(i, j)) continue;
      const double e = err(i, j) - plane.at(rec.grid.x(i), rec.grid.y(j));
      ss += e * e;
      lo = std::min(lo, e);
      hi = std::max(hi, e);
      ++out.nodes;
    }
  out.rms_nm = std::sqrt(ss / static_cast<double>(out.nodes)) * 1e6;
  out.pv_nm = (hi - lo) * 1e6;
  auto fr = fit_sphere(rec), ft = fit_sphere(truth);
  EXPECT_TRUE(fr.ok() && ft.ok());
  out.radius_mm = fr->radius_mm;
  out.radius_true_mm = ft->radius_mm;
  std::printf("%s: %zu nodes (%.1f %% valid), height error RMS %.1f nm PV %.1f nm, radius %.2f m (truth %.2f m, %+.4f %%)\n",
              c.name, out.nodes, 100 * out.valid_fraction, out.rms_nm, out.pv_nm, out.radius_mm / 1000,
              out.radius_true_mm / 1000, 100 * (out.radius_mm / out.radius_true_mm - 1));
  return out;
}

sim::SurfacePtr bow_with_bump(double rx_mm, double ry_mm, Eigen::Vector2d bump_at) {
  auto bow = std::make_shared<sim::Biconic>();
  bow->radius_x_mm = rx_mm;
  bow->radius_y_mm = ry_mm;
  return std::make_shared<sim::Sum>(std::vector<sim::SurfacePtr>{
      bow, std::make_shared<sim::Gaussian>(0.002, 3.0, bump_at)});
}

TEST(EndToEnd, Wafer300AnisotropicBowWithBump) {
  // About 180 um of bow along x and 120 um along y at the rim, a 2 um
  // die-scale bump.
  const Outcome o = run_case({"300 mm, bow 180/120 um + bump", 300.0, true,
                              bow_with_bump(60000.0, 90000.0, {40.0, -25.0})},
                             21);
  EXPECT_LE(o.rms_nm, 50.0);
  EXPECT_NEAR(o.radius_mm, o.radius_true_mm, 0.002 * std::abs(o.radius_true_mm));
  EXPECT_GT(o.valid_fraction, 0.95);
}

TEST(EndToEnd, Wafer200SmallBowWithBump) {
  // 10 um of bow (R = 500 m) and a bump: the low end of the bow range.
  const Outcome o = run_case({"200 mm, bow 10 um + bump", 200.0, true,
                              bow_with_bump(500000.0, 500000.0, {-30.0, 20.0})},
                             22);
  EXPECT_LE(o.rms_nm, 50.0);
  EXPECT_NEAR(o.radius_mm, o.radius_true_mm, 0.002 * std::abs(o.radius_true_mm));
}

TEST(EndToEnd, Wafer200LargeConvexBow) {
  // 200 um convex bow, anisotropic: the high end of the range, other sign.
  const Outcome o = run_case({"200 mm, bow -200/-150 um", 200.0, true,
                              bow_with_bump(-25000.0, -33000.0, {10.0, 50.0})},
                             23);
  EXPECT_LE(o.rms_nm, 50.0);
  EXPECT_NEAR(o.radius_mm, o.radius_true_mm, 0.002 * std::abs(o.radius_true_mm));
}

TEST(EndToEnd, Sphere150mmRadius2m) {
  const Outcome o = run_case({"150 mm sphere R = 2 m", 150.0, false, std::make_shared<sim::Sphere>(2000.0, 0.0)}, 24);
  EXPECT_NEAR(o.radius_mm, 2000.0, 0.001 * 2000.0);
}

}  // namespace
}  // namespace pmd
