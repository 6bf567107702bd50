// Rotations as the calibration's solvers parameterize them: angle-axis
// vectors (Ceres' convention, radians) and degrees in the reports. One
// definition for bundle.cpp, joint.cpp, stage.cpp and closed_form.cpp.
#pragma once

#include <numbers>

#include <Eigen/Core>
#include <ceres/rotation.h>

namespace pmd::calibration_detail {

inline constexpr double kRad2Deg = 180.0 / std::numbers::pi;

// The rotation matrix of the angle-axis vector w[0..2] (exp of so(3)).
inline Eigen::Matrix3d exp_so3(const double* w) {
  double Rm[9];
  ceres::AngleAxisToRotationMatrix(w, ceres::ColumnMajorAdapter3x3(Rm));
  Eigen::Matrix3d R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = Rm[c * 3 + r];
  return R;
}

}  // namespace pmd::calibration_detail
