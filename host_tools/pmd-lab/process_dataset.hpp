// What `pmd-lab process` and `pmd-lab calibrate verify` share: the options
// of a reconstruction, reading a dataset (with an optional calibration
// file, refused when invalid, stale or mismatched), and the measurement.
#pragma once

#include <filesystem>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "dataset/dataset.hpp"
#include "base/status.hpp"
#include "pipeline/measure.hpp"

namespace pmd::lab {

struct ProcessArgs {
  std::string dataset, integrator = "slih", calibration;
  double max_calibration_age_days = 0;  // 0: no limit
  double grid_mm = 0.5, diameter_mm = 0.0, edge_exclusion_mm = 3.0;
  int iterations = 4;
  int curvature_window = 5;
  double resolution_mm = 0;  // > 0: the curvature estimator's support in mm, instead of curvature_window
  bool drop_sag = false;  // reconstruct as if the panel were flat (verify --no-sag)
};

// The reconstruction options on `sub` (DATASET and --out are the caller's).
void add_process_options(CLI::App* sub, ProcessArgs& a);

struct ProcessedDataset {
  Dataset dataset;          // with the calibration applied
  ProcessOptions options;
  MeasurementResult result;
  nlohmann::json provenance;  // dataset, calibration and options, for summary.json
};

Expected<ProcessedDataset> process_dataset(const ProcessArgs& a);

// height.png and the curvature pictures.
Status write_process_pictures(const std::filesystem::path& dir, const MeasurementResult& m, double diameter_mm);

}  // namespace pmd::lab
