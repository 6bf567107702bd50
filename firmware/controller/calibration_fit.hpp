// Calibration.Fit on the tool (docs/calibration.md "On the tool"): the
// screen calibration from mirror poses the tool captured (done
// measurements of a capture-only recipe), by pipeline/screen_fit as
// `pmd-lab calibrate screen` runs it, stored as a new calibration that is
// not active; the camera's intrinsics from board views, as `pmd-lab
// calibrate camera` fits them, returned as camera.json.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "controller/calibrations.hpp"
#include "metrology/calibration/camera_intrinsics.hpp"
#include "pipeline/screen_fit.hpp"

namespace pmd::controller {

inline constexpr std::size_t kMaxFitViews = 50;

enum class FitKind { kScreen, kCamera };

struct FitRequest {
  FitKind kind = FitKind::kScreen;
  std::vector<std::int64_t> view_ids;  // mirror poses or board views, in order
  std::string camera_json;             // screen: a camera.json (step 1); empty: the active calibration's camera
  std::string label;
  int stride_px = 2;
  bool fit_sag = true;
  CheckerboardSpec board;              // camera
  bool check_only = false;             // camera: find the board in each view, fit nothing
};

// A board view: its corners and the fraction of the image they span.
struct BoardViewCheck {
  int corners = 0;
  double coverage = 0;
};

struct FitOutcome {
  // Screen: the fit, calibration.json as stored, and the stored file (not active).
  ScreenFit fit;
  std::string bytes;
  CalibrationOutcome stored;
  // Camera: each view's board, and (unless check_only) the fit and camera.json.
  std::vector<BoardViewCheck> boards;
  std::optional<CameraCalibration> camera;
  std::string camera_json;
};

}  // namespace pmd::controller
