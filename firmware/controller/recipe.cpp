#include "controller/recipe.hpp"

#include "controller/store.hpp"  // validate_recipe_name: one rule for names, the store's

#include <cctype>
#include <cmath>
#include <cstdio>

#include <nlohmann/json.hpp>

#include "json/json_fields.hpp"
#include "metrology/analysis/curvature.hpp"
#include "metrology/analysis/stoney.hpp"
#include "metrology/core/limits.hpp"

namespace pmd::controller {
namespace {

using nlohmann::json;


Status range(double v, double lo, double hi, const std::string& field, const char* unit) {
  if (!(v >= lo && v <= hi)) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "must be %g .. %g %s, got %g", lo, hi, unit, v);
    return invalid(field, buf);
  }
  return Status::Ok();
}

// Reads a number only when present; a present non-number is an error.
Expected<std::optional<double>> optional_number(const json& obj, const std::string& key, const std::string& path) {
  if (jf::optional_member(obj, key) == nullptr) return std::optional<double>{};
  PMD_TRY_ASSIGN(const double v, jf::number(obj, key, path));
  return std::optional<double>(v);
}

Expected<Limit> read_limit(const json& limits, const char* key, const std::string& path) {
  Limit l;
  const json* o = jf::optional_member(limits, key);
  if (o == nullptr) return l;
  const std::string p = jf::join(path, key);
  PMD_TRY(jf::check_known_fields(*o, p, {"min", "max"}));
  PMD_TRY_ASSIGN(l.min, optional_number(*o, "min", p));
  PMD_TRY_ASSIGN(l.max, optional_number(*o, "max", p));
  if (l.min && l.max && *l.min > *l.max) return invalid(jf::join(p, "min"), "is above max");
  return l;
}

json limit_json(const Limit& l) {
  json j = json::object();
  if (l.min) j["min"] = *l.min;
  if (l.max) j["max"] = *l.max;
  return j;
}

}  // namespace

Expected<double> Recipe::biaxial_modulus_pa() const {
  if (biaxial_modulus_gpa) return *biaxial_modulus_gpa * 1e9;
  if (youngs_gpa && poisson) return pmd::biaxial_modulus_pa(*youngs_gpa * 1e9, *poisson);
  return pmd::biaxial_modulus_pa(material);
}

Expected<double> Recipe::poisson_ratio() const {
  if (poisson) return *poisson;
  if (!material.empty()) return pmd::poisson_ratio(material);
  return invalid("substrate", "gives no Poisson ratio (biaxial_modulus_gpa alone): give youngs_gpa and poisson");
}

