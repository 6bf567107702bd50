#include "metrology/calibration/mirror.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace pmd {

Status validate(const MirrorPlane& m, const char* prefix) {
  const std::string p(prefix);
  if (!m.normal_c.allFinite() || std::abs(m.normal_c.norm() - 1.0) > 1e-9)
    return invalid(p + ".normal_c", "must be a finite unit vector");
  if (!std::isfinite(m.distance_mm) || !(m.distance_mm > 0))
    return invalid(p + ".distance_mm", "must be > 0 (the camera is in front of the mirror)");
  return Status::Ok();
}

Eigen::Matrix3d householder(const Eigen::Vector3d& n) {
  return Eigen::Matrix3d::Identity() - 2.0 * n * n.transpose();
}

Eigen::Vector3d reflect_point(const MirrorPlane& m, const Eigen::Vector3d& X_c) {
  return X_c - 2.0 * m.signed_distance(X_c) * m.normal_c;
}

VirtualScreen virtual_screen(const ScreenModel& screen, const MirrorPlane& m) {
  const Eigen::Matrix3d H = householder(m.normal_c);
  return {H * screen.R_sc, H * screen.t_sc - 2.0 * m.distance_mm * m.normal_c};
}

double normal_angle_rad(const MirrorPlane& a, const MirrorPlane& b) {
  return std::acos(std::clamp(a.normal_c.dot(b.normal_c), -1.0, 1.0));
}

std::optional<Eigen::Vector2d> trace_mirror_ray(const ScreenModel& screen, const MirrorPlane& m,
                                                const Eigen::Vector3d& ray_c) {
  const double nr = m.normal_c.dot(ray_c);
  if (!(nr < 0)) return std::nullopt;  // the ray runs away from the mirror's front
  const double s = -m.distance_mm / nr;
  const Eigen::Vector3d P = s * ray_c;
  const Eigen::Vector3d r = ray_c - 2.0 * nr * m.normal_c;
  return intersect_screen(screen, P, r);
}

}  // namespace pmd
