// A measurement as the controller carries it from admission through the
// capture to the processing: what was asked, the recipe, the geometry, the
// capture and its decode, the kept frames' spool. One owner at a time: the
// sequencer's queue, then the worker's.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <system_error>
#include <vector>

#include "controller/calibrations.hpp"
#include "controller/controller.hpp"
#include "controller/decode_feed.hpp"
#include "controller/recipe.hpp"
#include "controller/sequencer.hpp"
#include "dataset/dataset.hpp"
#include "hal/sample.hpp"
#include "metrology/analysis/verification.hpp"
#include "pipeline/measure.hpp"

namespace pmd::controller {

struct Job {
  std::int64_t id = 0;
  StartRequest request;
  MeasurementKind kind = MeasurementKind::kSingle;
  Recipe recipe;
  int recipe_version = 0;
  // A verification (Controller::verify): the sphere and its tolerances, and
  // the calibration file judged ("" for the simulator's own geometry).
  std::optional<hal::ReferenceSphere> sphere;
  SphereTolerance tolerance;
  std::string calibration_file;
  std::optional<std::int64_t> pre_id;
  // A repeatability study's earlier members (StartRequest::study_of).
  std::vector<std::int64_t> study_of;
  // The geometry the frames are processed with: the controller's for a
  // capture, the stored frames' own for a reprocessing.
  CameraModel camera;
  ScreenModel screen;
  ScreenPoseSigma screen_sigma;  // the calibration's, for the correlated uncertainty term
  std::string calibration_id;
  // Takes a calibration's geometry (or the simulator's) for this job.
  void use(const MeasurementGeometry& g) {
    camera = g.camera;
    screen = g.screen;
    screen_sigma = g.screen_sigma;
    calibration_id = g.calibration_id;
    if (g.file) calibration_file = g.file->string();
  }
  // A reprocessing: the measurement whose raw frames (a pmd-dataset/1 in
  // its result directory) the worker loads instead of a capture.
  std::optional<std::int64_t> reprocessed_from;
  std::optional<Dataset> frames_dataset;
  std::filesystem::path frames_dir;
  Capture capture;
  // The frames' decode during the capture.
  std::unique_ptr<DecodeFeed> decode;
  // Kept raw frames, written there as they come (Store::spool_dir) and
  // linked into the result; removed with the job, whatever its end.
  struct Spool {
    std::filesystem::path dir;
    // Before the record is final (a waiter then finds no spool); the
    // destructor is the backstop.
    void remove() {
      std::error_code ec;
      if (!dir.empty()) std::filesystem::remove_all(dir, ec);
      dir.clear();
    }
    ~Spool() { remove(); }
  } spool;
  IntegrationCache* cache = nullptr;
};

// The job's decode started for the capture of `frames`. Frames are
// decoded as they come: a group of steps is folded and let go once
// complete, so the capture never holds all of them, and in the camera's
// buffers where they can be (DecodeFeed), so the feed is told the size of
// the camera's pool. With `spool_dir`, each frame is written there first
// (the recipe keeps them), by the same thread, one at a time. 502 store
// write failed when the spool cannot be made.
std::optional<FaultError> start_decode(Job& job, const std::vector<FringeFrame>& frames, const std::optional<std::filesystem::path>& spool_dir,
                                       const hal::BulkPriority& priority, int camera_buffers);

}  // namespace pmd::controller