Status validate(const Recipe& r, const std::string& path) {
  PMD_TRY(validate_recipe_name(r.name, jf::join(path, "name")));
  if (r.description.size() > 1024) return invalid(jf::join(path, "description"), "is longer than 1024 characters");
  const std::string w = jf::join(path, "wafer");
  PMD_TRY(range(r.wafer_diameter_mm, 25, limits::kMaxDiameterMm, jf::join(w, "diameter_mm"), "mm"));
  PMD_TRY(range(r.edge_exclusion_mm, 0, r.wafer_diameter_mm / 4, jf::join(w, "edge_exclusion_mm"), "mm"));
  PMD_TRY(range(r.grid_mm, 0.05, 10, jf::join(path, "grid_mm"), "mm"));
  const double nodes = std::pow(r.wafer_diameter_mm / r.grid_mm + 1, 2);
  if (nodes > static_cast<double>(limits::kMaxGridNodes))
    return invalid(jf::join(path, "grid_mm"), "gives more than " + std::to_string(limits::kMaxGridNodes) + " nodes over the wafer");
  if (auto window = curvature_window_for(r.resolution_mm, r.grid_mm, r.wafer_diameter_mm / 2, jf::join(path, "analysis.resolution_mm"));
      !window.ok())
    return window.error();
  if (r.stress_model != "stoney" && r.stress_model != "nonlocal")
    return invalid(jf::join(path, "analysis.stress_model"), "must be \"stoney\" or \"nonlocal\", got \"" + r.stress_model + "\"");
  if (r.stress_model == "nonlocal")
    if (auto nu = r.poisson_ratio(); !nu.ok())
      return invalid(jf::join(path, "analysis.stress_model"), "\"nonlocal\" needs the substrate's Poisson ratio: " + nu.error().reason);
  const std::string f = jf::join(path, "fringes");
  if (r.steps < 3 || r.steps > limits::kMaxSteps)
    return invalid(jf::join(f, "steps"), "must be 3 .. " + std::to_string(limits::kMaxSteps) + ", got " + std::to_string(r.steps));
  for (const auto* periods : {&r.periods_u_px, &r.periods_v_px}) {
    const std::string key = jf::join(f, periods == &r.periods_u_px ? "periods_u_px" : "periods_v_px");
    if (periods->size() > 8) return invalid(key, "at most 8 periods");
    for (double p : *periods) PMD_TRY(range(p, limits::kMinPeriodPx, limits::kMaxPeriodPx, key, "px"));
  }
  if ((r.periods_u_px.empty()) != (r.periods_v_px.empty()))
    return invalid(jf::join(f, "periods_v_px"), "give periods for both axes, or for neither (the panel's default)");
  const std::size_t frames = (r.periods_u_px.size() + r.periods_v_px.size()) * static_cast<std::size_t>(r.steps);
  if (frames > static_cast<std::size_t>(kMaxRecipeFrames))
    return invalid(jf::join(f, "steps"), std::to_string(frames) + " frames; at most " + std::to_string(kMaxRecipeFrames));
  const std::string c = jf::join(path, "camera");
  PMD_TRY(range(r.exposure_us, 1, 1e7, jf::join(c, "exposure_us"), "us"));
  if (r.gain_db) PMD_TRY(range(*r.gain_db, 0, 48, jf::join(c, "gain_db"), "dB"));
  PMD_TRY(range(r.settle_ms, 0, 10000, jf::join(c, "settle_ms"), "ms"));
  const std::string s = jf::join(path, "substrate");
  const int forms = int(!r.material.empty()) + int(r.youngs_gpa.has_value() || r.poisson.has_value()) + int(r.biaxial_modulus_gpa.has_value());
  if (forms != 1) return invalid(s, "give exactly one of material, youngs_gpa with poisson, biaxial_modulus_gpa");
  if (r.youngs_gpa.has_value() != r.poisson.has_value()) return invalid(jf::join(s, r.youngs_gpa ? "poisson" : "youngs_gpa"), "is needed with the other");
  if (r.youngs_gpa) PMD_TRY(range(*r.youngs_gpa, 1, 1000, jf::join(s, "youngs_gpa"), "GPa"));
  if (r.poisson) PMD_TRY(range(*r.poisson, 0, 0.49, jf::join(s, "poisson"), ""));
  if (r.biaxial_modulus_gpa) PMD_TRY(range(*r.biaxial_modulus_gpa, 1, 2000, jf::join(s, "biaxial_modulus_gpa"), "GPa"));
  if (!r.material.empty()) {
    auto m = pmd::biaxial_modulus_pa(r.material);
    if (!m.ok()) return invalid(jf::join(s, "material"), m.error().reason);
  }
  PMD_TRY(range(r.substrate_thickness_um, 50, 20000, jf::join(s, "thickness_um"), "um"));
  PMD_TRY(range(r.film_thickness_nm, 0.1, 100000, jf::join(path, "film.thickness_nm"), "nm"));
  if (r.film_thickness_nm * 1e-3 >= r.substrate_thickness_um)
    return invalid(jf::join(path, "film.thickness_nm"), "must be thinner than the substrate");
  PMD_TRY(validate(r.quality, jf::join(path, "quality")));
  if (r.capture_only && !r.keep_raw_frames)
    return invalid(jf::join(path, "capture_only"), "keeps nothing but the raw frames: needs keep_raw_frames true");
  if (r.capture_only && r.kind != MeasurementKind::kSingle)
    return invalid(jf::join(path, "capture_only"), "a capture is a single measurement, not a " + std::string(to_string(r.kind)));
  if (r.dies) PMD_TRY(validate(*r.dies, r.wafer_diameter_mm, jf::join(path, "dies")));
  const std::string l = jf::join(path, "limits");
  for (const auto& [limit, key] : {std::pair{&r.die_stress_mpa, "die_stress_mpa"}, std::pair{&r.die_curvature_range_per_m, "die_curvature_range_per_m"},
                                   std::pair{&r.die_warp_um, "die_warp_um"}})
    if (!limit->empty() && !r.dies) return invalid(jf::join(l, key), "is a die limit: it needs a die grid (recipe.dies)");
  return Status::Ok();
}

