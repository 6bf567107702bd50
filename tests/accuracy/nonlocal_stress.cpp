// Non-uniform films: the non-local stress model against
// the simulator's own plate solver (sim/plate.hpp: a free Kirchhoff disc
// loaded by the film's eigen-moment, solved by energy minimization, which
// knows nothing of the inverse formula). Three films on a 300 mm, 775 um
// wafer: a radial profile, a linear gradient across the wafer, a local hot
// spot. The curvatures are the plate's second differences; the model's
// stress must be within 2 % of the truth at every node with r <= R - 10 mm;
// Stoney's local formula is printed beside it (docs/accuracy.md
// "Non-uniform films").
#include <cmath>
#include <cstdio>
#include <functional>

#include <gtest/gtest.h>

#include "metrology/analysis/nonlocal.hpp"
#include "sim/plate.hpp"

namespace pmd {
namespace {

constexpr double kR = 150.0, kE = 130e9, kNu = 0.28, kTs = 0.775, kTf = 1e-3;  // mm, Pa, -, mm, mm

struct Errors {
  double nonlocal = 0, stoney = 0;  // largest |error| / truth over r <= R - 10 mm
};

Errors check(const char* name, const std::function<double(double, double)>& sigma_pa) {
  sim::FilmPlate p;
  p.diameter_mm = 2 * kR;
  p.grid_mm = 1.0;
  p.youngs_pa = kE;
  p.poisson = kNu;
  p.substrate_thickness_mm = kTs;
  p.film_force = [&](double x, double y) { return sigma_pa(x, y) * 1e-6 * kTf; };  // N/mm
  auto w = sim::solve_film_plate(p);
  EXPECT_TRUE(w.ok()) << w.error().message();
  if (!w.ok()) return {};
  const Grid& g = w->grid;
  Map kx(g), ky(g), kxy(g);
  for (int j = 1; j + 1 < g.ny; ++j)
    for (int i = 1; i + 1 < g.nx; ++i) {
      const Map& m = *w;
      const double c = m(i, j), l = m(i - 1, j), r = m(i + 1, j), d = m(i, j - 1), u = m(i, j + 1);
      const double ru = m(i + 1, j + 1), ld = m(i - 1, j - 1), rd = m(i + 1, j - 1), lu = m(i - 1, j + 1);
      if (!std::isfinite(c + l + r + d + u + ru + ld + rd + lu)) continue;
      kx(i, j) = (r - 2 * c + l) / (g.dx_mm * g.dx_mm);
      ky(i, j) = (u - 2 * c + d) / (g.dy_mm * g.dy_mm);
      kxy(i, j) = (ru - rd - lu + ld) / (4 * g.dx_mm * g.dy_mm);
    }
  const StoneyInputs in{kE / (1 - kNu), kTs, kTf};
  NonlocalOptions o;
  o.poisson = kNu;
  o.wafer_radius_mm = kR;
  auto s = nonlocal_stress(kx, ky, kxy, in, o);
  EXPECT_TRUE(s.ok()) << s.error().message();
  if (!s.ok()) return {};
  const double F = stoney_factor_pa_mm(in);
  Errors e;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double x = g.x(i), y = g.y(j);
      if (std::hypot(x, y) > kR - 10.0 || !std::isfinite(s->sigma(i, j))) continue;
      const double truth = sigma_pa(x, y);
      e.nonlocal = std::max(e.nonlocal, std::abs(s->sigma(i, j) - truth) / truth);
      e.stoney = std::max(e.stoney, std::abs(F * 0.5 * (kx(i, j) + ky(i, j)) - truth) / truth);
    }
  std::printf("%s: largest error over r <= R - 10 mm: non-local %.3f %%, Stoney (mean curvature) %.2f %%\n", name,
              100 * e.nonlocal, 100 * e.stoney);
  return e;
}

TEST(NonlocalStress, AUniformFilmIsStoneys) {
  const Errors e = check("uniform 200 MPa", [](double, double) { return 200e6; });
  EXPECT_LE(e.nonlocal, 0.02);
  EXPECT_LE(e.stoney, 0.02);  // the plate solver's own check: Stoney is exact here
}

TEST(NonlocalStress, ARadialProfileIsWithin2PercentWhereStoneyIsNot) {
  const Errors e = check("radial 200 MPa (1 + 0.5 r^2/R^2)", [](double x, double y) { return 200e6 * (1 + 0.5 * (x * x + y * y) / (kR * kR)); });
  EXPECT_LE(e.nonlocal, 0.02);
  EXPECT_GT(e.stoney, 0.02);
}

TEST(NonlocalStress, ALinearGradientIsWithin2Percent) {
  const Errors e = check("gradient 200 MPa (1 + 0.3 x/R)", [](double x, double) { return 200e6 * (1 + 0.3 * x / kR); });
  EXPECT_LE(e.nonlocal, 0.02);
}

TEST(NonlocalStress, AHotSpotIsWithin2PercentWhereStoneyIsNot) {
  const Errors e = check("hot spot 200 MPa (1 + 0.5 exp(-d^2 / 2 (20 mm)^2)) at (40, -30) mm", [](double x, double y) {
    const double d2 = (x - 40) * (x - 40) + (y + 30) * (y + 30);
    return 200e6 * (1 + 0.5 * std::exp(-d2 / (2 * 20.0 * 20.0)));
  });
  EXPECT_LE(e.nonlocal, 0.02);
  EXPECT_GT(e.stoney, 0.02);
}

TEST(NonlocalStress, BadOptionsAreRefusedByName) {
  NonlocalOptions o;
  o.poisson = 0.6;
  EXPECT_EQ(validate(o).error().field, "poisson");
  o = {};
  o.fit_inner_mm = 1;
  EXPECT_EQ(validate(o).error().field, "fit_inner_mm");
  o = {};
  o.harmonics = 500;
  EXPECT_EQ(validate(o).error().field, "harmonics");
}

}  // namespace
}  // namespace pmd
