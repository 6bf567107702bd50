// The optical-centre-constraint (OC) iteration (paper section 4.1, eq. 7),
// kept for the comparison of Table 1; RC is what the instrument uses.
//
// The sample points ride on the camera's pixel rays: each round computes
// the slopes at the current points (eq. 1), integrates them over the pixel
// lattice (Southwell trapezoid along each lattice edge, whose x and y
// extents vary because the lattice is a perspective image), and slides each
// point along its ray to the new height (eq. 7). The points therefore form
// an irregular quadrilateral grid that changes every round.
#pragma once

#include <vector>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"
#include "metrology/reconstruction/rc.hpp"

namespace pmd {

struct OcOptions {
  double aperture_mm = 150.0;  // pixels whose first point lies outside this disc are not used
  // Optional rectangle (world x, y) the points must stay in, e.g. the
  // 70 x 50 mm region of section 4.2; empty = the aperture disc only.
  double x_min_mm = -1e300, x_max_mm = 1e300, y_min_mm = -1e300, y_max_mm = 1e300;
  int rounds = 4;
  double seed_x_mm = 0.0, seed_y_mm = 0.0, seed_z_mm = 0.0;
};

struct OcResult {
  // One entry per used pixel: its final world point (the height is the
  // reconstruction) and the pixel it belongs to.
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector2i> pixels;
  std::vector<RcRound> rounds;
};

Expected<OcResult> reconstruct_oc(const ScreenCoordinates& uv, const CameraModel& camera, const ScreenModel& screen,
                                  const OcOptions& options);

}  // namespace pmd
