// Calibration verification (paper section 6.1, Fig. 20):
// measure a reference sphere of known radius with the calibration and judge
// the reconstruction against it. A calibration error shows up here as a
// radius error (scale: screen distance, camera focal length) and as
// low-order residual shape (screen sag, distortion) that no amount of
// averaging removes; phase noise alone gives a few nm.
#pragma once

#include <string>
#include <vector>

#include "metrology/analysis/sphere.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

// Default acceptance: the paper's result with
// screen compensation (500.59 mm for 500 mm, PV 0.48 um, RMS 0.045 um).
struct SphereTolerance {
  double max_radius_error_pct = 0.1;  // |R - R_nominal| / |R_nominal| (the paper reached 0.118 %)
  double max_pv_um = 0.48;
  double max_rms_um = 0.045;
};

struct SphereVerification {
  double nominal_radius_mm = 0;   // signed like SphereFit: > 0 concave up
  SphereFit fit;                  // of the height map handed in
  double radius_error_mm = 0;     // fit.radius_mm - nominal_radius_mm
  double radius_error_pct = 0;    // relative to |nominal|
  double pv_um = 0, rms_um = 0;   // fit residual
  Map residual_mm;                // signed distance to the fitted sphere, +z side positive
  std::vector<std::string> failures;  // one line per exceeded tolerance; empty = passed
  std::vector<std::string> exceeded;  // the same tolerances by name: "max_radius_error_pct", "max_pv_um", "max_rms_um"
  bool passed() const { return failures.empty(); }
};

// Errors: nominal radius zero or not finite, a negative or NaN tolerance
// (kInvalidArgument, naming the field).
Status validate_sphere_reference(double nominal_radius_mm, const SphereTolerance& tolerance);

// `height`: the reconstruction over the region to judge (the caller applies
// the edge exclusion). Errors: those of validate_sphere_reference; a height
// map the sphere fit refuses.
Expected<SphereVerification> verify_reference_sphere(const Map& height, double nominal_radius_mm,
                                                     const SphereTolerance& tolerance = {});

}  // namespace pmd
