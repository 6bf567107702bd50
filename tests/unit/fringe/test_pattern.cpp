#include "metrology/fringe/pattern.hpp"

#include <cmath>

#include <gtest/gtest.h>

namespace pmd {
namespace {

TEST(Pattern, ProfileIsGammaPrecompensated) {
  const FringeFrame f{Axis::kU, 64, 3, 8, 0.5, 0.45};
  const double gamma = 2.2;
  const auto prof = pattern_profile(f, 3840, gamma);
  ASSERT_EQ(prof.size(), 3840u);
  for (int a : {0, 17, 1000, 3839}) {
    const double shown = std::pow(prof[static_cast<std::size_t>(a)] / 255.0, gamma);
    // 8-bit codes: the displayed linear value is within half a code step of
    // the intended one, measured through the panel's gamma.
    const double code_step = gamma * std::pow(std::max(f.value(a), 1e-3), 1.0 - 1.0 / gamma) / 255.0;
    EXPECT_NEAR(shown, f.value(a), 0.5 * code_step + 1e-12) << a;
  }
}

TEST(Pattern, ImageIsConstantAcrossTheOtherAxis) {
  const FringeFrame f{Axis::kV, 40, 1, 4, 0.5, 0.4};
  const auto img = pattern_image(f, 16, 100, 1.0);
  for (int y = 0; y < 100; ++y)
    for (int x = 1; x < 16; ++x) EXPECT_EQ(img[static_cast<std::size_t>(y * 16 + x)], img[static_cast<std::size_t>(y * 16)]);
  EXPECT_NE(img[0], img[16 * 10]);
}

TEST(Pattern, DefaultSequenceCoversTheScreen) {
  const FringeSequence s = default_sequence(3840, 2160);
  EXPECT_TRUE(validate(s, 3840, 2160).ok());
  EXPECT_EQ(s.frames().size(), 48u);
  EXPECT_GE(s.periods_u_px.front(), 3840);
  EXPECT_GE(s.periods_v_px.front(), 2160);
  EXPECT_TRUE(period_rule_warnings(s).empty());
}

TEST(Pattern, ValidateNamesTheField) {
  FringeSequence s = default_sequence(3840, 2160);
  s.steps = 2;
  EXPECT_EQ(validate(s, 3840, 2160).error().field, "steps");
  s = default_sequence(3840, 2160);
  s.periods_u_px = {2000, 64};
  EXPECT_EQ(validate(s, 3840, 2160).error().field, "periods_u_px");
}

TEST(Pattern, ParasiticErrorMatchesPaperSection63) {
  // h < 1 um, M1 = M2, 32 px period, 0.2451 mm pitch: delta = 8.01e-4 rad.
  EXPECT_NEAR(parasitic_phase_error_rad(0.001, 32, 0.2451, 1.0), 8.01e-4, 0.005e-4);
  // The error falls as the period grows (eq. 19).
  EXPECT_LT(parasitic_phase_error_rad(0.001, 64, 0.2451, 1.0), parasitic_phase_error_rad(0.001, 32, 0.2451, 1.0));
  // Weaker rear reflection, thick layer: bounded by asin(M2/M1).
  EXPECT_NEAR(parasitic_phase_error_rad(10.0, 32, 0.2451, 0.3), std::asin(0.3), 1e-12);
}

TEST(Pattern, PeriodRuleWarnsBelow32px) {
  FringeSequence s = default_sequence(3840, 2160);
  s.periods_v_px.push_back(16);
  const auto w = period_rule_warnings(s);
  ASSERT_EQ(w.size(), 1u);
  EXPECT_NE(w[0].find("periods_v_px"), std::string::npos);
}

}  // namespace
}  // namespace pmd
