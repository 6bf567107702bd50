#include "metrology/geometry/camera.hpp"

#include <gtest/gtest.h>

#include "metrology/geometry/rotation.hpp"

namespace pmd {
namespace {

CameraModel test_camera() {
  CameraModel c;
  c.width = 1920;
  c.height = 1200;
  c.K << 2730.4, 0, 959.5, 0, 2730.4, 599.5, 0, 0, 1;
  c.dist = {-0.12, 0.08, 0.0004, -0.0003, -0.01};
  c.R_wc = look_at_R({-200, 0, 450}, {0, 0, 0}, {0, -1, 0});
  c.t_wc = -c.R_wc * Eigen::Vector3d(-200, 0, 450);
  return c;
}

TEST(Camera, UndistortInvertsDistort) {
  const CameraModel c = test_camera();
  for (double x = -0.4; x <= 0.4; x += 0.1)
    for (double y = -0.3; y <= 0.3; y += 0.1) {
      const Eigen::Vector2d xn(x, y);
      const Eigen::Vector2d back = undistort(c.dist, distort(c.dist, xn));
      EXPECT_NEAR((back - xn).norm(), 0.0, 1e-12);
    }
}

TEST(Camera, RayThroughProjectedPointReturnsToIt) {
  const CameraModel c = test_camera();
  const Eigen::Vector3d X_w(37.0, -52.0, 1.5);
  const Eigen::Vector2d px = project_world(c, X_w);
  const Eigen::Vector3d ray = pixel_ray_world(c, px);
  const Eigen::Vector3d to_point = (X_w - c.center_w()).normalized();
  EXPECT_NEAR((ray - to_point).norm(), 0.0, 1e-12);
}

TEST(Camera, PointBehindCameraProjectsToNaN) {
  const CameraModel c = test_camera();
  EXPECT_TRUE(std::isnan(project_camera(c, {0, 0, -1}).x()));
}

TEST(Camera, ValidateNamesTheField) {
  CameraModel c = test_camera();
  c.K(0, 0) = -1;
  Status s = validate(c);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "camera.K");
  c = test_camera();
  c.R_wc(0, 0) = 2;
  s = validate(c);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "camera.R_wc");
  EXPECT_TRUE(validate(test_camera()).ok());
}

}  // namespace
}  // namespace pmd
