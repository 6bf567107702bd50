#include "metrology/analysis/bow_warp.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <optional>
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

// Bilinear interpolation where all four corners of the cell have data, NaN
// otherwise: a renormalised read with missing corners (maps.hpp
// sample_bilinear) is first-order in the spacing, ~10 um on a bowed wafer
// at 0.5 mm, too coarse for a bow reference.
double sample_complete(const Map& m, double x, double y) {
  const Grid& g = m.grid;
  const double fx = (x - g.x0_mm) / g.dx_mm, fy = (y - g.y0_mm) / g.dy_mm;
  if (!(fx >= 0 && fy >= 0 && fx <= g.nx - 1 && fy <= g.ny - 1)) return kNaN;
  const int i0 = std::min(static_cast<int>(std::floor(fx)), g.nx - 2);
  const int j0 = std::min(static_cast<int>(std::floor(fy)), g.ny - 2);
  const double tx = fx - i0, ty = fy - j0;
  const double z00 = m(i0, j0), z10 = m(i0 + 1, j0), z01 = m(i0, j0 + 1), z11 = m(i0 + 1, j0 + 1);
  return (1 - ty) * ((1 - tx) * z00 + tx * z10) + ty * ((1 - tx) * z01 + tx * z11);  // NaN if a corner is
}

// A reference point without data moves along the circle of radius ra to
// the nearest angle with data, both ways in steps of a quarter grid
// spacing of arc, at most search_mm of arc; nullopt if none.
std::optional<ReferencePoint> nearest_on_circle(const Map& height, double ra, double t0, double search_mm) {
  const double step_mm = 0.25 * std::min(height.grid.dx_mm, height.grid.dy_mm);
  const int steps = static_cast<int>(std::floor(search_mm / step_mm + 1e-9));
  for (int k = 1; k <= steps; ++k)
    for (int sign : {+1, -1}) {
      const double t = t0 + sign * k * step_mm / ra;
      const double x = ra * std::cos(t), y = ra * std::sin(t);
      const double z = sample_complete(height, x, y);
      if (std::isfinite(z)) return ReferencePoint{x, y, z};
    }
  return std::nullopt;
}

struct CenterFit {
  double z = kNaN;
  double radius_mm = kNaN;
  std::size_t samples = 0;
};

// Height at (0, 0) from z = a + b x + c y + d x^2 + e xy + f y^2 fitted to
// the valid samples within the smallest radius (growing from two grid
// spacings by 1.25x up to max_radius_mm) that holds at least 12 samples in
// every quadrant about the centre, so the fit interpolates, never
// extrapolates, across the hole.
CenterFit center_from_local_fit(const Map& h, double max_radius_mm) {
  const Grid& g = h.grid;
  CenterFit out;
  double rad = std::min(2.0 * std::max(g.dx_mm, g.dy_mm), max_radius_mm);
  while (true) {
    const int i_lo = std::max(0, static_cast<int>(std::floor((-rad - g.x0_mm) / g.dx_mm)));
    const int i_hi = std::min(g.nx - 1, static_cast<int>(std::ceil((rad - g.x0_mm) / g.dx_mm)));
    const int j_lo = std::max(0, static_cast<int>(std::floor((-rad - g.y0_mm) / g.dy_mm)));
    const int j_hi = std::min(g.ny - 1, static_cast<int>(std::ceil((rad - g.y0_mm) / g.dy_mm)));
    std::array<std::size_t, 4> quadrant{};
    Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
    std::size_t n = 0;
    for (int j = j_lo; j <= j_hi; ++j)
      for (int i = i_lo; i <= i_hi; ++i) {
        const double x = g.x(i), y = g.y(j);
        if (x * x + y * y > rad * rad || !h.valid(i, j)) continue;
        ++quadrant[static_cast<std::size_t>((x >= 0 ? 0 : 1) + (y >= 0 ? 0 : 2))];
        // Scaled by the radius so the normal matrix is well conditioned.
        const double u = x / rad, v = y / rad;
        Eigen::Matrix<double, 6, 1> a;
        a << 1, u, v, u * u, u * v, v * v;
        A.noalias() += a * a.transpose();
        b.noalias() += a * h(i, j);
        ++n;
      }
    if (*std::min_element(quadrant.begin(), quadrant.end()) >= 12) {
      Eigen::ColPivHouseholderQR<Eigen::Matrix<double, 6, 6>> qr(A);
      qr.setThreshold(1e-10);
      if (qr.rank() == 6) {
        out.z = qr.solve(b)(0);
        out.radius_mm = rad;
        out.samples = n;
        return out;
      }
    }
    if (rad >= max_radius_mm) break;
    rad = std::min(rad * 1.25, max_radius_mm);
  }
  return out;
}

}  // namespace

const char* to_string(BowReference r) {
  switch (r) {
    case BowReference::kThreePoint: return "three_point";
    case BowReference::kThreePointMoved: return "three_point_moved";
    case BowReference::kBestFitPlane: return "best_fit_plane";
    case BowReference::kNone: return "none";
  }
  return "none";
}

