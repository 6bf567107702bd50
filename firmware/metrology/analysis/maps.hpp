// Map utilities for the analysis: edge exclusion, pre/post differences,
// interpolation, statistics and midline profiles. Values keep the unit of
// the map they come from.
#pragma once

#include <cstddef>
#include <string>
#include <utility>
#include <vector>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

// NaN outside the disc of radius diameter/2 - exclusion centred on the
// world origin (the wafer centre); a node exactly on the circle is kept.
// A radius <= 0 gives an all-NaN map.
Map apply_edge_exclusion(const Map& map, double diameter_mm, double exclusion_mm);

// post - pre node by node, NaN where either is NaN. Both must be on the same
// grid (same_grid(), 1e-6 mm): otherwise an error naming "post" and both grids.
Expected<Map> difference(const Map& post, const Map& pre);

// Moving average over a square of +-half_width_mm (valid samples only, by
// summed-area tables); NaN stays NaN. An evaluation length for maps that
// are second derivatives of noisy data (curvature, stress).
Map box_smooth(const Map& map, double half_width_mm);

// Bilinear interpolation at (x, y) over the valid corners of the cell that
// holds the point, weights renormalised over the valid ones; NaN outside the
// grid or when no corner with non-zero weight is valid.
double sample_bilinear(const Map& map, double x_mm, double y_mm);

// Mean of the valid samples within radius_mm of (x, y) (inclusive); NaN if none.
double mean_within(const Map& map, double x_mm, double y_mm, double radius_mm);

struct MapStats {
  std::size_t count = 0;  // valid samples
  double mean = kNaN, rms = kNaN, stddev = kNaN, min = kNaN, max = kNaN;
  double pv() const { return max - min; }
};
MapStats map_stats(const Map& map);
// Median of the valid samples (the upper one of an even count); NaN if none.
double map_median(const Map& map);

// (position_mm, value) pairs, NaN-free, sorted by position.
using Profile = std::vector<std::pair<double, double>>;

// Along x at height y (default: the horizontal midline y = 0): one point
// per grid column, linearly interpolated between the two rows around y;
// columns without valid data are skipped.
Profile profile_along_x(const Map& map, double y_mm = 0.0);
// Along y at x (default: the vertical midline x = 0), one point per row.
Profile profile_along_y(const Map& map, double x_mm = 0.0);

// "nx x ny, x0 .. dx .." for error messages.
std::string describe(const Grid& g);

}  // namespace pmd
