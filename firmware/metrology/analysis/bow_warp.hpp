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
// The centre and the three points are read by bilinear interpolation where
// all four corners of the grid cell have data (a point whose cell is
// incomplete counts as without data, below).
//
// Missing data degrades the reference, never the measurement (a patterned
// wafer whose centre die or a reference die scatters):
// - a three-point reference point without data moves along the reference
//   circle to the nearest point with data, at most reference_search_mm of
//   arc away; if one of the three finds none, the bow reference is the
//   best-fit plane of the analysed area instead;
// - a centre without data is the constant term of a local quadratic fit to
//   the valid samples around it (the smallest disc, up to
//   center_fit_radius_mm, that has samples on every side of the centre);
// - bow is NaN only when neither works, warp only when fewer than three
//   samples lie in the analysed area (the only error for missing data).
// Every substitution is said in BowWarp::substitutions, one line each.
#pragma once

#include <array>
#include <string>
#include <vector>
#include <cstddef>

#include "metrology/analysis/sphere.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

enum class WarpReference { kBestFitPlane, kThreePoint };

struct BowWarpOptions {
  double wafer_diameter_mm = 200.0;   // > 0
  double edge_exclusion_mm = 3.0;     // >= 0, < diameter / 2
  WarpReference warp_reference = WarpReference::kBestFitPlane;
  double reference_angle_deg = 90.0;  // first three-point location, from +x toward +y
  // How far along the reference circle (arc, mm) a reference point without
  // data may move: about half a 20 mm die, so that a point that falls on one
  // scattering die finds the next reflective one.
  double reference_search_mm = 12.0;
  // Largest disc of the local fit for a centre without data: a centre die
  // of up to ~30 mm across still has data on its sides.
  double center_fit_radius_mm = 25.0;
};

Status validate(const BowWarpOptions& options);

struct ReferencePoint {
  double x_mm, y_mm, z_mm;
};

enum class BowReference {
  kThreePoint,       // the three points where the options put them
  kThreePointMoved,  // at least one moved along the circle to data
  kBestFitPlane,     // a point found no data: the best-fit plane instead
  kNone,             // no reference (bow NaN)
};
const char* to_string(BowReference reference);  // "three_point", "three_point_moved", "best_fit_plane", "none"

enum class CenterSource {
  kMeasured,  // bilinear at (0, 0)
  kLocalFit,  // quadratic fit around a centre without data
  kNone,      // no data near the centre either (bow NaN)
};
const char* to_string(CenterSource source);  // "measured", "local_fit", "none"

struct BowWarp {
  double bow_mm = kNaN;               // centre minus three-point plane; + = convex up
  double warp_mm = kNaN;              // max - min deviation from the warp reference plane
  double center_height_mm = kNaN;     // height read at (0, 0)
  double max_deviation_mm = kNaN;     // of the samples from the warp reference plane
  double min_deviation_mm = kNaN;
  double analysed_radius_mm = kNaN;   // diameter/2 - edge exclusion
  std::array<ReferencePoint, 3> reference_points{};  // as used (moved ones where they moved to)
  std::array<ReferencePoint, 3> requested_points{};  // where the options put them (z NaN if no data)
  BowReference bow_reference = BowReference::kThreePoint;
  CenterSource center_source = CenterSource::kMeasured;
  double center_fit_radius_mm = kNaN;  // of the local fit (kLocalFit)
  std::size_t center_fit_samples = 0;
  std::vector<std::string> substitutions;  // one line per substitution, for warnings
  Plane three_point_plane;
  Plane warp_plane;                   // best-fit or three-point, per the options
  WarpReference warp_reference = WarpReference::kBestFitPlane;
  std::size_t samples = 0;            // valid samples in the analysed area
};

// Errors: options (fields "wafer_diameter", "edge_exclusion",
// "reference_angle", "reference_search", "center_fit_radius"), "height"
// empty; kDegenerate "height" when fewer than 3 valid samples lie in the
// analysed area (no warp reference is possible).
Expected<BowWarp> bow_warp(const Map& height, const BowWarpOptions& options = {});

}  // namespace pmd
