// The display panel: pixel (u, v) is the point (u*pitch_u, v*pitch_v, sag)
// of the screen frame S, posed as X_c = R_sc X_s + t_sc. The optional sag is
// an out-of-plane deformation along +z of S (paper section 3, Fig. 5),
// sampled on a grid of screen pixels and interpolated bilinearly.
#pragma once

#include <optional>
#include <vector>

#include <Eigen/Core>

#include "base/status.hpp"

namespace pmd {

struct SagGrid {
  int nx = 0, ny = 0;
  double u0 = 0, v0 = 0, du = 1, dv = 1;  // node (i, j) is screen pixel (u0 + i*du, v0 + j*dv)
  std::vector<double> z_mm;               // row-major, ny rows of nx

  // Bilinear value and gradient (dz/du, dz/dv, per screen pixel); clamped
  // to the outermost nodes outside the grid.
  double at(double u, double v) const;
  Eigen::Vector2d gradient(double u, double v) const;
};

Status validate(const SagGrid& sag, const char* prefix = "screen.sag");

struct ScreenModel {
  int width_px = 0, height_px = 0;
  double pitch_u_mm = 0, pitch_v_mm = 0;
  Eigen::Matrix3d R_sc = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t_sc = Eigen::Vector3d::Zero();
  std::optional<SagGrid> sag;

  // Extent of the panel along each axis, in screen pixels.
  double extent_px(char axis) const { return axis == 'u' ? width_px : height_px; }
};

Status validate(const ScreenModel& screen, const char* prefix = "screen");

// Screen pixel -> camera-frame point, sag included.
Eigen::Vector3d screen_point_camera(const ScreenModel& screen, double u, double v);

// Where the ray origin + t*dir (camera frame, t > 0) meets the screen, as
// screen pixel coordinates (u, v). Solved by Newton iteration when there is
// sag. Empty if the ray is parallel to or points away from the panel.
// Hits outside the panel are returned too; callers check the extent.
std::optional<Eigen::Vector2d> intersect_screen(const ScreenModel& screen, const Eigen::Vector3d& origin_c,
                                                const Eigen::Vector3d& dir_c);

}  // namespace pmd
