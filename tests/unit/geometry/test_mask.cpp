#include "metrology/core/mask.hpp"

#include <gtest/gtest.h>

namespace pmd {
namespace {

TEST(Mask, ErodesASquareAroundAHole) {
  Image<std::uint8_t> m(20, 10, 1);
  m(7, 4) = 0;
  const auto e = erode(m, 2, Border::kValid);
  int removed = 0;
  for (int y = 0; y < 10; ++y)
    for (int x = 0; x < 20; ++x) {
      const bool near = std::abs(x - 7) <= 2 && std::abs(y - 4) <= 2;
      EXPECT_EQ(e(x, y), near ? 0 : 1) << x << "," << y;
      removed += e(x, y) ? 0 : 1;
    }
  EXPECT_EQ(removed, 25);
}

TEST(Mask, BorderPolicy) {
  const Image<std::uint8_t> m(6, 5, 1);
  const auto keep = erode(m, 1, Border::kValid);
  const auto cut = erode(m, 1, Border::kInvalid);
  EXPECT_EQ(keep(0, 0), 1);
  EXPECT_EQ(cut(0, 0), 0);
  EXPECT_EQ(cut(1, 1), 1);
  EXPECT_EQ(cut(5, 2), 0);
  EXPECT_EQ(erode(m, 0, Border::kInvalid).data, m.data);
}

}  // namespace
}  // namespace pmd
