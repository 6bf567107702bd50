// The screen calibration from mirror-pose datasets (docs/calibration.md
// steps 2 and 4): each pose decoded with the eroded mask, its
// correspondences taken, the inverse-ray adjustment with the screen sag,
// and the calibration file assembled. One procedure for `pmd-lab calibrate
// screen` (datasets on a disk) and the tool's Calibration.Fit (the
// datasets of capture-only measurements).
#pragma once

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "base/status.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/dataset.hpp"
#include "metrology/calibration/observations.hpp"
#include "metrology/calibration/screen_calibration.hpp"
#include "metrology/fringe/decode.hpp"

namespace pmd {

// A pose dataset decoded as the calibration reads it: the eroded mask, no
// fitted coordinates at the rim (extend_px 0), at `min_modulation` of full
// scale.
struct DecodedPose {
  Dataset dataset;
  DecodeResult decoded;
};
Expected<DecodedPose> decode_pose_dataset(const std::string& dir, double min_modulation);

// Every pose must come from one camera at one setting and one panel: `ds`
// (named `name`) against the first pose `ref` (named `ref_name`) and the
// camera calibration `cal`. Errors name "<name>/dataset.json: <field>".
Status same_pose_settings(const Dataset& ref, const std::string& ref_name, const Dataset& ds, const std::string& name,
                          const CameraModel& cal);

struct ScreenFitOptions {
  int stride_px = 2;             // every N-th camera pixel along x and y
  double min_modulation = 0.02;  // decode, fraction of full scale
  bool fit_sag = true;
  int sag_degree = 6;
  int threads = 1;
};

// What a pose gave, reported as each is decoded.
struct ScreenFitPose {
  std::string name;
  std::size_t pixels = 0, valid = 0, correspondences = 0;
  std::vector<std::string> warnings;
};

// Every pose dataset decoded and checked against the first and the camera,
// its correspondences every `stride_px` pixels; `on_pose` after each.
struct ObservedPoses {
  std::vector<PoseObservations> observations;
  std::vector<ScreenFitPose> reports;
  Dataset reference;  // the first pose's dataset: the panel, the settings
};
Expected<ObservedPoses> observe_poses(const std::vector<std::string>& poses, const CameraModel& camera, int stride_px,
                                      double min_modulation, const std::function<void(const ScreenFitPose&)>& on_pose = {});

struct ScreenFit {
  ScreenCalibration calibration;
  CalibrationFile file;  // assembled, not written
  std::vector<ScreenFitPose> poses;
};

// `camera` and where it came from (`camera_source`, hashed into the file's
// sources as given by `camera_sha256`); the poses' directories, in order;
// `software` as the file records it.
struct ScreenFitInput {
  CameraFile camera;
  std::string camera_source, camera_sha256;
  std::vector<std::string> poses;
  ScreenFitOptions options;
  std::string software;
};

// Errors: "poses" (fewer than 3), a pose's own (decode, settings,
// correspondences, naming it), the adjustment's (under- or poorly
// determined). `on_pose` is called after each pose is decoded.
Expected<ScreenFit> fit_screen(const ScreenFitInput& input, const std::function<void(const ScreenFitPose&)>& on_pose = {});

}  // namespace pmd
