// A measurement recipe (docs/recipes.md): what to show, how to expose, how
// to reconstruct, which substrate and film, and the pass/fail limits. Read
// strictly: a wrong type, an unknown key or a value out of range is one
// error naming the field ("recipe.fringes.steps: ..."). Stored versions are
// immutable (the store); a measurement records the name and version it ran.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "controller/record_enums.hpp"
#include "base/status.hpp"
#include "pipeline/dies.hpp"
#include "pipeline/quality.hpp"

namespace pmd::controller {

struct Limit {
  std::optional<double> min, max;
  bool empty() const { return !min && !max; }
};

// The default resolution, chosen so that the simulated tool's stress maps
// meet the noise target of docs/accuracy.md "Stress maps".
inline constexpr double kDefaultResolutionMm = 5.5;

struct Recipe {
  std::string name;  // [A-Za-z0-9._-]{1,64}
  std::string description;
  // Wafer and reconstruction.
  double wafer_diameter_mm = 300;
  double edge_exclusion_mm = 3;
  double grid_mm = 0.5;
  // The curvature estimator's support (docs/analysis.md "Resolution"):
  // the stress and curvature maps' spatial resolution, traded against
  // their noise.
  double resolution_mm = kDefaultResolutionMm;
  // "stoney" (local, uniform film) or "nonlocal" (a non-uniform film:
  // docs/analysis.md "Non-uniform films"; needs the substrate's Poisson
  // ratio, from poisson or the material table).
  std::string stress_model = "stoney";
  // Fringes (screen px); empty periods: the panel's default sequence.
  std::vector<double> periods_u_px, periods_v_px;
  int steps = 8;
  // Camera.
  double exposure_us = 20000;
  std::optional<double> gain_db;
  double settle_ms = 20;  // after the flip, before the trigger
  // Substrate: exactly one of material, (youngs_gpa, poisson), biaxial_modulus_gpa.
  std::string material;   // a name of substrate_materials(): "si100", "si111", "4hsic", ...
  std::optional<double> youngs_gpa, poisson, biaxial_modulus_gpa;
  double substrate_thickness_um = 775;
  double film_thickness_nm = 500;
  MeasurementKind kind = MeasurementKind::kSingle;  // the default when a start does not say
  // Pass/fail: a measurement with no limit set is judged "none".
  Limit stress_mpa, bow_um, warp_um;
  // A die grid (docs/recipes.md "Dies"): per-die results of a post, judged
  // by the die limits (which need a die grid).
  std::optional<DieGrid> dies;
  Limit die_stress_mpa, die_curvature_range_per_m, die_warp_um;
  // Quality gates (docs/recipes.md "Quality gates"): always on; a result
  // outside them fails with quality_gate instead of ending done.
  QualityLimits quality;
  bool keep_raw_frames = false;
  // A capture kept as a dataset and not processed (docs/recipes.md
  // "Capture only"): a calibration view such as a mirror pose
  // (docs/calibration.md "On the tool"), whose maps would mean nothing.
  // Needs keep_raw_frames; its measurements are single, never a pre or post.
  bool capture_only = false;

  // Pa: from whichever substrate form the recipe gives.
  Expected<double> biaxial_modulus_pa() const;
  // The substrate's Poisson ratio: `poisson`, else the material table's.
  Expected<double> poisson_ratio() const;
};

inline constexpr int kMaxRecipeFrames = 512;  // 2 axes x periods x steps

// Parses and checks every field; `path` prefixes field names ("recipe").
Expected<Recipe> recipe_from_json(const nlohmann::json& j, const std::string& path = "recipe");
nlohmann::json recipe_to_json(const Recipe& r);  // complete; recipe_from_json reads it back
Status validate(const Recipe& r, const std::string& path = "recipe");

// The built-in recipe for the simulated tool's wafers (sim-<d>-<MPa>...):
// Si(100), 775 um at 300 mm and 725 um at 200 mm, a 500 nm film, the
// panel's default fringes.
Recipe default_sim_recipe(double diameter_mm);

}  // namespace pmd::controller
