// Reporting units for people and result files (DESIGN.md: mm and 1/mm
// inside, um, m, 1/m and MPa in reports). Every field names its unit.
#pragma once

#include "metrology/analysis/bow_warp.hpp"
#include "metrology/analysis/curvature.hpp"
#include "metrology/analysis/sphere.hpp"

namespace pmd {

struct ShapeReport {
  double bow_um = kNaN;                  // + = centre above the three-point plane (convex up)
  double warp_um = kNaN;
  double radius_m = kNaN;                // best-fit sphere, + = concave up; inf for a plane
  double curvature_per_m = kNaN;         // 1 / radius_m
  double sphere_residual_rms_um = kNaN;
  double sphere_residual_pv_um = kNaN;
};

ShapeReport shape_report(const BowWarp& bw, const SphereFit& sphere);

struct CurvatureSummary {
  // Centre values: mean of the valid nodes within center_radius_mm of (0, 0).
  double kx_center_per_m = kNaN;
  double ky_center_per_m = kNaN;
  double mean_center_per_m = kNaN;
  // Averages over all valid nodes.
  double kx_mean_per_m = kNaN;
  double ky_mean_per_m = kNaN;
  double mean_mean_per_m = kNaN;
  double mean_std_per_m = kNaN;
};

CurvatureSummary summarize_curvature(const CurvatureMaps& c, double center_radius_mm = 5.0);

}  // namespace pmd
