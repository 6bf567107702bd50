// The published accuracy figures (paper section 5 / Figure 14; Huang et al.
// 2017) on z = cos(2 pi x^2/3000) cos(2 pi y^2/3000), x, y = 1..256 at unit
// spacing, exact analytic slopes, error RMS after removing the mean.
#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include "metrology/integration/integrate.hpp"
#include "surfaces.hpp"

namespace pmd {
namespace {

// "Masked": samples where either slope component exceeds 0.9 in magnitude
// are removed (docs/integration.md); 1202 of 65536 samples.
test::Sampled chirp(bool masked) {
  test::Sampled s = test::chirp_surface();
  if (masked)
    for (int j = 0; j < s.z.grid.ny; ++j)
      for (int i = 0; i < s.z.grid.nx; ++i)
        if (std::abs(s.sx(i, j)) > 0.9 || std::abs(s.sy(i, j)) > 0.9) test::drop(s, i, j);
  return s;
}

double chirp_rms(Integrator m, bool masked) {
  const test::Sampled s = chirp(masked);
  IntegrationOptions o;
  o.method = m;
  o.seed_x_mm = 128;
  o.seed_y_mm = 128;
  IntegrationReport rep;
  auto z = integrate(s.sx, s.sy, o, nullptr, &rep);
  EXPECT_TRUE(z.ok()) << (z.ok() ? "" : z.error().message());
  if (!z.ok()) return 1e9;
  std::size_t n = 0;
  const double rms = test::rms_after_mean(*z, s.z, &n);
  EXPECT_EQ(n, rep.samples_used);
  std::printf("[ chirp    ] %-4s %-8s rms %.4e over %zu samples (%d islands, %zu dropped)\n", to_string(m),
              masked ? "masked" : "complete", rms, n, rep.islands, rep.samples_dropped);
  ::testing::Test::RecordProperty(std::string(to_string(m)) + (masked ? "_masked_rms" : "_rms"), std::to_string(rms));
  return rms;
}

TEST(IntegrationAccuracy, TfliReproducesPublishedRms) { EXPECT_NEAR(chirp_rms(Integrator::kTfli, false), 2.60e-2, 0.03 * 2.60e-2); }
TEST(IntegrationAccuracy, HfliReproducesPublishedRms) { EXPECT_NEAR(chirp_rms(Integrator::kHfli, false), 5.84e-3, 0.03 * 5.84e-3); }
TEST(IntegrationAccuracy, SliReproducesPublishedRms) { EXPECT_NEAR(chirp_rms(Integrator::kSli, false), 9.64e-4, 0.03 * 9.64e-4); }
TEST(IntegrationAccuracy, SlihAtLeastAsGoodAsSli) { EXPECT_LE(chirp_rms(Integrator::kSlih, false), 9.7e-4); }

TEST(IntegrationAccuracy, SlihRobustToMaskedHighSlopes) {
  const double slih = chirp_rms(Integrator::kSlih, true);
  const double tfli = chirp_rms(Integrator::kTfli, true);
  EXPECT_LE(slih, 1.1e-3);
  EXPECT_LE(5.0 * slih, tfli);
  // Not published targets, printed for docs/integration.md.
  chirp_rms(Integrator::kHfli, true);
  chirp_rms(Integrator::kSli, true);
}

TEST(IntegrationAccuracy, MaskedChirpIslands) {
  // The mask cuts 9 islands; the seed's island keeps all but 20 samples.
  const test::Sampled s = chirp(true);
  IntegrationOptions o;
  o.seed_x_mm = 128;
  o.seed_y_mm = 128;
  IntegrationReport rep;
  auto z = integrate(s.sx, s.sy, o, nullptr, &rep);
  ASSERT_TRUE(z.ok());
  EXPECT_EQ(rep.islands, 9);
  EXPECT_EQ(rep.samples_used + rep.samples_dropped, test::count_finite(s.sx));
  EXPECT_EQ(rep.samples_dropped, 20u);
  EXPECT_EQ(test::count_finite(*z), rep.samples_used);
}

// Slope noise only: the Hermite derivative stencils must not make the
// heights at data edges noisier than the spline method does (this is what
// limits the one-sided stencils, kSlihMaxGain). Local noise = height minus
// the mean of its valid 4-neighbours, at nodes with a missing neighbour.
TEST(IntegrationAccuracy, SlihEdgeNoiseNoWorseThanSli) {
  const test::Sampled mask = chirp(true);
  for (bool masked : {false, true}) {
    Map sx(mask.z.grid, 0.0), sy(mask.z.grid, 0.0);
    std::mt19937 rng(7);
    std::normal_distribution<double> noise(0.0, 1e-3);
    for (double& v : sx.v) v = noise(rng);
    for (double& v : sy.v) v = noise(rng);
    if (masked)
      for (std::size_t p = 0; p < sx.v.size(); ++p)
        if (!std::isfinite(mask.sx.v[p])) sx.v[p] = sy.v[p] = kNaN;
    auto edge_noise = [&](Integrator m) {
      IntegrationOptions o;
      o.method = m;
      o.seed_x_mm = 128;
      o.seed_y_mm = 128;
      auto z = integrate(sx, sy, o);
      EXPECT_TRUE(z.ok());
      if (!z.ok()) return 1e9;
      const Grid& g = z->grid;
      double e2 = 0.0;
      int n = 0;
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) {
          if (!z->valid(i, j)) continue;
          double acc = 0.0;
          int k = 0;
          for (auto [di, dj] : {std::pair{-1, 0}, {1, 0}, {0, -1}, {0, 1}}) {
            const int ii = i + di, jj = j + dj;
            if (ii >= 0 && ii < g.nx && jj >= 0 && jj < g.ny && z->valid(ii, jj)) {
              acc += (*z)(ii, jj);
              ++k;
            }
          }
          if (k == 0 || k == 4) continue;
          const double r = (*z)(i, j) - acc / k;
          e2 += r * r;
          ++n;
        }
      const double rms = std::sqrt(e2 / n);
      std::printf("[ noise    ] %-4s %-8s edge local noise %.3e\n", to_string(m), masked ? "masked" : "complete", rms);
      return rms;
    };
    const double tfli = edge_noise(Integrator::kTfli), sli = edge_noise(Integrator::kSli),
                 slih = edge_noise(Integrator::kSlih);
    EXPECT_LE(slih, 1.05 * sli);
    EXPECT_LE(slih, 1.5 * tfli);
  }
}

}  // namespace
}  // namespace pmd
