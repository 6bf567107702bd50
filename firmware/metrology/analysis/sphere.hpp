// Best-fit sphere and best-fit plane of a height map (mm).
#pragma once

#include <cstddef>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

struct SphereFit {
  // Signed by the curvature convention: > 0 when the surface is concave up
  // (the centre of the sphere lies above it, +z). Infinite for a plane.
  double radius_mm = kNaN;
  double curvature_per_mm = kNaN;  // 1 / radius_mm; 0 for a plane, never infinite
  double center_x_mm = kNaN, center_y_mm = kNaN, center_z_mm = kNaN;  // +-inf for a plane
  // Distance of each valid sample to the sphere surface (signed along the
  // outward normal of the surface, +z side positive): RMS and peak-to-valley.
  double residual_rms_mm = kNaN;
  double residual_pv_mm = kNaN;
  std::size_t samples = 0;
};

// Least-squares sphere through all valid samples. The fit is linear in
// (q0, q1, q2, q3) of  z = q0 + q1 x + q2 y + q3 (x^2 + y^2 + z^2), which is
// an exact sphere (centre (-q1, -q2, 1) / (2 q3), any radius) that stays
// well conditioned as the radius goes to infinity; it is exact on exact
// data and equals the vertical-residual fit to first order in the slopes.
// Errors: "height" empty (kInvalidArgument) or fewer than 4 valid samples /
// samples on one line (kDegenerate). With `residual`, it receives those
// signed distances per node (NaN where `height` is invalid): the map a
// reference-sphere verification shows.
Expected<SphereFit> fit_sphere(const Map& height, Map* residual = nullptr);

// z = z0_mm + slope_x * x + slope_y * y.
struct Plane {
  double z0_mm = 0.0, slope_x = 0.0, slope_y = 0.0;
  double at(double x_mm, double y_mm) const { return z0_mm + slope_x * x_mm + slope_y * y_mm; }
};

// Least-squares plane (vertical residuals) through the valid samples.
// Errors as fit_sphere (needs 3 samples not on one line).
Expected<Plane> fit_plane(const Map& height);

}  // namespace pmd
