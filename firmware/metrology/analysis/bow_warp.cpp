#include "metrology/analysis/bow_warp.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>

#include <Eigen/Dense>

#include "metrology/analysis/maps.hpp"

namespace pmd {

namespace {

std::string point_text(double x, double y) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "(%.3f, %.3f) mm", x, y);
  return buf;
}

}  // namespace

Status validate(const BowWarpOptions& o) {
  if (!(o.wafer_diameter_mm > 0.0) || !std::isfinite(o.wafer_diameter_mm))
    return invalid("wafer_diameter", "must be finite and > 0 mm");
  if (!(o.edge_exclusion_mm >= 0.0) || !(o.edge_exclusion_mm < 0.5 * o.wafer_diameter_mm))
    return invalid("edge_exclusion", "must be >= 0 and smaller than the wafer radius");
  if (!std::isfinite(o.reference_angle_deg)) return invalid("reference_angle", "must be finite");
  return Status::Ok();
}

Expected<BowWarp> bow_warp(const Map& height, const BowWarpOptions& o) {
  if (Status s = validate(o); !s) return s.error();
  if (height.grid.nx <= 0 || height.grid.ny <= 0) return invalid("height", "map is empty");
  if (height.v.size() != height.grid.size()) return invalid("height", "value count does not match its grid");

  BowWarp bw;
  bw.warp_reference = o.warp_reference;
  bw.analysed_radius_mm = 0.5 * o.wafer_diameter_mm - o.edge_exclusion_mm;
  const double ra = bw.analysed_radius_mm;

  // Three-point reference plane.
  Eigen::Matrix3d A;
  Eigen::Vector3d b;
  for (int k = 0; k < 3; ++k) {
    const double t = (o.reference_angle_deg + 120.0 * k) * std::numbers::pi / 180.0;
    const double x = ra * std::cos(t), y = ra * std::sin(t);
    const double z = sample_bilinear(height, x, y);
    if (!std::isfinite(z))
      return Error{ErrorCode::kDegenerate, "height",
                   "no valid data at three-point reference point " + point_text(x, y) +
                       " (radius = diameter/2 - edge exclusion)"};
    bw.reference_points[static_cast<std::size_t>(k)] = {x, y, z};
    A.row(k) << 1.0, x, y;
    b(k) = z;
  }
  const Eigen::Vector3d p = A.fullPivLu().solve(b);
  bw.three_point_plane = Plane{p(0), p(1), p(2)};

  bw.center_height_mm = sample_bilinear(height, 0.0, 0.0);
  if (!std::isfinite(bw.center_height_mm))
    return Error{ErrorCode::kDegenerate, "height", "no valid data at the wafer centre (0, 0)"};
  bw.bow_mm = bw.center_height_mm - bw.three_point_plane.at(0.0, 0.0);

  // Warp over the analysed area.
  const Map area = apply_edge_exclusion(height, o.wafer_diameter_mm, o.edge_exclusion_mm);
  if (o.warp_reference == WarpReference::kBestFitPlane) {
    Expected<Plane> fit = fit_plane(area);
    if (!fit) {
      Error e = fit.error();
      e.reason += " (within the analysed radius " + std::to_string(ra) + " mm)";
      return e;
    }
    bw.warp_plane = *fit;
  } else {
    bw.warp_plane = bw.three_point_plane;
  }
  double lo = 0, hi = 0;
  for (int j = 0; j < area.grid.ny; ++j)
    for (int i = 0; i < area.grid.nx; ++i) {
      if (!area.valid(i, j)) continue;
      const double d = area(i, j) - bw.warp_plane.at(area.grid.x(i), area.grid.y(j));
      if (bw.samples == 0) lo = hi = d;
      lo = std::min(lo, d);
      hi = std::max(hi, d);
      ++bw.samples;
    }
  if (bw.samples < 3)
    return Error{ErrorCode::kDegenerate, "height", "fewer than 3 valid samples in the analysed area"};
  bw.min_deviation_mm = lo;
  bw.max_deviation_mm = hi;
  bw.warp_mm = hi - lo;
  return bw;
}

}  // namespace pmd
