// sample_uv: Keys bicubic (a = -0.5) reproduces polynomials up to degree 2
// exactly (Keys 1981, eq. 25); the bilinear fallback reproduces bilinear
// functions exactly; no sample without its 2x2 support.
#include <cmath>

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

}  // namespace
}  // namespace pmd
