#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>

#include "metrology/analysis/curvature.hpp"
#include "synth.hpp"

namespace pmd {
namespace {

using test::slopes_on_disc;
using test::sphere_slopes;

constexpr double kR = 2000.0;   // mm
constexpr double kDisc = 150.0; // mm diameter
const Grid kGrid = Grid::centered(kDisc, 0.5);

// Largest |a - b| over nodes where both are valid and r <= r_max.
struct Worst {
  double err = 0.0;
  int compared = 0;
};
template <class F>
Worst worst_over(const Map& m, double r_max, F truth) {
  Worst w;
  for (int j = 0; j < m.grid.ny; ++j)
    for (int i = 0; i < m.grid.nx; ++i) {
      const double x = m.grid.x(i), y = m.grid.y(j);
      if (x * x + y * y > r_max * r_max || !m.valid(i, j)) continue;
      w.err = std::max(w.err, std::abs(m(i, j) - truth(x, y)));
      ++w.compared;
    }
  return w;
}

TEST(Curvature, SphereGivesOneOverREverywhereAwayFromTheEdge) {
  const auto s = slopes_on_disc(kGrid, kDisc, [](double x, double y, double* a, double* b) { sphere_slopes(kR, x, y, a, b); });
  auto c = curvature_from_slopes(s.sx, s.sy, {});
  ASSERT_TRUE(c.ok()) << c.error().message();
  const double k = 1.0 / kR;
  const auto truth = [k](double, double) { return k; };
  const double r_in = 0.5 * kDisc - 2.0;  // away from the edge: full windows
  for (const Map* m : {&c->kx, &c->ky, &c->mean, &c->k1, &c->k2}) {
    const Worst w = worst_over(*m, r_in, truth);
    EXPECT_GT(w.compared, 60000);
    EXPECT_LT(w.err, 1e-3 * k);
  }
  EXPECT_LT(worst_over(c->gaussian, r_in, [k](double, double) { return k * k; }).err, 2e-3 * k * k);
  // An umbilic has no twist in any frame.
  EXPECT_LT(worst_over(c->twist, r_in, [](double, double) { return 0.0; }).err, 1e-6 * k);
  // One-sided windows at the rim still hold 0.1 % on a sphere.
  const Worst rim = worst_over(c->mean, 0.5 * kDisc, truth);
  EXPECT_LT(rim.err, 1e-3 * k);
  std::printf("sphere R=%g mm: max |H - 1/R|/(1/R) = %.3g (r <= %.1f mm), %.3g (whole disc)\n", kR,
              worst_over(c->mean, r_in, truth).err / k, r_in, rim.err / k);
}

TEST(Curvature, SteepSphereNeedsTheFundamentalForms) {
  // R = 200 mm on a 150 mm disc: slopes up to 0.4, where dropping W, E or G
  // (the small-slope z_xx) would be off by up to 20 %. A sphere's normal
  // curvature is 1/R in every direction at every point.
  const double R = 200.0;
  const auto s = slopes_on_disc(kGrid, kDisc, [R](double x, double y, double* a, double* b) { sphere_slopes(R, x, y, a, b); });
  auto c = curvature_from_slopes(s.sx, s.sy, {});
  ASSERT_TRUE(c.ok());
  const double k = 1.0 / R;
  const auto truth = [k](double, double) { return k; };
  for (const Map* m : {&c->kx, &c->ky, &c->mean, &c->k1, &c->k2}) EXPECT_LT(worst_over(*m, 73.0, truth).err, 1e-3 * k);
  EXPECT_LT(worst_over(c->twist, 73.0, [](double, double) { return 0.0; }).err, 1e-3 * k);
}

TEST(Curvature, RectangularGridSpacing) {
  // dx != dy: each derivative must use its own spacing.
  const Grid g{-60.0, -40.0, 0.5, 1.0, 241, 81};
  const double Rx = 1500.0, Ry = 3000.0;
  const auto s = slopes_on_disc(g, 1000.0, [&](double x, double y, double* a, double* b) {
    *a = x / Rx + y / 5000.0;
    *b = y / Ry + x / 5000.0;
  });
  auto c = curvature_from_slopes(s.sx, s.sy, {});
  ASSERT_TRUE(c.ok());
  const int i0 = 120, j0 = 40;  // (0, 0)
  ASSERT_DOUBLE_EQ(g.x(i0), 0.0);
  ASSERT_DOUBLE_EQ(g.y(j0), 0.0);
  EXPECT_NEAR(c->kx(i0, j0), 1.0 / Rx, 1e-6 / Rx);
  EXPECT_NEAR(c->ky(i0, j0), 1.0 / Ry, 1e-6 / Ry);
  EXPECT_NEAR(c->twist(i0, j0), 1.0 / 5000.0, 1e-6 / 5000.0);
}

TEST(Curvature, ConvexSphereIsNegative) {
  const auto s = slopes_on_disc(kGrid, kDisc, [](double x, double y, double* a, double* b) { sphere_slopes(-kR, x, y, a, b); });
  auto c = curvature_from_slopes(s.sx, s.sy, {});
  ASSERT_TRUE(c.ok());
  const int mid = kGrid.nx / 2;
  EXPECT_NEAR(c->kx(mid, mid), -1.0 / kR, 1e-3 / kR);
  EXPECT_NEAR(c->mean(mid + 40, mid - 30), -1.0 / kR, 1e-3 / kR);
}

TEST(Curvature, ToroidGivesKxAndKySeparately) {
  // Elliptic paraboloid z = x^2/(2 Rx) + y^2/(2 Ry): Kx = 1/Rx, Ky = 1/Ry at
  // the vertex, and the analytic L/E, N/G elsewhere.
  const double Rx = 1500.0, Ry = 3000.0;
  const auto s = slopes_on_disc(kGrid, kDisc, [&](double x, double y, double* a, double* b) {
    *a = x / Rx;
    *b = y / Ry;
  });
  auto c = curvature_from_slopes(s.sx, s.sy, {});
  ASSERT_TRUE(c.ok());
  const int mid = kGrid.nx / 2;
  EXPECT_NEAR(c->kx(mid, mid), 1.0 / Rx, 1e-4 / Rx);
  EXPECT_NEAR(c->ky(mid, mid), 1.0 / Ry, 1e-4 / Ry);
  EXPECT_NEAR(c->mean(mid, mid), 0.5 * (1.0 / Rx + 1.0 / Ry), 1e-4 / Rx);
  EXPECT_NEAR(c->k1(mid, mid), 1.0 / Rx, 1e-4 / Rx);
  EXPECT_NEAR(c->k2(mid, mid), 1.0 / Ry, 1e-4 / Ry);
  const double r_in = 0.5 * kDisc - 2.0;
  const auto kx_true = [&](double x, double y) { return curvature_at(x / Rx, y / Ry, 1 / Rx, 0, 1 / Ry).kx; };
  const auto ky_true = [&](double x, double y) { return curvature_at(x / Rx, y / Ry, 1 / Rx, 0, 1 / Ry).ky; };
  EXPECT_LT(worst_over(c->kx, r_in, kx_true).err, 1e-3 / Rx);
  EXPECT_LT(worst_over(c->ky, r_in, ky_true).err, 1e-3 / Ry);
  // Kx and Ky really differ (a mixed-up axis would fail here).
  EXPECT_GT(std::abs(c->kx(mid + 20, mid + 10) - c->ky(mid + 20, mid + 10)), 0.4 / Rx);
}

TEST(Curvature, SaddleHasZeroMeanAndOppositePrincipalCurvatures) {
  const auto s = slopes_on_disc(kGrid, kDisc, [](double x, double y, double* a, double* b) {
    *a = x / kR;
    *b = -y / kR;
  });
  auto c = curvature_from_slopes(s.sx, s.sy, {});
  ASSERT_TRUE(c.ok());
  const double k = 1.0 / kR, r_in = 0.5 * kDisc - 2.0;
  // |H| <= 2e-3/R everywhere (analytic H = (y^2 - x^2) / (2 R^3 W^3) is not exactly 0).
  EXPECT_LT(worst_over(c->mean, r_in, [](double, double) { return 0.0; }).err, 2e-3 * k);
  const auto h_true = [&](double x, double y) { return curvature_at(x / kR, -y / kR, k, 0, -k).mean; };
  EXPECT_LT(worst_over(c->mean, r_in, h_true).err, 1e-6 * k);
  // k1 = -k2 (to the size of H), k1 ~ 1/R.
  Map sum(kGrid);
  for (std::size_t n = 0; n < sum.v.size(); ++n) sum.v[n] = c->k1.v[n] + c->k2.v[n];
  EXPECT_LT(worst_over(sum, r_in, [](double, double) { return 0.0; }).err, 4e-3 * k);
  EXPECT_LT(worst_over(c->k1, r_in, [k](double, double) { return k; }).err, 5e-3 * k);
  const int mid = kGrid.nx / 2;
  EXPECT_NEAR(c->gaussian(mid, mid), -k * k, 1e-4 * k * k);
}

TEST(Curvature, TwistOfAHyperbolicParaboloidIsOneOverR) {
  const auto s = slopes_on_disc(kGrid, kDisc, [](double x, double y, double* a, double* b) {
    *a = y / kR;
    *b = x / kR;
  });
  auto c = curvature_from_slopes(s.sx, s.sy, {});
  ASSERT_TRUE(c.ok());
  const int mid = kGrid.nx / 2;
  EXPECT_NEAR(c->twist(mid, mid), 1.0 / kR, 1e-6 / kR);
  EXPECT_NEAR(c->kx(mid, mid), 0.0, 1e-6 / kR);
  EXPECT_NEAR(c->mean(mid, mid), 0.0, 1e-6 / kR);
}

TEST(Curvature, HolesReduceTheWindowAndTooFewSamplesGiveNaN) {
  auto s = slopes_on_disc(kGrid, kDisc, [](double x, double y, double* a, double* b) { sphere_slopes(kR, x, y, a, b); });
  // A 4 mm hole around (20, 10), one single dead node at (-30, 0), and an
  // island of 2 x 2 valid nodes in a 10 mm NaN square around (-20, -40).
  Map& sx = s.sx;
  for (int j = 0; j < kGrid.ny; ++j)
    for (int i = 0; i < kGrid.nx; ++i) {
      const double x = kGrid.x(i), y = kGrid.y(j);
      const bool hole = std::hypot(x - 20, y - 10) < 4.0;
      const bool dead = x == -30.0 && y == 0.0;
      const bool square = std::abs(x + 20) <= 5 && std::abs(y + 40) <= 5;
      const bool island = (x == -20.0 || x == -19.5) && (y == -40.0 || y == -39.5);
      if (hole || dead || (square && !island)) sx(i, j) = kNaN;
    }
  auto c = curvature_from_slopes(s.sx, s.sy, {});
  ASSERT_TRUE(c.ok());
  const auto at = [&](const Map& m, double x, double y) {
    return m(static_cast<int>(std::lround((x - kGrid.x0_mm) / 0.5)), static_cast<int>(std::lround((y - kGrid.y0_mm) / 0.5)));
  };
  // Inside the hole: no value (holes are not filled).
  EXPECT_TRUE(std::isnan(at(c->mean, 20, 10)));
  EXPECT_TRUE(std::isnan(at(c->mean, -30, 0)));
  // Right at the rim of the hole, about half a window: still 1/R.
  int rim = 0;
  for (int j = 0; j < kGrid.ny; ++j)
    for (int i = 0; i < kGrid.nx; ++i) {
      const double d = std::hypot(kGrid.x(i) - 20, kGrid.y(j) - 10);
      if (d < 4.0 || d > 4.6) continue;
      ASSERT_TRUE(c->mean.valid(i, j)) << kGrid.x(i) << " " << kGrid.y(j);
      EXPECT_NEAR(c->mean(i, j), 1.0 / kR, 1e-3 / kR);
      ++rim;
    }
  EXPECT_GT(rim, 20);
  // Next to the single dead node (24 samples): fine.
  EXPECT_NEAR(at(c->kx, -29.5, 0), 1.0 / kR, 1e-3 / kR);
  // The 2 x 2 island spreads its 4 samples by 1 along each axis, less than a
  // quadrant of the window (6): no value by default.
  EXPECT_TRUE(std::isnan(at(c->mean, -20, -40)));
  EXPECT_TRUE(std::isnan(at(c->mean, -19.5, -39.5)));
  // With min_samples = 4 the island gets a value again: it is the count that decides.
  auto loose = curvature_from_slopes(s.sx, s.sy, {.window = 5, .min_samples = 4});
  ASSERT_TRUE(loose.ok());
  EXPECT_NEAR(at(loose->mean, -20, -40), 1.0 / kR, 1e-2 / kR);
  // A full-window requirement drops the nodes next to the dead one.
  auto strict = curvature_from_slopes(s.sx, s.sy, {.window = 5, .min_samples = 25});
  ASSERT_TRUE(strict.ok());
  EXPECT_TRUE(std::isnan(at(strict->kx, -29.5, 0)));
  EXPECT_FALSE(std::isnan(at(strict->kx, 0, 0)));
}

TEST(Curvature, OneSidedFitsReachTheCornerOfTheData) {
  // Only the quadrant x >= 0, y >= 0 of a sphere has slopes, and a strip
  // two nodes wide leaves it at x = -20 .. -19.5. The corner node (0, 0)
  // sees a 3 x 3 quadrant of its 5 x 5 window: one-sided, kept, exact for
  // the sphere's (nearly linear) slopes. The strip spreads its samples by
  // 0.5 along x, less than a quadrant: no value.
  auto s = slopes_on_disc(kGrid, kDisc, [](double x, double y, double* a, double* b) { sphere_slopes(kR, x, y, a, b); });
  for (int j = 0; j < kGrid.ny; ++j)
    for (int i = 0; i < kGrid.nx; ++i) {
      const double x = kGrid.x(i), y = kGrid.y(j);
      const bool quadrant = x >= 0 && y >= 0;
      const bool strip = (x == -20.0 || x == -19.5) && y >= 0;
      if (!quadrant && !strip) s.sx(i, j) = kNaN;
    }
  auto c = curvature_from_slopes(s.sx, s.sy, {});
  ASSERT_TRUE(c.ok());
  const auto at = [&](const Map& m, double x, double y) {
    return m(static_cast<int>(std::lround((x - kGrid.x0_mm) / 0.5)), static_cast<int>(std::lround((y - kGrid.y0_mm) / 0.5)));
  };
  EXPECT_NEAR(at(c->mean, 0, 0), 1.0 / kR, 1e-3 / kR);
  EXPECT_NEAR(at(c->kx, 0, 0), 1.0 / kR, 1e-3 / kR);
  EXPECT_NEAR(at(c->ky, 0, 0), 1.0 / kR, 1e-3 / kR);
  EXPECT_TRUE(std::isnan(at(c->mean, -20, 10)));
  EXPECT_TRUE(std::isnan(at(c->mean, -19.5, 10)));
  // Counting samples instead (the earlier rule: 13 of 25) drops the corner.
  auto counted = curvature_from_slopes(s.sx, s.sy, {.window = 5, .min_samples = 13});
  ASSERT_TRUE(counted.ok());
  EXPECT_TRUE(std::isnan(at(counted->mean, 0, 0)));
}

TEST(Curvature, SamplesOnOneLineGiveNaN) {
  Grid g{-10, -10, 0.5, 0.5, 41, 41};
  Map sx(g), sy(g);
  for (int i = 0; i < g.nx; ++i) {  // one row only
    sx(i, 20) = g.x(i) / kR;
    sy(i, 20) = 0.0;
  }
  auto c = curvature_from_slopes(sx, sy, {.window = 5, .min_samples = 3});
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().code, ErrorCode::kDegenerate);
  EXPECT_EQ(c.error().field, "sx");
}

TEST(Curvature, WiderWindowStillAccurate) {
  const auto s = slopes_on_disc(kGrid, kDisc, [](double x, double y, double* a, double* b) { sphere_slopes(kR, x, y, a, b); });
  auto c = curvature_from_slopes(s.sx, s.sy, {.window = 11});
  ASSERT_TRUE(c.ok());
  EXPECT_LT(worst_over(c->mean, 0.5 * kDisc, [](double, double) { return 1.0 / kR; }).err, 1e-3 / kR);
}

TEST(Curvature, RejectsBadInput) {
  const auto s = slopes_on_disc(kGrid, kDisc, [](double x, double y, double* a, double* b) { sphere_slopes(kR, x, y, a, b); });
  auto e = curvature_from_slopes(s.sx, s.sy, {.window = 4});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "window");
  e = curvature_from_slopes(s.sx, s.sy, {.window = 1});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "window");
  e = curvature_from_slopes(s.sx, s.sy, {.window = 5, .min_samples = 2});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "min_samples");
  e = curvature_from_slopes(s.sx, s.sy, {.window = 5, .min_samples = 26});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "min_samples");
  Map other(Grid::centered(kDisc, 1.0), 0.0);
  e = curvature_from_slopes(s.sx, other, {});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "sy");
  e = curvature_from_slopes(Map{}, s.sy, {});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "sx");
  Map nan_x(kGrid), nan_y(kGrid);
  e = curvature_from_slopes(nan_x, nan_y, {});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().code, ErrorCode::kDegenerate);
  Grid bad = kGrid;
  bad.dx_mm = 0.0;
  Map zx(bad, 0.0), zy(bad, 0.0);
  e = curvature_from_slopes(zx, zy, {});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "sx.grid");
}

