// The screen calibration of section 3 end to end (Fig. 4): per mirror pose
// the virtual screen by PnP, the screen pose and mirror planes in closed
// form, the inverse ray-trace bundle adjustment, then the screen sag
// (eq. 6): the sag model the data support (none, or a polynomial degree,
// chosen by BIC) fitted jointly with the poses, and checked by an eq. 6 fit
// of the final residuals. Ceres-style: options in,
// a result that reports its own quality (residuals per pose, uncertainty of
// every parameter, each round's summary) out; an under-determined or
// poorly determined problem is an error, never a result that looks valid.
#pragma once

#include <optional>
#include <span>
#include <string>
#include <vector>

#include "metrology/calibration/bundle.hpp"
#include "metrology/calibration/closed_form.hpp"
#include "metrology/calibration/mirror.hpp"
#include "metrology/calibration/observations.hpp"
#include "metrology/calibration/sag.hpp"
#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd {

// How the sag (eq. 6) and the adjustment are combined.
enum class SagMethod {
  // Default. The adjustment fits the sag's coefficients together with the
  // poses (eq. 6 is the Jacobian of a residual with respect to the sag);
  // an eq. 6 fit of the final residuals checks that nothing is left.
  kJoint,
  // Rounds of "eq. 6 fit of the residuals, then adjust again", as the paper
  // describes. Converges slowly: the mirror poses absorb part of each
  // round's sag (docs/calibration.md has the numbers).
  kAlternating,
};
const char* to_string(SagMethod m);

struct ScreenCalibrationOptions {
  ClosedFormOptions closed_form;
  BundleOptions bundle;  // cost kInverseRay unless comparing (Fig. 17)
  bool fit_sag = true;
  SagMethod sag_method = SagMethod::kJoint;
  int sag_rounds = 3;                // at most: full-data sag rounds (joint), or eq. 6 rounds (alternating)
  double sag_tolerance_mm = 0.002;   // stop when a round's sag increment has a smaller PV
  SagOptions sag;  // sag.degree: the highest degree tried
  // kJoint: choose the sag model (none, or an even degree up to
  // sag.degree) by the Bayesian information criterion on the first data
  // set. Off: always fit sag.degree.
  bool select_sag_degree = true;
  // The first adjustments (from the closed form, the first sag fit) use
  // every coarse_factor-th correspondence, the last ones all: the same
  // answer in a fraction of the time. 1 = all, always.
  int coarse_factor = 4;
  // A result whose 1-sigma uncertainty exceeds any of these is refused as
  // poorly determined (kDegenerate), naming the parameter.
  double max_translation_std_mm = 0.5;
  double max_rotation_std_deg = 0.05;
  double max_normal_std_deg = 0.05;
  // Start of the adjustment. Empty (the default): the closed form, no guess
  // typed in by hand. Set both to re-adjust from a previous calibration or
  // to test convergence from a bad start.
  std::optional<ScreenModel> initial_screen;
  std::vector<MirrorPlane> initial_mirrors;
};

struct ScreenCalibration {
  CameraModel camera;  // as given: the inverse ray adjustment never changes it (2D: the adjusted one)
  ScreenModel screen;  // pose and, with fit_sag, the sag grid
  std::vector<MirrorPlane> mirrors;  // one per pose, input order
  std::vector<VirtualScreenEstimate> virtual_screens;  // empty when started from initial_*
  std::optional<ClosedFormResult> closed_form;         // empty when started from initial_*
  BundleResult bundle;                        // the final adjustment: residuals, uncertainty
  std::vector<BundleSummary> rounds;          // every adjustment, in order
  std::vector<PoseResiduals> residuals_flat;  // the first adjustment's residuals (no sag term; coarse subset)
  ScreenModel screen_flat;                    // the first adjustment's solution (no sag term)
  std::vector<MirrorPlane> mirrors_flat;
  // kJoint model selection: every candidate (degree 0 = no sag) with its
  // number of terms and BIC, and the degree chosen (0: no sag fitted).
  struct SagModel {
    int degree = 0, terms = 0;
    double bic = 0;
  };
  std::vector<SagModel> sag_models;
  int sag_degree = 0;
  std::optional<SagFit> sag;                  // the last eq. 6 fit of the residuals
  std::vector<double> sag_increment_pv_mm;    // per round: PV of the sag the round added
  double sag_check_pv_mm = 0;                 // kJoint: PV of an eq. 6 fit of the final residuals
  std::vector<std::string> warnings;
  double time_s = 0;
};

// `panel` gives the screen's size and pitch (its pose is ignored; a sag, if
// any, is the starting sag). Errors (kDegenerate unless noted) name the
// pose or parameter: no poses, fewer than 3 poses without a start
// ("under-determined"), nearly parallel or single-axis poses, PnP failure,
// rank-deficient adjustment ("under-determined"), uncertainty over the
// limits ("poorly determined"), solver failure (kNumerical).
Expected<ScreenCalibration> calibrate_screen(const CameraModel& camera, const ScreenModel& panel,
                                             std::span<const PoseObservations> poses,
                                             const ScreenCalibrationOptions& options = {});

}  // namespace pmd
