// Bow and warp of a height map (mm), SEMI style.
//
// Analysed area: the disc of radius r_a = diameter/2 - edge_exclusion about
// the world origin (the wafer centre).
//
// Bow (SEMI MF534 style): height at the wafer centre minus the height of the
// reference plane through three points at 120 deg on the circle of radius
// r_a (first point at reference_angle_deg from +x toward +y; the default 90
// deg keeps all three off the notch at -y). Signed: POSITIVE WHEN THE CENTRE
// IS ABOVE THE PLANE (+z, toward the camera), i.e. a convex-up wafer. Note
// that this is opposite to the curvature sign: a concave-up wafer
// (curvature > 0, e.g. under a tensile film) has negative bow; a paraboloid
// z = r^2 / (2R) has bow = -r_a^2 / (2R).
//
// Warp (SEMI MF1390 style): max - min of the deviation of the valid samples
// in the analysed area from the least-squares best-fit plane through them
// (or, as an option, from the three-point plane, as in the older MF657).
// Always >= 0. Heights are read as given (the median surface for a
// front-side measurement of a wafer of uniform thickness, up to a constant).
//
// The centre and the three points are read by bilinear interpolation of the
// valid samples (maps.hpp sample_bilinear).
#pragma once

#include <array>
#include <cstddef>

#include "metrology/analysis/sphere.hpp"
#include "metrology/core/grid.hpp"
#include "metrology/core/status.hpp"

namespace pmd {

enum class WarpReference { kBestFitPlane, kThreePoint };

struct BowWarpOptions {
  double wafer_diameter_mm = 200.0;   // > 0
  double edge_exclusion_mm = 3.0;     // >= 0, < diameter / 2
  WarpReference warp_reference = WarpReference::kBestFitPlane;
  double reference_angle_deg = 90.0;  // first three-point location, from +x toward +y
};

Status validate(const BowWarpOptions& options);

struct ReferencePoint {
  double x_mm, y_mm, z_mm;
};

struct BowWarp {
  double bow_mm = kNaN;               // centre minus three-point plane; + = convex up
  double warp_mm = kNaN;              // max - min deviation from the warp reference plane
  double center_height_mm = kNaN;     // height read at (0, 0)
  double max_deviation_mm = kNaN;     // of the samples from the warp reference plane
  double min_deviation_mm = kNaN;
  double analysed_radius_mm = kNaN;   // diameter/2 - edge exclusion
  std::array<ReferencePoint, 3> reference_points{};
  Plane three_point_plane;
  Plane warp_plane;                   // best-fit or three-point, per the options
  WarpReference warp_reference = WarpReference::kBestFitPlane;
  std::size_t samples = 0;            // valid samples in the analysed area
};

// Errors: options (fields "wafer_diameter", "edge_exclusion",
// "reference_angle"), "height" empty; kDegenerate "height" when the centre
// or a reference point has no valid data, or fewer than 3 valid samples lie
// in the analysed area.
Expected<BowWarp> bow_warp(const Map& height, const BowWarpOptions& options = {});

}  // namespace pmd
