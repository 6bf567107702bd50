#include "sim/rng.hpp"

#include <bit>
#include <cmath>
#include <set>
#include <vector>

#include <gtest/gtest.h>

namespace pmd::sim {
namespace {

// The Ziggurat normal has the moments and tails of N(0, 1).
TEST(Rng, ZigguratIsStandardNormal) {
  Rng rng(12345);
  const int n = 4'000'000;
  double m1 = 0, m2 = 0, m4 = 0;
  int beyond1 = 0, beyond2 = 0, beyond3 = 0, beyond4 = 0, negative = 0;
  for (int i = 0; i < n; ++i) {
    const double z = rng.normal();
    m1 += z;
    m2 += z * z;
    m4 += z * z * z * z;
    const double a = std::abs(z);
    beyond1 += a > 1;
    beyond2 += a > 2;
    beyond3 += a > 3;
    beyond4 += a > 3.8;  // beyond the Ziggurat's tail start R = 3.44
    negative += z < 0;
  }
  m1 /= n;
  m2 /= n;
  m4 /= n;
  EXPECT_NEAR(m1, 0.0, 0.002);
  EXPECT_NEAR(m2, 1.0, 0.003);
  EXPECT_NEAR(m4, 3.0, 0.03);
  EXPECT_NEAR(beyond1 / static_cast<double>(n), 0.317311, 0.001);
  EXPECT_NEAR(beyond2 / static_cast<double>(n), 0.0455003, 0.0004);
  EXPECT_NEAR(beyond3 / static_cast<double>(n), 0.0026998, 0.0001);
  EXPECT_NEAR(beyond4 / static_cast<double>(n), 1.4472e-4, 0.25e-4);
  EXPECT_NEAR(negative / static_cast<double>(n), 0.5, 0.001);
}

TEST(Rng, BoxMullerIsStandardNormal) {
  Rng rng(99);
  const int n = 1'000'000;
  double m2 = 0;
  int beyond2 = 0;
  for (int i = 0; i < n; i += 2) {
    double a = 0, b = 0;
    rng.normal_pair(a, b);
    m2 += a * a + b * b;
    beyond2 += (std::abs(a) > 2) + (std::abs(b) > 2);
  }
  EXPECT_NEAR(m2 / n, 1.0, 0.005);
  EXPECT_NEAR(beyond2 / static_cast<double>(n), 0.0455003, 0.001);
}

TEST(Rng, FrameSeedsAreDistinctAndReproducible) {
  std::set<std::uint64_t> seen;
  for (std::uint64_t seed : {0ULL, 1ULL, 2ULL})
    for (std::uint64_t k = 0; k < 1000; ++k) seen.insert(frame_seed(seed, k));
  EXPECT_EQ(seen.size(), 3000u);
  EXPECT_EQ(frame_seed(5, 7), frame_seed(5, 7));
  Rng a(frame_seed(5, 7)), b(frame_seed(5, 7));
  for (int i = 0; i < 100; ++i) EXPECT_EQ(a.normal(), b.normal());
}

// normals() gives the numbers of as many normal() calls, in their order,
// and leaves the generator where those calls leave it: the renderer's
// frames stay bit-identical to those rendered a deviate at a time. Four
// million deviates reach the tail and the wedge test (about 1 % of draws).
TEST(Rng, NormalsAreTheSequenceOfNormal) {
  for (const std::uint64_t seed : {std::uint64_t{1}, std::uint64_t{12345}, frame_seed(7, 3)}) {
    Rng one(seed), block(seed);
    std::vector<double> z(4'000'000);
    std::vector<double> ones(z.size());
    for (double& v : ones) v = one.normal();
    // Blocks of uneven sizes, an empty one among them.
    std::size_t at = 0;
    for (const std::size_t len : {std::size_t{0}, std::size_t{1}, std::size_t{7}, std::size_t{4096}, std::size_t{1000}}) {
      block.normals({z.data() + at, len});
      at += len;
    }
    block.normals({z.data() + at, z.size() - at});
    std::size_t tails = 0;
    for (std::size_t i = 0; i < z.size(); ++i) {
      ASSERT_EQ(std::bit_cast<std::uint64_t>(z[i]), std::bit_cast<std::uint64_t>(ones[i])) << "seed " << seed << ", deviate " << i;
      tails += std::abs(z[i]) > ZigguratTables::kR;
    }
    EXPECT_GT(tails, 1000u);  // the tail's own path was taken
    EXPECT_EQ(block.next(), one.next());
  }
}

}  // namespace
}  // namespace pmd::sim
