// Pinhole camera with OpenCV's (k1, k2, p1, p2, k3) distortion and a pose in
// the world (stage) frame: X_c = R_wc X_w + t_wc. Pixel (0,0) is the centre
// of the first pixel.
#pragma once

#include <array>

#include <Eigen/Core>

#include "base/status.hpp"

namespace pmd {

struct CameraModel {
  int width = 0, height = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  std::array<double, 5> dist{};  // k1, k2, p1, p2, k3
  Eigen::Matrix3d R_wc = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t_wc = Eigen::Vector3d::Zero();

  // Optical centre in the world frame.
  Eigen::Vector3d center_w() const { return -R_wc.transpose() * t_wc; }
};

// Checks sizes, K and R_wc; names the field that is wrong.
Status validate(const CameraModel& cam, const char* prefix = "camera");

// Normalized image coordinates (x/z, y/z) -> distorted normalized coordinates.
Eigen::Vector2d distort(const std::array<double, 5>& dist, const Eigen::Vector2d& xn);
// Inverse of distort() by Newton iteration (converges to 1e-12 for any
// physical lens distortion).
Eigen::Vector2d undistort(const std::array<double, 5>& dist, const Eigen::Vector2d& xd);

// Camera-frame point -> pixel (distorted). Points behind the camera give NaN.
Eigen::Vector2d project_camera(const CameraModel& cam, const Eigen::Vector3d& X_c);
inline Eigen::Vector2d project_world(const CameraModel& cam, const Eigen::Vector3d& X_w) {
  return project_camera(cam, cam.R_wc * X_w + cam.t_wc);
}

// Pixel -> unit ray direction in the camera frame (paper eq. 3, with the
// distortion removed).
Eigen::Vector3d pixel_ray_camera(const CameraModel& cam, const Eigen::Vector2d& px);
inline Eigen::Vector3d pixel_ray_world(const CameraModel& cam, const Eigen::Vector2d& px) {
  return cam.R_wc.transpose() * pixel_ray_camera(cam, px);
}

}  // namespace pmd
