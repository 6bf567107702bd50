#include "metrology/geometry/screen.hpp"

#include <gtest/gtest.h>

#include "metrology/geometry/rotation.hpp"

namespace pmd {
namespace {

ScreenModel test_screen(bool with_sag) {
  ScreenModel s;
  s.width_px = 3840;
  s.height_px = 2160;
  s.pitch_u_mm = s.pitch_v_mm = 0.2451;
  s.R_sc = Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.2, 1, 0.1).normalized()).toRotationMatrix();
  s.t_sc = Eigen::Vector3d(-400, -250, 900);
  if (with_sag) {
    SagGrid g;
    g.nx = 9;
    g.ny = 5;
    g.du = 480;
    g.dv = 540;
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double a = (i - 4) / 4.0, b = (j - 2) / 2.0;
        g.z_mm.push_back(1.9 * (1 - a * a) * (1 - b * b));
      }
    s.sag = g;
  }
  return s;
}

TEST(Screen, RayToScreenPointHitsIt) {
  for (bool sag : {false, true}) {
    const ScreenModel s = test_screen(sag);
    const Eigen::Vector3d origin(10, -5, 3);
    for (double u : {0.0, 1234.5, 3839.0})
      for (double v : {0.0, 999.25, 2159.0}) {
        const Eigen::Vector3d P = screen_point_camera(s, u, v);
        const auto hit = intersect_screen(s, origin, (P - origin).normalized());
        ASSERT_TRUE(hit.has_value());
        EXPECT_NEAR(hit->x(), u, 1e-6) << "sag=" << sag;
        EXPECT_NEAR(hit->y(), v, 1e-6) << "sag=" << sag;
      }
  }
}

TEST(Screen, RayAwayFromScreenMisses) {
  const ScreenModel s = test_screen(false);
  const Eigen::Vector3d origin(0, 0, 0);
  const Eigen::Vector3d P = screen_point_camera(s, 100, 100);
  EXPECT_FALSE(intersect_screen(s, origin, -(P - origin).normalized()).has_value());
}

TEST(Screen, ValidateRejectsBadSag) {
  ScreenModel s = test_screen(true);
  s.sag->z_mm.pop_back();
  const Status st = validate(s);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.error().field, "screen.sag.z_mm");
}

}  // namespace
}  // namespace pmd