const char* to_string(CenterSource c) {
  switch (c) {
    case CenterSource::kMeasured: return "measured";
    case CenterSource::kLocalFit: return "local_fit";
    case CenterSource::kNone: return "none";
  }
  return "none";
}

Status validate(const BowWarpOptions& o) {
  if (!(o.wafer_diameter_mm > 0.0) || !std::isfinite(o.wafer_diameter_mm))
    return invalid("wafer_diameter", "must be finite and > 0 mm");
  if (!(o.edge_exclusion_mm >= 0.0) || !(o.edge_exclusion_mm < 0.5 * o.wafer_diameter_mm))
    return invalid("edge_exclusion", "must be >= 0 and smaller than the wafer radius");
  if (!std::isfinite(o.reference_angle_deg)) return invalid("reference_angle", "must be finite");
  if (!(o.reference_search_mm >= 0.0) || !std::isfinite(o.reference_search_mm))
    return invalid("reference_search", "must be finite and >= 0 mm");
  if (!(o.center_fit_radius_mm >= 0.0) || !std::isfinite(o.center_fit_radius_mm))
    return invalid("center_fit_radius", "must be finite and >= 0 mm");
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

  // Warp first: its best-fit plane is also the bow reference of last resort.
  const Map area = apply_edge_exclusion(height, o.wafer_diameter_mm, o.edge_exclusion_mm);
  Expected<Plane> best_fit = fit_plane(area);
  if (!best_fit) {
    Error e = best_fit.error();
    e.reason += " (within the analysed radius " + std::to_string(ra) + " mm)";
    return e;
  }

  // Three-point reference plane, points moved along the circle where the
  // requested ones have no data.
  bool all_found = true, moved = false;
  Eigen::Matrix3d A;
  Eigen::Vector3d b;
  for (int k = 0; k < 3; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const double t = (o.reference_angle_deg + 120.0 * k) * std::numbers::pi / 180.0;
    const double x = ra * std::cos(t), y = ra * std::sin(t);
    ReferencePoint p{x, y, sample_complete(height, x, y)};
    bw.requested_points[ku] = p;
    if (!std::isfinite(p.z_mm)) {
      const auto q = nearest_on_circle(height, ra, t, o.reference_search_mm);
      if (!q) {
        all_found = false;
        bw.substitutions.push_back("bow: three-point reference point " + point_text(x, y) +
                                   " has no data within " + std::to_string(o.reference_search_mm) +
                                   " mm along the reference circle; bow is referred to the best-fit plane instead");
        continue;
      }
      bw.substitutions.push_back("bow: three-point reference point " + point_text(x, y) +
                                 " has no data; moved along the reference circle to " + point_text(q->x_mm, q->y_mm));
      p = *q;
      moved = true;
    }
    bw.reference_points[ku] = p;
    A.row(k) << 1.0, p.x_mm, p.y_mm;
    b(k) = p.z_mm;
  }
  Plane bow_plane;
  if (all_found) {
    const Eigen::Vector3d q = A.fullPivLu().solve(b);
    bw.three_point_plane = Plane{q(0), q(1), q(2)};
    bw.bow_reference = moved ? BowReference::kThreePointMoved : BowReference::kThreePoint;
    bow_plane = bw.three_point_plane;
  } else {
    bw.three_point_plane = Plane{kNaN, kNaN, kNaN};
    bw.bow_reference = BowReference::kBestFitPlane;
    bow_plane = *best_fit;
  }

  bw.center_height_mm = sample_complete(height, 0.0, 0.0);
  if (!std::isfinite(bw.center_height_mm)) {
    const CenterFit f = center_from_local_fit(height, o.center_fit_radius_mm);
    if (std::isfinite(f.z)) {
      bw.center_height_mm = f.z;
      bw.center_source = CenterSource::kLocalFit;
      bw.center_fit_radius_mm = f.radius_mm;
      bw.center_fit_samples = f.samples;
      bw.substitutions.push_back("bow: no data at the wafer centre (0, 0); its height is a local quadratic fit to " +
                                 std::to_string(f.samples) + " samples within " + std::to_string(f.radius_mm) + " mm");
    } else {
      bw.center_source = CenterSource::kNone;
      bw.bow_reference = BowReference::kNone;
      bw.substitutions.push_back("bow: no data at the wafer centre (0, 0) nor on every side of it within " +
                                 std::to_string(o.center_fit_radius_mm) + " mm; bow is not reported");
    }
  }
  bw.bow_mm = bw.center_source == CenterSource::kNone ? kNaN : bw.center_height_mm - bow_plane.at(0.0, 0.0);

  // Warp over the analysed area.
  if (o.warp_reference == WarpReference::kBestFitPlane || !all_found) {
    if (o.warp_reference == WarpReference::kThreePoint)
      bw.substitutions.push_back("warp: the three-point reference is incomplete; warp is referred to the best-fit plane");
    bw.warp_plane = *best_fit;
    bw.warp_reference = WarpReference::kBestFitPlane;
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
