#include "metrology/geometry/camera.hpp"

#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Dense>

#include "metrology/core/limits.hpp"

namespace pmd {

Status validate(const CameraModel& cam, const char* prefix) {
  const std::string p(prefix);
  if (cam.width <= 0) return invalid(p + ".width", "must be a positive pixel count");
  if (cam.height <= 0) return invalid(p + ".height", "must be a positive pixel count");
  // Frames of this size are allocated from it: bound it first.
  if (cam.width > limits::kMaxImageSidePx || cam.height > limits::kMaxImageSidePx ||
      std::int64_t{cam.width} * cam.height > limits::kMaxImagePixels)
    return invalid(p + (cam.width > limits::kMaxImageSidePx ? ".width" : ".height"),
                   limits::image_size_problem(cam.width, cam.height));
  if (!cam.K.allFinite() || cam.K(0, 0) <= 0 || cam.K(1, 1) <= 0 || cam.K(2, 2) != 1.0 ||
      cam.K(1, 0) != 0 || cam.K(2, 0) != 0 || cam.K(2, 1) != 0)
    return invalid(p + ".K", "must be [fx,s,cx, 0,fy,cy, 0,0,1] with fx, fy > 0");
  for (double d : cam.dist)
    if (!std::isfinite(d)) return invalid(p + ".dist", "must be 5 finite numbers");
  const Eigen::Matrix3d RtR = cam.R_wc.transpose() * cam.R_wc;
  if (!cam.R_wc.allFinite() || (RtR - Eigen::Matrix3d::Identity()).norm() > 1e-6 ||
      cam.R_wc.determinant() < 0)
    return invalid(p + ".R_wc", "must be a rotation matrix (orthonormal, det +1)");
  if (!cam.t_wc.allFinite()) return invalid(p + ".t_wc_mm", "must be 3 finite numbers");
  return Status::Ok();
}

Eigen::Vector2d distort(const std::array<double, 5>& d, const Eigen::Vector2d& xn) {
  const double x = xn.x(), y = xn.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
  return {x * radial + 2.0 * d[2] * x * y + d[3] * (r2 + 2.0 * x * x),
          y * radial + d[2] * (r2 + 2.0 * y * y) + 2.0 * d[3] * x * y};
}

namespace {
// Jacobian of distort() at xn, analytic.
Eigen::Matrix2d distort_jacobian(const std::array<double, 5>& d, const Eigen::Vector2d& xn) {
  const double x = xn.x(), y = xn.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
  const double dradial_dr2 = d[0] + r2 * (2.0 * d[1] + 3.0 * r2 * d[4]);
  Eigen::Matrix2d J;
  J(0, 0) = radial + x * dradial_dr2 * 2.0 * x + 2.0 * d[2] * y + d[3] * 6.0 * x;
  J(0, 1) = x * dradial_dr2 * 2.0 * y + 2.0 * d[2] * x + d[3] * 2.0 * y;
  J(1, 0) = y * dradial_dr2 * 2.0 * x + d[2] * 2.0 * x + 2.0 * d[3] * y;
  J(1, 1) = radial + y * dradial_dr2 * 2.0 * y + d[2] * 6.0 * y + 2.0 * d[3] * x;
  return J;
}
}  // namespace

Eigen::Vector2d undistort(const std::array<double, 5>& d, const Eigen::Vector2d& xd) {
  Eigen::Vector2d xn = xd;
  for (int it = 0; it < 20; ++it) {
    const Eigen::Vector2d r = distort(d, xn) - xd;
    if (r.squaredNorm() < 1e-28) break;
    xn -= distort_jacobian(d, xn).partialPivLu().solve(r);
  }
  return xn;
}

Eigen::Vector2d project_camera(const CameraModel& cam, const Eigen::Vector3d& X_c) {
  if (!(X_c.z() > 0)) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    return {nan, nan};
  }
  const Eigen::Vector2d xd = distort(cam.dist, X_c.head<2>() / X_c.z());
  return {cam.K(0, 0) * xd.x() + cam.K(0, 1) * xd.y() + cam.K(0, 2), cam.K(1, 1) * xd.y() + cam.K(1, 2)};
}

Eigen::Vector3d pixel_ray_camera(const CameraModel& cam, const Eigen::Vector2d& px) {
  const double yd = (px.y() - cam.K(1, 2)) / cam.K(1, 1);
  const double xd = (px.x() - cam.K(0, 2) - cam.K(0, 1) * yd) / cam.K(0, 0);
  const Eigen::Vector2d xn = undistort(cam.dist, {xd, yd});
  return Eigen::Vector3d(xn.x(), xn.y(), 1.0).normalized();
}

}  // namespace pmd