// RMS of the valid nodes closer than r_mm to the centre: a flat wafer's
// noise spread.
double rms_within(const Map& m, double r_mm) {
  double s2 = 0;
  int n = 0;
  for (int j = 0; j < m.grid.ny; ++j)
    for (int i = 0; i < m.grid.nx; ++i)
      if (std::hypot(m.grid.x(i), m.grid.y(j)) < r_mm && m.valid(i, j)) {
        s2 += m(i, j) * m(i, j);
        ++n;
      }
  return std::sqrt(s2 / n);
}

TEST(Curvature, NoiseGainMatchesMonteCarlo) {
  // White slope noise of 1 urad on a flat wafer: the spread of Kx, Ky, H
  // over the interior must match the predicted gain (5 % for ~60k nodes;
  // neighbouring nodes share samples, which does not bias the spread).
  const double sigma = 1e-6;
  std::mt19937_64 rng(42);
  std::normal_distribution<double> noise(0.0, sigma);
  auto s = slopes_on_disc(kGrid, kDisc, [](double, double, double* a, double* b) { *a = *b = 0.0; });
  for (double& v : s.sx.v) v += noise(rng);
  for (double& v : s.sy.v) v += noise(rng);
  for (int window : {5, 9}) {
    auto c = curvature_from_slopes(s.sx, s.sy, {.window = window});
    ASSERT_TRUE(c.ok());
    const CurvatureNoiseGain g = curvature_noise_gain(kGrid, {.window = window});
    const auto spread = [](const Map& m) { return rms_within(m, 70.0); };
    EXPECT_NEAR(spread(c->kx) / (g.kx_per_mm * sigma), 1.0, 0.05) << window;
    EXPECT_NEAR(spread(c->ky) / (g.ky_per_mm * sigma), 1.0, 0.05) << window;
    EXPECT_NEAR(spread(c->mean) / (g.mean_per_mm * sigma), 1.0, 0.05) << window;
    std::printf("window %d, 0.5 mm grid: 1 urad slope noise -> Kx %.3g 1/m (predicted %.3g), H %.3g 1/m\n", window,
                spread(c->kx) * 1e3, g.kx_per_mm * sigma * 1e3, spread(c->mean) * 1e3);
  }
}

