// Die-level results of a stress map (docs/analysis.md "Dies"): a recipe's
// rectangular die grid laid over the wafer, and for every die that lies
// whole inside the analysed disc its mean film stress, the range of its
// mean-curvature change and its in-die warp. What full-field PMD gives
// over a line scan: a number per die, from every node inside it. Pure
// computation; the verdicts are the caller's (its recipe's die limits).
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

struct DieGrid {
  double pitch_x_mm = 0, pitch_y_mm = 0;  // > 0: die centres at offset + (i pitch_x, j pitch_y)
  double size_x_mm = 0, size_y_mm = 0;    // the die (<= pitch); 0: the pitch
  double offset_x_mm = 0, offset_y_mm = 0;  // a die centre, |offset| <= pitch / 2
  double edge_exclusion_mm = 3;           // a die must lie whole within the radius minus this
  double min_valid_fraction = 0.5;        // of its nodes with stress, below: "no data", not guessed
};

// Every field in its range, and at least one die on a wafer of this
// diameter; `path` prefixes field names ("recipe.dies").
Status validate(const DieGrid& grid, double wafer_diameter_mm, const std::string& path);

struct DieResult {
  int column = 0, row = 0;      // die index: centre at offset + (column pitch_x, row pitch_y)
  double x_mm = 0, y_mm = 0;    // its centre
  int i0 = 0, i1 = -1, j0 = 0, j1 = -1;  // its grid nodes: columns i0..i1, rows j0..j1
  std::size_t nodes = 0, valid = 0;
  double valid_fraction = 0;
  bool enough_data = false;     // valid_fraction >= min_valid_fraction
  // With enough data (NaN otherwise):
  double stress_mean_mpa = kNaN;          // mean of sigma_mean over its valid nodes
  double curvature_range_per_m = kNaN;    // max - min of the mean-curvature change
  double warp_um = kNaN;                  // PV of the height change about its own best-fit plane
};

// The dies of `grid` inside the disc of `wafer_diameter_mm`, in rows from
// -y to +y, each from -x to +x. Maps: stress in Pa, curvature change in
// 1/mm, height change in mm, all on one grid.
Expected<std::vector<DieResult>> die_results(const DieGrid& grid, double wafer_diameter_mm, const Map& sigma_mean_pa,
                                             const Map& mean_curvature_change, const Map& height_change_mm);

// The die map: every node of a die with data holds its mean stress (MPa),
// a die without data and the space between dies NaN; what the die-map
// picture shows (`die_stress` among a post's stress maps: pmdctl fetch
// --map die_stress --out dies.png).
Map die_stress_map(const Grid& grid, const std::vector<DieResult>& dies);

// The die table: JSON (an array, one object per die, with its verdict) and
// CSV (a header line, then a line per die). `verdicts[k]` is die k's:
// "pass", "fail", "no_data" or "none" (no die limits).
nlohmann::json die_table_json(const std::vector<DieResult>& dies, const std::vector<std::string>& verdicts);
std::string die_table_csv(const std::vector<DieResult>& dies, const std::vector<std::string>& verdicts);

}  // namespace pmd