namespace {

// recipe_from_json's sections that have more than a few keys; each names
// its fields under `p`.
Status read_limits(const json& l, const std::string& p, Recipe& r) {
  PMD_TRY(jf::check_known_fields(l, p, {"stress_mpa", "bow_um", "warp_um", "die_stress_mpa", "die_curvature_range_per_m", "die_warp_um"}));
  PMD_TRY_ASSIGN(r.stress_mpa, read_limit(l, "stress_mpa", p));
  PMD_TRY_ASSIGN(r.bow_um, read_limit(l, "bow_um", p));
  PMD_TRY_ASSIGN(r.warp_um, read_limit(l, "warp_um", p));
  PMD_TRY_ASSIGN(r.die_stress_mpa, read_limit(l, "die_stress_mpa", p));
  PMD_TRY_ASSIGN(r.die_curvature_range_per_m, read_limit(l, "die_curvature_range_per_m", p));
  PMD_TRY_ASSIGN(r.die_warp_um, read_limit(l, "die_warp_um", p));
  return Status::Ok();
}

// The die grid's edge exclusion defaults to the wafer's (read before).
Status read_dies(const json& d, const std::string& p, Recipe& r) {
  PMD_TRY(jf::check_known_fields(d, p, {"pitch_x_mm", "pitch_y_mm", "size_x_mm", "size_y_mm", "offset_x_mm", "offset_y_mm", "edge_exclusion_mm",
                             "min_valid_fraction"}));
  DieGrid g;
  g.edge_exclusion_mm = r.edge_exclusion_mm;
  PMD_TRY_ASSIGN(g.pitch_x_mm, jf::number(d, "pitch_x_mm", p));
  PMD_TRY_ASSIGN(g.pitch_y_mm, jf::number_or(d, "pitch_y_mm", p, g.pitch_x_mm));
  PMD_TRY_ASSIGN(g.size_x_mm, jf::number_or(d, "size_x_mm", p, 0.0));
  PMD_TRY_ASSIGN(g.size_y_mm, jf::number_or(d, "size_y_mm", p, 0.0));
  PMD_TRY_ASSIGN(g.offset_x_mm, jf::number_or(d, "offset_x_mm", p, 0.0));
  PMD_TRY_ASSIGN(g.offset_y_mm, jf::number_or(d, "offset_y_mm", p, 0.0));
  PMD_TRY_ASSIGN(g.edge_exclusion_mm, jf::number_or(d, "edge_exclusion_mm", p, g.edge_exclusion_mm));
  PMD_TRY_ASSIGN(g.min_valid_fraction, jf::number_or(d, "min_valid_fraction", p, g.min_valid_fraction));
  r.dies = g;
  return Status::Ok();
}

Status read_quality(const json& q, const std::string& p, QualityLimits& g) {
  PMD_TRY(jf::check_known_fields(q, p, {"min_valid_fraction", "max_order_error_fraction", "min_modulation", "max_screen_sigma_px",
                             "max_integration_residual_rad", "max_rc_change_um"}));
  PMD_TRY_ASSIGN(g.min_valid_fraction, jf::number_or(q, "min_valid_fraction", p, g.min_valid_fraction));
  PMD_TRY_ASSIGN(g.max_order_error_fraction, jf::number_or(q, "max_order_error_fraction", p, g.max_order_error_fraction));
  PMD_TRY_ASSIGN(g.min_modulation, jf::number_or(q, "min_modulation", p, g.min_modulation));
  PMD_TRY_ASSIGN(g.max_screen_sigma_px, jf::number_or(q, "max_screen_sigma_px", p, g.max_screen_sigma_px));
  PMD_TRY_ASSIGN(g.max_integration_residual_rad, jf::number_or(q, "max_integration_residual_rad", p, g.max_integration_residual_rad));
  PMD_TRY_ASSIGN(g.max_rc_change_um, jf::number_or(q, "max_rc_change_um", p, g.max_rc_change_um));
  return Status::Ok();
}

}  // namespace