// Resolution (docs/analysis.md "Resolution"): a curvature that varies
// linearly across the wafer (a stress gradient: z = x^3/(6 a) + y^3/(6 b)
// + x^2 y / c, slopes quadratic) is read without bias at every node whose
// window is whole, at every resolution a recipe may ask for on a 0.5 mm
// grid; a one-sided rim node reads the curvature at its window's
// centroid, at most sqrt(2) S / 4 away (a quadrant).
TEST(Curvature, ALinearlyVaryingCurvatureIsUnbiasedAtEveryResolution) {
  const double a = 2.0e7, b = 3.5e7, c = 1.0e7;  // mm^2: Kx = x/a + 2y/c, Ky = y/b
  const auto s = slopes_on_disc(kGrid, kDisc, [&](double x, double y, double* zx, double* zy) {
    *zx = x * x / (2 * a) + 2 * x * y / c;
    *zy = y * y / (2 * b) + x * x / c;
  });
  const auto kx = [&](double x, double y) {  // L / E, exact
    const double zx = x * x / (2 * a) + 2 * x * y / c, zy = y * y / (2 * b) + x * x / c;
    return curvature_at(zx, zy, x / a + 2 * y / c, 2 * x / c, y / b).kx;
  };
  const double gradient = std::hypot(1 / a, 2 / c);  // |grad Kx|, 1/mm^2
  for (double resolution : {1.5, 2.5, 5.0, 10.0, 20.0}) {
    SCOPED_TRACE(resolution);
    const int window = *curvature_window_for(resolution, 0.5, kDisc / 2, "resolution_mm");
    auto k = curvature_from_slopes(s.sx, s.sy, {.window = window});
    ASSERT_TRUE(k.ok()) << k.error().message();
    const double support = curvature_support_mm(window, 0.5);
    // Interior: whole windows (a node whose window stays inside the disc).
    const Worst inner = worst_over(k->kx, kDisc / 2 - support, kx);
    ASSERT_GT(inner.compared, 1000);
    EXPECT_LT(inner.err, 1e-12) << "interior bias at " << support << " mm";
    const Worst all = worst_over(k->kx, kDisc / 2, kx);
    EXPECT_LT(all.err, gradient * support * std::sqrt(2.0) / 4 * 1.05) << "rim bias at " << support << " mm";
  }
}

