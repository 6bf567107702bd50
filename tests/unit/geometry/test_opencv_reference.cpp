// The camera model against OpenCV's own implementation of the same model
// (cv::projectPoints, cv::undistortPoints), over the whole image: the
// simulator and the reconstruction share geometry/camera.*, so only an
// outside implementation can catch a mistake they would share.
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "metrology/geometry/camera.hpp"

namespace pmd {
namespace {

// The section 6.1 camera (1920 x 1200, 16 mm / 5.86 um), once with the
// simulator's mild barrel and once with a strong distortion using all five
// coefficients, so every term is exercised.
std::vector<CameraModel> cameras() {
  CameraModel c;
  c.width = 1920;
  c.height = 1200;
  const double f = 16.0 / 0.00586;
  c.K << f, 0, 959.5, 0, f, 599.5, 0, 0, 1;
  c.dist = {-0.05, 0, 0, 0, 0};
  CameraModel s = c;
  s.K(0, 1) = 0.0;
  s.K(0, 2) = 951.25;
  s.K(1, 2) = 612.0;
  s.K(1, 1) = 1.002 * f;
  s.dist = {-0.28, 0.11, 8e-4, -5e-4, -0.02};
  return {c, s};
}

cv::Mat cv_K(const CameraModel& c) {
  cv::Mat K(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) K.at<double>(r, k) = c.K(r, k);
  return K;
}
cv::Mat cv_dist(const CameraModel& c) { return (cv::Mat_<double>(1, 5) << c.dist[0], c.dist[1], c.dist[2], c.dist[3], c.dist[4]); }

// Every 8th pixel of the image, corners and edges included.
std::vector<cv::Point2d> pixel_lattice(const CameraModel& c) {
  std::vector<cv::Point2d> px;
  for (int y = 0; y < c.height; y += 8)
    for (int x = 0; x < c.width; x += 8) px.emplace_back(x, y);
  for (int y = 0; y < c.height; y += 8) px.emplace_back(c.width - 1, y);
  px.emplace_back(c.width - 1, c.height - 1);
  return px;
}

TEST(OpenCvReference, ProjectionMatchesProjectPointsOverTheWholeImage) {
  for (const CameraModel& c : cameras()) {
    // World points on the rays of the lattice pixels at ~700 mm, found
    // through OpenCV's inverse so that the point set is OpenCV's own.
    const std::vector<cv::Point2d> px = pixel_lattice(c);
    std::vector<cv::Point2d> xn;
    cv::undistortPoints(px, xn, cv_K(c), cv_dist(c), cv::noArray(), cv::noArray(),
                        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 200, 1e-15));
    std::vector<cv::Point3d> X;
    for (std::size_t k = 0; k < xn.size(); ++k) {
      const double z = 650.0 + 100.0 * static_cast<double>(k % 7) / 6.0;
      X.emplace_back(xn[k].x * z, xn[k].y * z, z);
    }
    std::vector<cv::Point2d> cv_px;
    cv::projectPoints(X, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), cv_K(c), cv_dist(c), cv_px);
    double worst_fwd = 0, worst_roundtrip = 0;
    for (std::size_t k = 0; k < X.size(); ++k) {
      const Eigen::Vector2d p = project_camera(c, {X[k].x, X[k].y, X[k].z});
      worst_fwd = std::max(worst_fwd, std::hypot(p.x() - cv_px[k].x, p.y() - cv_px[k].y));
      worst_roundtrip = std::max(worst_roundtrip, std::hypot(p.x() - px[k].x, p.y() - px[k].y));
    }
    std::printf("k1 %.2f: |ours - projectPoints| %.2e px, round trip %.2e px over %zu pixels\n", c.dist[0], worst_fwd,
                worst_roundtrip, X.size());
    // The same formula in double precision: agreement to rounding.
    EXPECT_LT(worst_fwd, 1e-9) << "k1 " << c.dist[0];
    // OpenCV's iterative inverse, then our forward model, lands on the pixel:
    // 1e-6 px is far below the 0.02 px decode noise.
    EXPECT_LT(worst_roundtrip, 1e-6) << "k1 " << c.dist[0];
  }
}

TEST(OpenCvReference, PixelRaysMatchUndistortPointsOverTheWholeImage) {
  for (const CameraModel& c : cameras()) {
    const std::vector<cv::Point2d> px = pixel_lattice(c);
    std::vector<cv::Point2d> xn;
    cv::undistortPoints(px, xn, cv_K(c), cv_dist(c), cv::noArray(), cv::noArray(),
                        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 200, 1e-15));
    double worst = 0;
    for (std::size_t k = 0; k < px.size(); ++k) {
      const Eigen::Vector3d r = pixel_ray_camera(c, {px[k].x, px[k].y});
      ASSERT_GT(r.z(), 0.0);
      // Angle between the two rays; 1e-9 rad is 3e-6 px at f = 2730 px.
      const Eigen::Vector3d o = Eigen::Vector3d(xn[k].x, xn[k].y, 1.0).normalized();
      const Eigen::Vector3d a = r.normalized();
      worst = std::max(worst, std::atan2(a.cross(o).norm(), a.dot(o)));  // exact near 0, unlike acos
    }
    std::printf("k1 %.2f: ray angle to undistortPoints' %.2e rad over %zu pixels\n", c.dist[0], worst, px.size());
    EXPECT_LT(worst, 1e-9) << "k1 " << c.dist[0];
  }
}

}  // namespace
}  // namespace pmd
