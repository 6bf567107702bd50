// A patterned wafer whose centre die and a die under a SEMI reference point
// scatter (no decoded data there): every map is produced, the integration
// seed, the reference point and the centre are substituted and said so,
// and the bow still matches the truth. Exact (ray-traced) screen
// coordinates stand in for decoded ones, so what is measured is the
// substitution, not decode noise.
#include <cmath>
#include <string>

#include <gtest/gtest.h>

#include "must.hpp"
#include "pipeline/measure.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"
#include "sim/trace.hpp"

namespace pmd {
namespace {

bool any_warning(const MeasurementResult& m, const std::string& needle) {
  for (const std::string& w : m.warnings)
    if (w.find(needle) != std::string::npos) return true;
  return false;
}

TEST(MissingReference, ScatteringCentreAndReferenceDiesDegradeButMeasure) {
  const double D = 300.0, R = 60000.0;  // 300 mm wafer, concave R = 60 m
  sim::Scene s = sim::default_scene(D);
  s.surface = std::make_shared<sim::Sphere>(R);
  const sim::TruthMaps t = sim::trace_all(s);
  // Dies without data: 20 x 20 mm at the centre, 12 x 12 mm on the first
  // reference point (0, 147) mm (diameter/2 - 3 mm edge exclusion).
  auto in_die = [](double x, double y) {
    const bool centre = std::abs(x) < 10.0 && std::abs(y) < 10.0;
    const bool ref = std::abs(x) < 6.0 && std::abs(y - 147.0) < 6.0;
    return centre || ref;
  };
  DecodeResult d;
  d.u = t.u;
  d.v = t.v;
  for (int y = 0; y < t.u.height; ++y)
    for (int x = 0; x < t.u.width; ++x)
      if (std::isfinite(t.x(x, y)) && in_die(t.x(x, y), t.y(x, y))) d.u(x, y) = d.v(x, y) = NAN;
  ProcessOptions o;
  o.diameter_mm = D;
  o.grid_mm = 0.5;
  const MeasurementResult m = test::must(process_decoded(d, s.camera, s.screen, o), "process_decoded");
  for (const std::string& w : m.warnings) std::printf("warning: %s\n", w.c_str());

  EXPECT_TRUE(m.integration.seed_moved);
  EXPECT_TRUE(any_warning(m, "integration seed"));
  EXPECT_EQ(m.bow_warp.bow_reference, BowReference::kThreePointMoved);
  EXPECT_TRUE(any_warning(m, "moved along the reference circle"));
  EXPECT_EQ(m.bow_warp.center_source, CenterSource::kLocalFit);
  EXPECT_TRUE(any_warning(m, "local quadratic fit"));
  // Every map: heights on the wafer but the dies (the dies are 0.6 % of it).
  EXPECT_GT(m.valid_fraction, 0.95);
  EXPECT_TRUE(std::isfinite(m.shape.warp_um));
  EXPECT_TRUE(std::isfinite(m.shape.radius_m));
  std::size_t curv = 0;
  for (double v : m.curvature.mean.v) curv += std::isfinite(v);
  EXPECT_GT(curv, m.integration.samples_used / 2);

  // A sphere has one height all along the reference circle: bow is minus
  // the sagitta at r_a = 147 mm. Exact data: within a fifth of the paper's
  // 0.48 um PV on a measured sphere.
  const double ra = 147.0, sag = R - std::sqrt(R * R - ra * ra);
  std::printf("bow %.4f um (truth %.4f um), centre from a fit over %.1f mm (%zu samples)\n", m.shape.bow_um,
              -sag * 1e3, m.bow_warp.center_fit_radius_mm, m.bow_warp.center_fit_samples);
  EXPECT_NEAR(m.shape.bow_um, -sag * 1e3, 0.48 / 5);
}

}  // namespace
}  // namespace pmd