// The noise of the curvature against the resolution, Monte Carlo (white
// slope noise of 1 urad) against the formula sqrt(12) sigma / (dx w
// sqrt(w^2 - 1)): the table of docs/analysis.md "Resolution".
TEST(Curvature, NoiseFallsAsTheSquareOfTheResolution) {
  const double sigma = 1e-6;
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, sigma);
  auto s = slopes_on_disc(kGrid, kDisc, [](double, double, double* a, double* b) { *a = *b = 0.0; });
  for (double& v : s.sx.v) v += noise(rng);
  for (double& v : s.sy.v) v += noise(rng);
  std::printf("| resolution (mm) | window | Kx noise per urad of slope noise (1/m), measured | predicted |\n|---|---|---|---|\n");
  for (double resolution : {1.5, 2.5, 3.5, 5.0, 7.5, 10.0}) {
    const int window = *curvature_window_for(resolution, 0.5, kDisc / 2, "resolution_mm");
    auto c = curvature_from_slopes(s.sx, s.sy, {.window = window});
    ASSERT_TRUE(c.ok());
    const double measured = rms_within(c->kx, 60.0) / sigma;
    const double w = window, predicted = std::sqrt(12.0) / (0.5 * w * std::sqrt(w * w - 1));
    EXPECT_NEAR(curvature_noise_gain(kGrid, {.window = window}).kx_per_mm, predicted, 1e-12 * predicted);
    // Fewer independent windows at wide supports: 10 % at 10 mm.
    EXPECT_NEAR(measured / predicted, 1.0, 0.10) << resolution;
    std::printf("| %.1f | %d | %.4g | %.4g |\n", curvature_support_mm(window, 0.5), window, measured * 1e3, predicted * 1e3);
  }
}

