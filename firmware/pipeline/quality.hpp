// A measurement's quality figures and the gates a recipe sets on them
// (docs/analysis.md "Quality gates"). A result whose figures fall outside
// the limits is not a result: the controller fails it with its own fault
// instead of storing it as done, so a capture that decoded a few per cent
// of its pixels cannot be paired into a wrong stress. Pure computation.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "base/status.hpp"

namespace pmd {

struct DecodeResult;
struct MeasurementResult;

// What a measurement says of its own data. Every figure is a fraction or
// in the unit its name gives; NaN where it cannot be formed.
struct QualityFigures {
  double valid_fraction = 0;           // height nodes / grid nodes inside the aperture
  double decoded_fraction = 0;         // decoded camera pixels / all pixels (depends on the field of view: not gated)
  double order_error_fraction = 0;     // pixels whose period orders disagreed / all pixels
  double modulation_median = 0;        // median fringe modulation of decoded pixels, fraction of full scale
  double screen_sigma_median_px = 0;   // median of the decoder's 1-sigma screen coordinate (u and v), panel px
  double integration_residual_rad = 0; // RMS of the slopes the heights do not explain
  double rc_last_change_um = 0;        // largest height change of the last RC round
};

// The limits; every one is on by default (the defaults of docs/recipes.md,
// placed between good and spoilt data in docs/accuracy.md "Quality figures").
struct QualityLimits {
  double min_valid_fraction = 0.5;
  double max_order_error_fraction = 0.02;
  double min_modulation = 0.05;
  double max_screen_sigma_px = 0.25;
  double max_integration_residual_rad = 5e-5;
  double max_rc_change_um = 1.0;
};

// limits inside their documented ranges; `path` prefixes field names.
Status validate(const QualityLimits& limits, const std::string& path);

struct QualityCheck {
  std::string figure;  // the QualityFigures name, e.g. "valid_fraction"
  std::string limit;   // the QualityLimits name, e.g. "min_valid_fraction"
  double value = 0, bound = 0;
  bool passed = true;
};

struct QualityReport {
  QualityFigures figures;
  QualityLimits limits;
  std::vector<QualityCheck> checks;
  bool passed() const;
  // "valid_fraction 0.058 < min_valid_fraction 0.5; ..." for the failed checks.
  std::string failures() const;
};

// The figures of a decode (modulation, screen sigma: medians over the
// decoded pixels) and of the reconstruction made from it.
QualityFigures quality_figures(const DecodeResult& decoded, const MeasurementResult& m);

// A figure that is NaN (not formed) fails its gate: a gate that cannot be
// checked does not pass. With `skip_unformed` (a stored result older than
// a figure) such a gate is left out instead.
QualityReport judge_quality(const QualityFigures& figures, const QualityLimits& limits, bool skip_unformed = false);

nlohmann::json quality_figures_to_json(const QualityFigures& f);
nlohmann::json quality_limits_to_json(const QualityLimits& l);
nlohmann::json quality_report_to_json(const QualityReport& r);
// A stored result's figures: summary.json's "quality.figures", or for a
// result written before quality figures existed, those its metrics,
// integration and decode blocks give (the others NaN).
QualityFigures quality_figures_from_summary(const nlohmann::json& summary);

}  // namespace pmd
