// Height-difference stencils along one line: the published formulas, their
// polynomial exactness, and the fall-back rules for short runs and gaps.
#include "metrology/integration/stencils.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <vector>

namespace pmd::integration_detail {
namespace {

struct Line {
  std::vector<double> s;
  std::vector<std::uint8_t> valid;
};

// Slope s(x) = p'(x) sampled at x = x0 + k h; `valid` marks the samples kept.
Line sample(const std::function<double(double)>& slope, int n, double x0, double h,
            const std::vector<int>& missing = {}) {
  Line l{std::vector<double>(static_cast<std::size_t>(n)), std::vector<std::uint8_t>(static_cast<std::size_t>(n), 1)};
  for (int k = 0; k < n; ++k) l.s[static_cast<std::size_t>(k)] = slope(x0 + k * h);
  for (int k : missing) {
    l.s[static_cast<std::size_t>(k)] = kNaN;
    l.valid[static_cast<std::size_t>(k)] = 0;
  }
  return l;
}

std::vector<double> differences(Integrator m, const Line& l, double h) {
  std::vector<double> g(l.s.size() - 1);
  LineWorkspace ws;
  line_differences(m, l.s, l.valid, h, g, ws);
  return g;
}

// Max |g_k - (z(x_{k+1}) - z(x_k))| over the pairs in [first, last).
double max_error(const std::vector<double>& g, const std::function<double(double)>& z, double x0, double h,
                 std::size_t first = 0, std::size_t last = 0) {
  if (last == 0) last = g.size();
  double worst = 0.0;
  for (std::size_t k = first; k < last; ++k) {
    if (!std::isfinite(g[k])) continue;
    const double xk = x0 + static_cast<double>(k) * h;
    worst = std::max(worst, std::abs(g[k] - (z(xk + h) - z(xk))));
  }
  return worst;
}

const auto kZ2 = [](double x) { return 0.3 * x * x - 0.2 * x; };          // slope degree 1
const auto kS2 = [](double x) { return 0.6 * x - 0.2; };
const auto kZ3 = [](double x) { return 0.05 * x * x * x + 0.3 * x * x; };  // slope degree 2
const auto kS3 = [](double x) { return 0.15 * x * x + 0.6 * x; };
const auto kZ4 = [](double x) { return 0.01 * x * x * x * x - 0.05 * x * x * x + x; };  // slope degree 3
const auto kS4 = [](double x) { return 0.04 * x * x * x - 0.15 * x * x + 1.0; };

TEST(IntegrationStencils, AllMethodsExactForLinearSlopes) {
  for (Integrator m : {Integrator::kTfli, Integrator::kHfli, Integrator::kSli, Integrator::kSlih}) {
    const Line l = sample(kS2, 20, -3.0, 0.5, {7});
    const auto g = differences(m, l, 0.5);
    EXPECT_LT(max_error(g, kZ2, -3.0, 0.5), 1e-12) << to_string(m);
    EXPECT_TRUE(std::isnan(g[6]) && std::isnan(g[7])) << "no equation across the gap, " << to_string(m);
  }
}

TEST(IntegrationStencils, TfliIsTheTrapezoid) {
  const Line l = sample([](double x) { return std::sin(x); }, 6, 0.0, 0.3);
  const auto g = differences(Integrator::kTfli, l, 0.3);
  for (std::size_t k = 0; k < g.size(); ++k) EXPECT_DOUBLE_EQ(g[k], 0.15 * (l.s[k] + l.s[k + 1]));
}

TEST(IntegrationStencils, HfliIsLiEtAlInsideAndTrapezoidAtRunEnds) {
  const Line l = sample([](double x) { return std::sin(x); }, 8, 0.0, 0.3);
  const auto g = differences(Integrator::kHfli, l, 0.3);
  EXPECT_DOUBLE_EQ(g[0], 0.15 * (l.s[0] + l.s[1]));
  EXPECT_DOUBLE_EQ(g[6], 0.15 * (l.s[6] + l.s[7]));
  for (std::size_t k = 1; k + 1 < g.size(); ++k)
    EXPECT_NEAR(g[k], 0.3 * (-l.s[k - 1] + 13 * l.s[k] + 13 * l.s[k + 1] - l.s[k + 2]) / 24, 1e-15);
  // Exact for cubic slopes on the inner intervals.
  const auto g4 = differences(Integrator::kHfli, sample(kS4, 12, -2.0, 0.5), 0.5);
  EXPECT_LT(max_error(g4, kZ4, -2.0, 0.5, 1, g4.size() - 1), 1e-12);
}

TEST(IntegrationStencils, SliIntegratesTheNotAKnotSplineExactly) {
  // A not-a-knot spline reproduces cubics, so cubic slopes integrate exactly
  // on every interval of a run of >= 4 samples.
  for (int n : {4, 5, 6, 13}) {
    const auto g = differences(Integrator::kSli, sample(kS4, n, -1.0, 0.25), 0.25);
    EXPECT_LT(max_error(g, kZ4, -1.0, 0.25), 1e-12) << n << " samples";
  }
  // Runs of 2 or 3 samples fall back to the trapezoid (Huang et al. 2017).
  const Line l = sample(kS3, 3, 0.0, 1.0);
  const auto g = differences(Integrator::kSli, l, 1.0);
  EXPECT_DOUBLE_EQ(g[0], 0.5 * (l.s[0] + l.s[1]));
}

TEST(IntegrationStencils, SliMatchesAKnownSplineIntegral) {
  // s = |x| sampled at x = -2..2 (h = 1). Not-a-knot at x = -1 and x = 1
  // leaves two cubic pieces meeting at 0; moments solved by hand below.
  const Line l{{2, 1, 0, 1, 2}, {1, 1, 1, 1, 1}};
  std::vector<double> g(4);
  LineWorkspace ws;
  line_differences(Integrator::kSli, l.s, l.valid, 1.0, g, ws);
  // Moments (h = 1): mu_1 = mu_3 = 0, mu_2 from mu_1 + 4 mu_2 + mu_3 = 12 -> 3,
  // mu_0 = 2 mu_1 - mu_2 = -3, mu_4 = -3. g_0 = (2+1)/2 - (-3+0)/24.
  EXPECT_NEAR(g[0], 1.5 + 3.0 / 24.0, 1e-14);
  EXPECT_NEAR(g[1], 0.5 - 3.0 / 24.0, 1e-14);
  EXPECT_NEAR(g[2], 0.5 - 3.0 / 24.0, 1e-14);
  EXPECT_NEAR(g[3], 1.5 + 3.0 / 24.0, 1e-14);
}

TEST(IntegrationStencils, SlihCentredStencilIsEighthOrder) {
  const DerivativeStencil st = slih_stencil(kSlihFullPattern);
  ASSERT_EQ(st.n, 9);
  const double expect[] = {1.0 / 280, -4.0 / 105, 1.0 / 5, -4.0 / 5, 0, 4.0 / 5, -1.0 / 5, 4.0 / 105, -1.0 / 280};
  for (int q = 0; q < st.n; ++q) {
    const auto k = static_cast<std::size_t>(q);
    EXPECT_NEAR(st.w[k], expect[st.offset[k] + 4], 1e-15) << "offset " << st.offset[k];
  }
}

TEST(IntegrationStencils, SlihStencilsDifferentiatePolynomialsAndBoundNoise) {
  // Every validity pattern around a node (self valid): the stencil is exact
  // for polynomials up to its degree and its noise gain is bounded.
  for (std::uint32_t pattern = 0; pattern < (1u << (2 * kSlihReach + 1)); pattern += 37) {
    const std::uint32_t p = pattern | (1u << kSlihReach);
    const DerivativeStencil st = slih_stencil(p);
    if (st.n == 0) continue;  // isolated sample
    double gain2 = 0.0;
    for (int deg = 0; deg < st.n; ++deg) {
      double acc = 0.0;
      for (int q = 0; q < st.n; ++q) {
        const auto k = static_cast<std::size_t>(q);
        ASSERT_TRUE((p >> (st.offset[k] + kSlihReach)) & 1u) << "uses a missing sample";
        acc += st.w[k] * std::pow(st.offset[k], deg);
      }
      EXPECT_NEAR(acc, deg == 1 ? 1.0 : 0.0, 1e-9) << "pattern " << p << " degree " << deg;
    }
    for (int q = 0; q < st.n; ++q) gain2 += st.w[static_cast<std::size_t>(q)] * st.w[static_cast<std::size_t>(q)];
    EXPECT_TRUE(std::sqrt(gain2) <= kSlihMaxGain || st.n == 2) << "pattern " << p;
  }
}

TEST(IntegrationStencils, SlihExactForQuadraticSlopesEverywhereAndCubicInside) {
  const auto g3 = differences(Integrator::kSlih, sample(kS3, 30, -4.0, 0.5), 0.5);
  EXPECT_LT(max_error(g3, kZ3, -4.0, 0.5), 1e-12);
  const auto g4 = differences(Integrator::kSlih, sample(kS4, 30, -4.0, 0.5), 0.5);
  EXPECT_LT(max_error(g4, kZ4, -4.0, 0.5, 3, g4.size() - 3), 1e-12);
}

TEST(IntegrationStencils, SlihShortRunsAndGaps) {
  // A 3-sample run alone on its line integrates a quadratic slope exactly
  // (SLI's trapezoid fall-back does not).
  const Line l3 = sample(kS3, 3, 1.0, 1.0);
  EXPECT_LT(max_error(differences(Integrator::kSlih, l3, 1.0), kZ3, 1.0, 1.0), 1e-12);
  EXPECT_GT(max_error(differences(Integrator::kSli, l3, 1.0), kZ3, 1.0, 1.0), 1e-3);
  // A 2-sample run between gaps borrows derivatives from across the gaps and
  // stays exact for quadratic slopes.
  const Line lg = sample(kS3, 15, -2.0, 0.5, {5, 8});
  const auto g = differences(Integrator::kSlih, lg, 0.5);
  ASSERT_TRUE(std::isfinite(g[6]));
  EXPECT_LT(max_error(g, kZ3, -2.0, 0.5), 1e-12);
  // An isolated sample gives no equation.
  const Line l1 = sample(kS3, 5, 0.0, 1.0, {1, 3});
  for (double v : differences(Integrator::kSlih, l1, 1.0)) EXPECT_TRUE(std::isnan(v));
}

}  // namespace
}  // namespace pmd::integration_detail
