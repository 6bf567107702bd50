// Rotation helpers used by scene descriptions and tests.
#pragma once

#include <Eigen/Geometry>

namespace pmd {

// Rotation that turns a frame so that its +z axis points along `forward`
// and its +x axis is as close as possible to `right_hint` (a look-at).
// Returned as R_wc for a camera (rows are the camera axes in the world).
inline Eigen::Matrix3d look_at_R(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                                 const Eigen::Vector3d& right_hint) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = (right_hint - right_hint.dot(z) * z).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R.row(0) = x.transpose();
  R.row(1) = y.transpose();
  R.row(2) = z.transpose();
  return R;
}

inline double deg2rad(double d) { return d * 3.14159265358979323846 / 180.0; }

}  // namespace pmd