Expected<Recipe> recipe_from_json(const json& j, const std::string& path) {
  PMD_TRY(jf::check_known_fields(j, path, {"name", "description", "wafer", "grid_mm", "analysis", "fringes", "camera", "substrate", "film", "kind", "limits", "quality",
                               "dies", "keep_raw_frames", "capture_only"}));
  Recipe r;
  PMD_TRY_ASSIGN(r.name, jf::string(j, "name", path));
  PMD_TRY_ASSIGN(r.description, jf::string_or(j, "description", path, ""));
  if (const json* w = jf::optional_member(j, "wafer")) {
    const std::string p = jf::join(path, "wafer");
    PMD_TRY(jf::check_known_fields(*w, p, {"diameter_mm", "edge_exclusion_mm"}));
    PMD_TRY_ASSIGN(r.wafer_diameter_mm, jf::number_or(*w, "diameter_mm", p, r.wafer_diameter_mm));
    PMD_TRY_ASSIGN(r.edge_exclusion_mm, jf::number_or(*w, "edge_exclusion_mm", p, r.edge_exclusion_mm));
  }
  PMD_TRY_ASSIGN(r.grid_mm, jf::number_or(j, "grid_mm", path, r.grid_mm));
  if (const json* a = jf::optional_member(j, "analysis")) {
    const std::string p = jf::join(path, "analysis");
    PMD_TRY(jf::check_known_fields(*a, p, {"resolution_mm", "stress_model"}));
    PMD_TRY_ASSIGN(r.resolution_mm, jf::number_or(*a, "resolution_mm", p, r.resolution_mm));
    PMD_TRY_ASSIGN(r.stress_model, jf::string_or(*a, "stress_model", p, r.stress_model));
  }
  if (const json* f = jf::optional_member(j, "fringes")) {
    const std::string p = jf::join(path, "fringes");
    PMD_TRY(jf::check_known_fields(*f, p, {"periods_u_px", "periods_v_px", "steps"}));
    if (jf::optional_member(*f, "periods_u_px")) {
      PMD_TRY_ASSIGN(r.periods_u_px, jf::number_list(*f, "periods_u_px", p, 1));
    }
    if (jf::optional_member(*f, "periods_v_px")) {
      PMD_TRY_ASSIGN(r.periods_v_px, jf::number_list(*f, "periods_v_px", p, 1));
    }
    PMD_TRY_ASSIGN(r.steps, jf::integer_or(*f, "steps", p, r.steps));
  }
  if (const json* c = jf::optional_member(j, "camera")) {
    const std::string p = jf::join(path, "camera");
    PMD_TRY(jf::check_known_fields(*c, p, {"exposure_us", "gain_db", "settle_ms"}));
    PMD_TRY_ASSIGN(r.exposure_us, jf::number_or(*c, "exposure_us", p, r.exposure_us));
    PMD_TRY_ASSIGN(r.gain_db, optional_number(*c, "gain_db", p));
    PMD_TRY_ASSIGN(r.settle_ms, jf::number_or(*c, "settle_ms", p, r.settle_ms));
  }
  PMD_TRY_ASSIGN(const json* sub, jf::member(j, "substrate", path));
  {
    const std::string p = jf::join(path, "substrate");
    PMD_TRY(jf::check_known_fields(*sub, p, {"material", "youngs_gpa", "poisson", "biaxial_modulus_gpa", "thickness_um"}));
    PMD_TRY_ASSIGN(r.material, jf::string_or(*sub, "material", p, ""));
    PMD_TRY_ASSIGN(r.youngs_gpa, optional_number(*sub, "youngs_gpa", p));
    PMD_TRY_ASSIGN(r.poisson, optional_number(*sub, "poisson", p));
    PMD_TRY_ASSIGN(r.biaxial_modulus_gpa, optional_number(*sub, "biaxial_modulus_gpa", p));
    PMD_TRY_ASSIGN(r.substrate_thickness_um, jf::number(*sub, "thickness_um", p));
  }
  PMD_TRY_ASSIGN(const json* film, jf::member(j, "film", path));
  {
    const std::string p = jf::join(path, "film");
    PMD_TRY(jf::check_known_fields(*film, p, {"thickness_nm"}));
    PMD_TRY_ASSIGN(r.film_thickness_nm, jf::number(*film, "thickness_nm", p));
  }
  PMD_TRY_ASSIGN(const std::string kind, jf::string_or(j, "kind", path, "single"));
  PMD_TRY_ASSIGN(r.kind, parse_kind(kind, jf::join(path, "kind")));
  if (const json* l = jf::optional_member(j, "limits")) PMD_TRY(read_limits(*l, jf::join(path, "limits"), r));
  if (const json* d = jf::optional_member(j, "dies")) PMD_TRY(read_dies(*d, jf::join(path, "dies"), r));
  if (const json* q = jf::optional_member(j, "quality")) PMD_TRY(read_quality(*q, jf::join(path, "quality"), r.quality));
  PMD_TRY_ASSIGN(r.keep_raw_frames, jf::boolean_or(j, "keep_raw_frames", path, false));
  PMD_TRY_ASSIGN(r.capture_only, jf::boolean_or(j, "capture_only", path, false));
  PMD_TRY(validate(r, path));
  return r;
}

