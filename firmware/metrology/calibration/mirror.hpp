// A flat mirror in the camera frame and the virtual screen it shows
// (paper section 3, eq. 4). The plane is {X_c : n . X_c + d = 0} with the
// unit normal n pointing toward the camera and d > 0 the distance of the
// camera centre from the plane (dataset-format.md "calibration.json").
#pragma once

#include <optional>

#include <Eigen/Core>

#include "base/status.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd {

struct MirrorPlane {
  Eigen::Vector3d normal_c{0, 0, -1};  // unit, toward the camera
  double distance_mm = 0;              // > 0

  // Signed distance of a camera-frame point from the plane (> 0 on the
  // camera's side).
  double signed_distance(const Eigen::Vector3d& X_c) const { return normal_c.dot(X_c) + distance_mm; }
};

// Checks |n| = 1 and d > 0; names `prefix`.normal_c / .distance_mm.
Status validate(const MirrorPlane& m, const char* prefix = "mirror");

// Householder matrix I - 2 n n^T (a reflection, det -1).
Eigen::Matrix3d householder(const Eigen::Vector3d& n);

// Mirror image of a camera-frame point: X - 2 (n . X + d) n.
Eigen::Vector3d reflect_point(const MirrorPlane& m, const Eigen::Vector3d& X_c);

// The virtual screen (paper eq. 4): X_c = R_vc X_s + t_vc with
// R_vc = H R_sc (det -1) and t_vc = H t_sc - 2 d n.
struct VirtualScreen {
  Eigen::Matrix3d R_vc = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t_vc = Eigen::Vector3d::Zero();
};
VirtualScreen virtual_screen(const ScreenModel& screen, const MirrorPlane& m);

// Angle between two mirror normals, radians.
double normal_angle_rad(const MirrorPlane& a, const MirrorPlane& b);

// Where the camera pixel ray with unit direction `ray_c` (from the camera
// centre) lands on the real screen after reflecting off the mirror, in
// screen pixels (sag included). Empty if the ray misses the mirror's front
// or the reflected ray never meets the screen.
std::optional<Eigen::Vector2d> trace_mirror_ray(const ScreenModel& screen, const MirrorPlane& m,
                                                const Eigen::Vector3d& ray_c);

}  // namespace pmd
