// The stress step of a pre/post pair: Stoney film stress from the curvature
// change between two stored measurements on one grid, with the height and
// mean-curvature changes and the summary. Shared by `pmd-lab stress` and
// pmdd's post measurements.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include <optional>

#include "metrology/analysis/nonlocal.hpp"
#include "metrology/analysis/stoney.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "pipeline/result_io.hpp"

namespace pmd {

// Stoney's small-deflection premise (docs/analysis.md "Large
// deflections"): the film's deflection over the wafer, |delta H| r^2 / 2
// with delta H the mean curvature change and r the radius of the data,
// over the substrate thickness. Above kLargeDeflectionLimit the linear
// relation errs by more than 10 % (Masters and Salamon) and a warning says so.
inline constexpr double kLargeDeflectionLimit = 0.5;

struct StressStep {
  Grid grid;
  StressMaps stress;
  Map height_change_mm;
  Map mean_curvature_change;
  StressSummary summary;
  // With the non-local model (analysis.stress_model "nonlocal"): its
  // stress and interfacial shear maps (Pa), and their summary.
  std::optional<NonlocalStress> nonlocal;
  double nonlocal_mean_mpa = kNaN, nonlocal_center_mpa = kNaN;
  double deflection_mm = kNaN;         // the film's deflection over the data's radius
  double deflection_parameter = kNaN;  // deflection / substrate thickness
  std::vector<std::string> warnings;
};

// summary.json keys of the step beyond the maps: "large_deflection"
// (deflection_um, parameter, limit) and "warnings".
nlohmann::json stress_step_json(const StressStep& step);

// `post_name` names the post measurement in the error when the grids differ.
// smoothing_mm > 0 box-smooths both curvatures first (<= the wafer size).
// `nonlocal` set: the non-local model too (nonlocal.hpp), from the
// curvature changes.
Expected<StressStep> stress_step(StoredMeasurement pre, StoredMeasurement post, const StoneyInputs& inputs,
                                 double smoothing_mm, double center_radius_mm, const std::string& post_name,
                                 const std::optional<NonlocalOptions>& nonlocal = std::nullopt);

// The step's extra maps for write_stress_files: the non-local model's
// stress_nonlocal, interfacial_shear_x, interfacial_shear_y (MPa).
std::vector<NamedMap> stress_step_maps(const StressStep& step);

}  // namespace pmd
