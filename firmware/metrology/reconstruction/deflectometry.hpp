// The measurement equation of deflectometry (paper eq. 1): the surface
// normal at T bisects the directions to the camera centre C and to the
// screen point S it reflects, so the slopes are
//   dz/dx = -a_x / a_z, dz/dy = -a_y / a_z,  a = (C-T)/|C-T| + (S-T)/|S-T|.
#pragma once

#include <Eigen/Core>

namespace pmd {

inline Eigen::Vector2d slopes_from_points(const Eigen::Vector3d& T, const Eigen::Vector3d& C, const Eigen::Vector3d& S) {
  const Eigen::Vector3d a = (C - T).normalized() + (S - T).normalized();
  return {-a.x() / a.z(), -a.y() / a.z()};
}

}  // namespace pmd
