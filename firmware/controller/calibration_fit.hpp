// Calibration.Fit on the tool (docs/calibration.md "On the tool"): the
// screen calibration from mirror poses the tool captured (done
// measurements of a capture-only recipe), by pipeline/screen_fit as
// `pmd-lab calibrate screen` runs it, stored as a new calibration that is
// not active.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "controller/calibrations.hpp"
#include "pipeline/screen_fit.hpp"

namespace pmd::controller {

inline constexpr std::size_t kMaxFitViews = 50;

struct FitRequest {
  std::vector<std::int64_t> view_ids;  // mirror poses, in order
  std::string camera_json;             // a camera.json (step 1); empty: the active calibration's camera
  std::string label;
  int stride_px = 2;
  bool fit_sag = true;
};

struct FitOutcome {
  ScreenFit fit;
  std::string bytes;          // calibration.json as stored
  CalibrationOutcome stored;  // not active
};

}  // namespace pmd::controller
