// Step 2 of section 3: the screen pose and the mirror planes in closed form
// from a flat mirror in three or more poses, with no initial guess.
//
// Per pose, the camera sees the virtual screen (the panel's mirror image,
// eq. 4). PnP of the panel's pixels against the camera pixels that see them
// gives its pose (R_vc, t_vc), a reflection (det -1). From the set of
// virtual screens the orthogonality constraint of Takahashi, Nobuhara and
// Matsuyama (CVPR 2012) gives the mirror normals: the mirror images of one
// panel point in poses i and j differ by a vector in span(n_i, n_j), so
// m_ij = n_i x n_j is orthogonal to every such difference, and n_i is
// orthogonal to every m_ij. A linear least-squares system then gives the
// real screen pose and the mirror distances. docs/calibration.md derives it.
#pragma once

#include <span>
#include <string>
#include <vector>

#include "metrology/calibration/mirror.hpp"
#include "metrology/calibration/observations.hpp"
#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd {

struct VirtualScreenEstimate {
  VirtualScreen pose;      // X_c = R_vc X_s + t_vc, det R_vc = -1
  double rms_px = 0;       // PnP reprojection RMS, camera px
  std::size_t points = 0;  // correspondences used
};

// PnP (planar IPPE, then Levenberg-Marquardt) of one pose's correspondences,
// with the camera's intrinsics and distortion. `screen` gives size and
// pitch; its pose and sag are not used. At most max_points evenly spread
// correspondences are used. Errors name the pose.
Expected<VirtualScreenEstimate> estimate_virtual_screen(const CameraModel& camera, const ScreenModel& screen,
                                                        const PoseObservations& pose, std::size_t max_points = 5000);

struct ClosedFormOptions {
  // Two poses whose mirror normals are closer than this are "nearly
  // parallel": the pair says nothing about the normals (section 3, Fig. 3).
  double min_normal_angle_deg = 1.0;
  // A pose whose partners' constraints all point the same way (the mirror
  // was tilted about a single axis only) leaves its normal undetermined.
  // Threshold on the ratio of the two largest singular values.
  double min_constraint_ratio = 0.05;
};

struct ClosedFormResult {
  Eigen::Matrix3d R_sc = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t_sc = Eigen::Vector3d::Zero();
  std::vector<MirrorPlane> mirrors;  // one per pose, in input order
  double min_pair_angle_deg = 0;     // smallest angle between two poses' normals
  double max_pair_angle_deg = 0;
  // How well the closed-form screen and mirrors reproduce each pose's
  // virtual screen: largest rotation (deg) and translation (mm) difference.
  double consistency_deg = 0, consistency_mm = 0;
  std::vector<std::string> warnings;
};

// Needs >= 3 poses with distinct normals tilted about two axes. Errors
// (kDegenerate) name the poses: fewer than 3 ("under-determined"), nearly
// parallel normals, normals tilted about a single axis.
Expected<ClosedFormResult> closed_form_screen_pose(std::span<const VirtualScreen> virtual_screens,
                                                   std::span<const std::string> names, const ScreenModel& screen,
                                                   const ClosedFormOptions& options = {});

}  // namespace pmd
