// One wafer measurement, from fringe frames (or decoded screen coordinates)
// to heights, slopes, curvature and shape metrics. Pure computation over
// the metrology modules, shared by pmd-lab and pmdd; no file I/O.
#pragma once

#include <functional>
#include <span>
#include <string>
#include <vector>

#include "metrology/analysis/bow_warp.hpp"
#include "metrology/analysis/curvature.hpp"
#include "metrology/analysis/maps.hpp"
#include "metrology/analysis/report.hpp"
#include "metrology/analysis/sphere.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "metrology/fringe/decode.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"
#include "metrology/integration/integrate.hpp"
#include "metrology/reconstruction/rc.hpp"
#include "metrology/reconstruction/uncertainty.hpp"
#include "pipeline/quality.hpp"

namespace pmd {

struct ProcessOptions {
  double diameter_mm = 300.0;       // wafer: the reconstruction aperture
  double grid_mm = 0.5;             // RC grid spacing
  double edge_exclusion_mm = 3.0;   // for bow, warp and the sphere fit
  int iterations = 4;               // RC rounds (at most)
  double tolerance_mm = 1e-6;       // RC stops earlier when heights change less
  Integrator integrator = Integrator::kSlih;
  double seed_x_mm = 0.0, seed_y_mm = 0.0, seed_z_mm = 0.0;  // known support height
  DecodeOptions decode;
  CurvatureOptions curvature;
  // Bow/warp reference rules (search along the circle, centre fit); the
  // diameter and edge exclusion come from the fields above.
  BowWarpOptions bow_warp;
  // Called after each RC round (RcOptions::on_round): false stops
  // process_decoded with kCancelled.
  std::function<bool(const RcRound&)> on_round;
  // Uncertainty maps (docs/analysis.md "Uncertainty"): the decoder's
  // per-pixel sigma propagated to slopes, curvature and heights; the
  // heights' by this many noise realizations (height_sigma). 0 = none.
  int uncertainty_samples = 12;
  int uncertainty_coarsen = 5;
  // The calibration's screen-pose uncertainty, for the correlated term
  // (calibration_terms); zero = not known (the simulator's own geometry).
  ScreenPoseSigma screen_pose_sigma;  // the heights' on a 5x coarser grid (height_sigma)
};

// Bounds every size first: diameter <= limits::kMaxDiameterMm, grid_mm
// such that the grid has at most limits::kMaxGridNodes nodes, decode options.
Status validate(const ProcessOptions& options);

struct MeasurementResult {
  Grid grid;
  Map height;              // mm
  Map slope_x, slope_y;    // dimensionless
  CurvatureMaps curvature; // 1/mm; curvature.u its uncertainty
  // Standard uncertainties (1 sigma): heights in mm (relative to the
  // integration seed, as the heights are), slopes dimensionless. Empty maps
  // when uncertainty_samples is 0.
  Map height_sigma, slope_x_sigma, slope_y_sigma;
  // The calibration's correlated term: the mean-curvature change per
  // screen-pose parameter at +1 sigma (empty when no sigma was known).
  std::vector<CalibrationTerm> calibration_terms;
  std::vector<RcRound> rounds;
  bool converged = false;
  IntegrationReport integration;
  DecodeStats decode;
  SphereFit sphere;
  BowWarp bow_warp;
  ShapeReport shape;
  double valid_fraction = 0;  // valid height nodes / grid nodes inside the aperture
  QualityFigures quality;     // what the data says of itself (pipeline/quality.hpp)
  std::vector<std::string> warnings;
  double decode_s = 0, reconstruct_s = 0, analyse_s = 0;
};

// From decoded screen coordinates (the camera-grid maps of decode()).
Expected<MeasurementResult> process_decoded(const DecodeResult& decoded, const CameraModel& camera,
                                            const ScreenModel& screen, const ProcessOptions& options,
                                            IntegrationCache* cache = nullptr);

// The decode step alone: decode() plus the refusal of frames in which no
// pixel decoded. Every error is about the frames (their description, their
// images, bit depth, screen size), so a caller can say in which file.
Expected<DecodeResult> decode_frames(std::span<const CapturedFrame> frames, int bit_depth, const ScreenModel& screen,
                                     const DecodeOptions& options);

// The refusal of decode_frames() for a decode made otherwise (a
// SequenceDecoder fed during a capture): frames in which no pixel decoded.
Expected<DecodeResult> require_decoded_pixels(Expected<DecodeResult> decoded);

// From the captured frames: decode_frames(), then process_decoded().
Expected<MeasurementResult> process_frames(std::span<const CapturedFrame> frames, int bit_depth,
                                           const CameraModel& camera, const ScreenModel& screen,
                                           const ProcessOptions& options, IntegrationCache* cache = nullptr);

}  // namespace pmd
