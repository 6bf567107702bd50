// sample_uv: Keys bicubic (a = -0.5) reproduces polynomials up to degree 2
// exactly (Keys 1981, eq. 25); the bilinear fallback reproduces bilinear
// functions exactly; no sample without its 2x2 support.
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "metrology/reconstruction/sampling.hpp"

namespace pmd {
namespace {

template <class F>
Image<float> field(int w, int h, F f) {
  Image<float> img(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) img(x, y) = static_cast<float>(f(x, y));
  return img;
}

// Values of a few units in float: 1e-5 is a few float ulps, not a model error.
constexpr double kFloatTol = 1e-5;

TEST(Sampling, BicubicReproducesQuadraticsExactly) {
  auto qu = [](double x, double y) { return 3 + 0.5 * x + 0.25 * y + 0.01 * x * x - 0.02 * x * y + 0.003 * y * y; };
  auto qv = [](double x, double y) { return -2 + 0.1 * x - 0.4 * y - 0.004 * x * x + 0.01 * x * y + 0.02 * y * y; };
  const Image<float> u = field(20, 16, qu), v = field(20, 16, qv);
  for (double px : {2.0, 5.3, 7.75, 12.5, 16.01})
    for (double py : {2.0, 3.6, 9.1, 12.99}) {
      double su = 0, sv = 0;
      ASSERT_TRUE(sample_uv(u, v, px, py, &su, &sv)) << px << ", " << py;
      EXPECT_NEAR(su, qu(px, py), kFloatTol) << px << ", " << py;
      EXPECT_NEAR(sv, qv(px, py), kFloatTol) << px << ", " << py;
    }
}

TEST(Sampling, BilinearFallbackWhereTheBicubicSupportIsIncompleteIsExactForBilinearFields) {
  auto bu = [](double x, double y) { return 1 + 2 * x + 3 * y + 0.5 * x * y; };
  Image<float> u = field(12, 12, bu), v = field(12, 12, bu);
  // (4.4, 5.5): the 4x4 support is columns 3..6, rows 4..7; a hole at
  // (3, 4) leaves the 2x2 support (4..5, 5..6) whole.
  u(3, 4) = NAN;
  double su = 0, sv = 0;
  ASSERT_TRUE(sample_uv(u, v, 4.4, 5.5, &su, &sv));
  EXPECT_NEAR(su, bu(4.4, 5.5), kFloatTol);
  EXPECT_NEAR(sv, bu(4.4, 5.5), kFloatTol);
}

TEST(Sampling, NoSampleWithoutTheTwoByTwoSupport) {
  auto f = [](double x, double y) { return x + y; };
  Image<float> u = field(12, 12, f), v = field(12, 12, f);
  double su = 0, sv = 0;
  u(5, 6) = NAN;  // a corner of the cell of (4.4, 5.5)
  EXPECT_FALSE(sample_uv(u, v, 4.4, 5.5, &su, &sv));
  v(8, 8) = NAN;  // either map missing is enough
  EXPECT_FALSE(sample_uv(u, v, 8.2, 8.7, &su, &sv));
  EXPECT_FALSE(sample_uv(u, v, -3.0, 4.0, &su, &sv));
  EXPECT_FALSE(sample_uv(u, v, 4.0, 40.0, &su, &sv));
  EXPECT_FALSE(sample_uv(u, v, NAN, 4.0, &su, &sv));
  EXPECT_TRUE(sample_uv(u, v, 2.5, 2.5, &su, &sv));
}

// sample_uv_many at every instruction set against sample_uv point by
// point, bit for bit: points inside, on the edges (bicubic to bilinear to
// none), off the image and not numbers, on maps with holes (a NaN in a
// 4 x 4 block sends a point to the bilinear fallback); an odd count, so
// that every vector loop's remainder and a second chunk run.
TEST(Sampling, ManyPointsAtOnceAreSampleUvPointByPoint) {
  const int w = 61, h = 47;
  Image<float> u = field(w, h, [](double x, double y) { return 100 + 3.1 * x + 0.7 * y + 0.013 * x * y; });
  Image<float> v = field(w, h, [](double x, double y) { return -40 + 0.2 * x - 2.9 * y + 0.021 * x * x; });
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int k = 0; k < 40; ++k) u((k * 37) % w, (k * 11) % h) = nan;
  for (int k = 0; k < 25; ++k) v((k * 13) % w, (k * 29) % h) = nan;
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> along_x(-3.0, w + 2.0), along_y(-3.0, h + 2.0);
  const std::size_t n = 1237;
  std::vector<double> px(n), py(n);
  for (std::size_t k = 0; k < n; ++k) {
    px[k] = along_x(rng);
    py[k] = along_y(rng);
  }
  px[5] = std::numeric_limits<double>::quiet_NaN();
  py[6] = std::numeric_limits<double>::infinity();
  px[7] = 1.0;  // on the first bicubic column exactly
  px[8] = w - 3.0;
  std::vector<double> ru(n), rv(n);
  std::vector<unsigned char> rok(n);
  std::size_t sampled = 0;
  for (std::size_t k = 0; k < n; ++k) {
    rok[k] = sample_uv(u, v, px[k], py[k], &ru[k], &rv[k]) ? 1 : 0;
    sampled += rok[k];
  }
  ASSERT_GT(sampled, n / 2);
  ASSERT_LT(sampled, n);
  for (cpu::Isa isa : cpu::supported()) {
    std::vector<double> su(n), sv(n);
    std::vector<unsigned char> ok(n);
    sample_uv_many(u, v, px.data(), py.data(), n, su.data(), sv.data(), ok.data(), isa);
    std::size_t differ = 0;
    for (std::size_t k = 0; k < n; ++k)
      if (ok[k] != rok[k] || (ok[k] && (std::memcmp(&su[k], &ru[k], sizeof(double)) != 0 ||
                                        std::memcmp(&sv[k], &rv[k], sizeof(double)) != 0)))
        ++differ;
    EXPECT_EQ(differ, 0u) << cpu::name(isa);
  }
}

}  // namespace
}  // namespace pmd
