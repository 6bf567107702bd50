// The stress step of a pre/post pair: Stoney film stress from the curvature
// change between two stored measurements on one grid, with the height and
// mean-curvature changes and the summary. Shared by `pmd-lab stress` and
// pmdd's post measurements.
#pragma once

#include "metrology/analysis/stoney.hpp"
#include "metrology/core/grid.hpp"
#include "metrology/core/status.hpp"
#include "pipeline/result_io.hpp"

namespace pmd {

struct StressStep {
  Grid grid;
  StressMaps stress;
  Map height_change_mm;
  Map mean_curvature_change;
  StressSummary summary;
};

// `post_name` names the post measurement in the error when the grids differ.
// smoothing_mm > 0 box-smooths both curvatures first (<= the wafer size).
Expected<StressStep> stress_step(StoredMeasurement pre, StoredMeasurement post, const StoneyInputs& inputs,
                                 double smoothing_mm, double center_radius_mm, const std::string& post_name);

}  // namespace pmd
