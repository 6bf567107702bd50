// A calibration.json's content from the results of a calibration run:
// screen calibration, optional stage frame, the camera file they used and
// the source files (hashed). Shared by pmd-lab calibrate screen and pmdd,
// so both record the same fields the same way.
#pragma once

#include <chrono>
#include <optional>
#include <string>
#include <vector>

#include "dataset/calibration_file.hpp"
#include "metrology/calibration/camera_intrinsics.hpp"
#include "metrology/calibration/joint.hpp"
#include "metrology/calibration/screen_calibration.hpp"
#include "metrology/calibration/stage.hpp"
#include "base/status.hpp"

namespace pmd {

struct CalibrationRun {
  CameraFile camera;                    // the intrinsics used, with their uncertainty
  std::string camera_path;              // hashed into sources ("camera")
  std::string camera_sha256;            // given: the camera's hash, camera_path only names it (not a file here)
  std::vector<std::string> pose_paths;  // one per mirror pose, in the order calibrated ("pose")
  std::string stage_path;               // the flat's dataset; empty: no stage frame ("stage")
  double flat_thickness_mm = 0;
  std::string fiducials_path;           // empty: none ("fiducials")
  ScreenCalibrationOptions options;     // as run, recorded under "method"
  int stride_px = 1;
  std::string software;                 // e.g. "pmd-lab 0.1.0"
  // The joint refinement of board and mirror data, when it ran (then `cal`
  // has adopted it, adopt_joint): the intrinsics' 1-sigma and the board
  // RMS come from it instead of camera.json, and "method" records it.
  std::optional<JointCalibration> joint;
  std::chrono::system_clock::time_point created = std::chrono::system_clock::now();
};

// The start of a joint refinement from camera.json: its intrinsics, RMS,
// and the detected views' corners and board poses. Errors name `file` and
// "views" when the file has none (written by hand or by an older pmd-lab).
Expected<CameraCalibration> camera_calibration_from_file(const CameraFile& camera, const std::string& file);

// camera.json of a board calibration (step 1; pmd-lab calibrate camera and
// the tool's Calibration.Fit): the intrinsics with their RMS and 1-sigma,
// the fit's options, the board, every image and each detected view (for a
// joint refinement); sources and created are the caller's.
CameraFile camera_file_of(const CameraCalibration& cal, const BoardRecord& board, const CameraCalibrationOptions& options);

// Errors: "pose_paths" (count differs from the calibrated mirrors), the
// source files' (hashing: not found, unreadable).
Expected<CalibrationFile> assemble_calibration(const CalibrationRun& run, const ScreenCalibration& cal,
                                               const std::optional<StageCalibration>& stage);

}  // namespace pmd