// The window sums built per instruction set: every set this CPU runs
// gives the baseline's bits on every map, with and without sigmas, on
// slopes with noise and holes (so that invalid samples inside windows
// count) and at two windows (5, and 11 near the limit of the rows held).
TEST(Curvature, EveryInstructionSetGivesTheSameBits) {
  const Grid g = Grid::centered(60.0, 0.5);
  Map sx(g), sy(g), ux(g), uy(g);
  std::mt19937 rng(4);
  std::normal_distribution<double> noise(0.0, 2e-6);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double x = g.x(i), y = g.y(j);
      if (x * x + y * y > 29.0 * 29.0 || (i * 5 + j * 3) % 17 == 0) continue;
      sx(i, j) = x / 3000.0 + 1e-7 * x * y + noise(rng);
      sy(i, j) = y / 4500.0 - 2e-7 * x * x + noise(rng);
      ux(i, j) = 2e-6 * (1.0 + 0.1 * std::sin(0.3 * i));
      uy(i, j) = 2e-6;
    }
  auto maps = [](const CurvatureMaps& c) {
    return std::vector<const Map*>{&c.kx, &c.ky, &c.mean, &c.gaussian, &c.k1, &c.k2, &c.twist, &c.u.kx, &c.u.ky, &c.u.mean};
  };
  for (int window : {5, 11})
    for (bool with_sigma : {false, true}) {
      CurvatureOptions o;
      o.window = window;
      const Map* px = with_sigma ? &ux : nullptr;
      const Map* py = with_sigma ? &uy : nullptr;
      auto base = curvature_from_slopes(sx, sy, o, px, py, cpu::Isa::kBaseline);
      ASSERT_TRUE(base.ok());
      for (cpu::Isa isa : cpu::supported()) {
        auto c = curvature_from_slopes(sx, sy, o, px, py, isa);
        ASSERT_TRUE(c.ok());
        const auto a = maps(*base), b = maps(*c);
        for (std::size_t m = 0; m < a.size(); ++m) {
          ASSERT_EQ(a[m]->v.size(), b[m]->v.size());
          EXPECT_EQ(std::memcmp(a[m]->v.data(), b[m]->v.data(), sizeof(double) * a[m]->v.size()), 0)
              << cpu::name(isa) << ", window " << window << (with_sigma ? ", sigmas" : "") << ", map " << m;
        }
      }
    }
}

}  // namespace
}  // namespace pmd