json recipe_to_json(const Recipe& r) {
  json j;
  j["name"] = r.name;
  if (!r.description.empty()) j["description"] = r.description;
  j["wafer"] = {{"diameter_mm", r.wafer_diameter_mm}, {"edge_exclusion_mm", r.edge_exclusion_mm}};
  j["grid_mm"] = r.grid_mm;
  j["analysis"] = {{"resolution_mm", r.resolution_mm}, {"stress_model", r.stress_model}};
  j["fringes"] = {{"steps", r.steps}};
  if (!r.periods_u_px.empty()) j["fringes"]["periods_u_px"] = r.periods_u_px;
  if (!r.periods_v_px.empty()) j["fringes"]["periods_v_px"] = r.periods_v_px;
  j["camera"] = {{"exposure_us", r.exposure_us}, {"settle_ms", r.settle_ms}};
  if (r.gain_db) j["camera"]["gain_db"] = *r.gain_db;
  json s = {{"thickness_um", r.substrate_thickness_um}};
  if (!r.material.empty()) s["material"] = r.material;
  if (r.youngs_gpa) s["youngs_gpa"] = *r.youngs_gpa;
  if (r.poisson) s["poisson"] = *r.poisson;
  if (r.biaxial_modulus_gpa) s["biaxial_modulus_gpa"] = *r.biaxial_modulus_gpa;
  j["substrate"] = s;
  j["film"] = {{"thickness_nm", r.film_thickness_nm}};
  j["kind"] = to_string(r.kind);
  json l = json::object();
  if (!r.stress_mpa.empty()) l["stress_mpa"] = limit_json(r.stress_mpa);
  if (!r.bow_um.empty()) l["bow_um"] = limit_json(r.bow_um);
  if (!r.warp_um.empty()) l["warp_um"] = limit_json(r.warp_um);
  if (!r.die_stress_mpa.empty()) l["die_stress_mpa"] = limit_json(r.die_stress_mpa);
  if (!r.die_curvature_range_per_m.empty()) l["die_curvature_range_per_m"] = limit_json(r.die_curvature_range_per_m);
  if (!r.die_warp_um.empty()) l["die_warp_um"] = limit_json(r.die_warp_um);
  if (r.dies)
    j["dies"] = {{"pitch_x_mm", r.dies->pitch_x_mm},   {"pitch_y_mm", r.dies->pitch_y_mm},
                 {"size_x_mm", r.dies->size_x_mm},     {"size_y_mm", r.dies->size_y_mm},
                 {"offset_x_mm", r.dies->offset_x_mm}, {"offset_y_mm", r.dies->offset_y_mm},
                 {"edge_exclusion_mm", r.dies->edge_exclusion_mm}, {"min_valid_fraction", r.dies->min_valid_fraction}};
  if (!l.empty()) j["limits"] = l;
  j["quality"] = quality_limits_to_json(r.quality);
  j["keep_raw_frames"] = r.keep_raw_frames;
  if (r.capture_only) j["capture_only"] = true;  // absent otherwise: earlier recipes' JSON is unchanged
  return j;
}

Recipe default_sim_recipe(double diameter_mm) {
  Recipe r;
  r.name = diameter_mm <= 200 ? "sim-200" : "sim-300";
  r.description = "built-in recipe for the simulated tool's wafers";
  r.wafer_diameter_mm = diameter_mm;
  r.material = "si100";
  r.substrate_thickness_um = diameter_mm <= 200 ? 725 : 775;
  r.film_thickness_nm = 500;
  return r;
}

}  // namespace pmd::controller
