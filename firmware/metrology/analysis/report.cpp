#include "metrology/analysis/report.hpp"

#include "metrology/analysis/maps.hpp"

namespace pmd {

ShapeReport shape_report(const BowWarp& bw, const SphereFit& sphere) {
  ShapeReport r;
  r.bow_um = bw.bow_mm * 1e3;
  r.warp_um = bw.warp_mm * 1e3;
  r.radius_m = sphere.radius_mm * 1e-3;
  r.curvature_per_m = sphere.curvature_per_mm * 1e3;
  r.sphere_residual_rms_um = sphere.residual_rms_mm * 1e3;
  r.sphere_residual_pv_um = sphere.residual_pv_mm * 1e3;
  return r;
}

CurvatureSummary summarize_curvature(const CurvatureMaps& c, double center_radius_mm) {
  constexpr double kPerM = 1e3;  // 1/mm -> 1/m
  CurvatureSummary s;
  s.kx_center_per_m = mean_within(c.kx, 0.0, 0.0, center_radius_mm) * kPerM;
  s.ky_center_per_m = mean_within(c.ky, 0.0, 0.0, center_radius_mm) * kPerM;
  s.mean_center_per_m = mean_within(c.mean, 0.0, 0.0, center_radius_mm) * kPerM;
  s.kx_mean_per_m = map_stats(c.kx).mean * kPerM;
  s.ky_mean_per_m = map_stats(c.ky).mean * kPerM;
  const MapStats h = map_stats(c.mean);
  s.mean_mean_per_m = h.mean * kPerM;
  s.mean_std_per_m = h.stddev * kPerM;
  return s;
}

}  // namespace pmd
