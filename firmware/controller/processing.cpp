#include "controller/processing.hpp"

#include <cmath>
#include <cstdio>

#include "json/json_fields.hpp"
#include "metrology/analysis/maps.hpp"
#include "pipeline/quality.hpp"
#include "pipeline/result_io.hpp"

namespace pmd::controller {

bool within(const Limit& l, double v) { return (!l.min || v >= *l.min) && (!l.max || v <= *l.max); }

std::optional<double> finite_or_none(double v) { return std::isfinite(v) ? std::optional<double>(v) : std::nullopt; }

ProcessOptions process_options(const Recipe& r) {
  ProcessOptions o;
  o.diameter_mm = r.wafer_diameter_mm;
  o.grid_mm = r.grid_mm;
  o.edge_exclusion_mm = r.edge_exclusion_mm;
  // validate(recipe) checked it; a recipe read otherwise fails validate(o).
  const auto window = curvature_window_for(r.resolution_mm, r.grid_mm, r.wafer_diameter_mm / 2, "recipe.analysis.resolution_mm");
  o.curvature.window = window.ok() ? *window : 0;
  return o;
}

// A post forms its stress only with a pre that passes the post recipe's
// quality limits, as stored in the pre's summary (a pre older than a
// figure is judged on the figures it has).
// And its curvature has the post's resolution: a stress is a difference
// of two curvatures, both of one estimator.
std::optional<FaultError> pre_pairing_refusal(const nlohmann::json& pre_summary, std::int64_t pre_id, const Recipe& post) {
  const QualityReport q = judge_quality(quality_figures_from_summary(pre_summary), post.quality, true);
  if (!q.passed())
    return fault(Fault::kPreQualityFailed, Error{ErrorCode::kInvalidArgument, "pre " + std::to_string(pre_id) + " quality", q.failures()});
  // On another grid the stress step refuses the pair by its grid, the
  // first difference.
  const nlohmann::json* options = jf::optional_member(pre_summary, "options");
  const nlohmann::json* window = options != nullptr ? jf::optional_member(*options, "curvature_window") : nullptr;
  const nlohmann::json* grid = options != nullptr ? jf::optional_member(*options, "grid_mm") : nullptr;
  const bool same_grid = grid != nullptr && grid->is_number() && grid->get<double>() == post.grid_mm;
  const int want = process_options(post).curvature.window;
  if (same_grid && window != nullptr && window->is_number_integer() && window->get<int>() != want) {
    char buf[240];
    std::snprintf(buf, sizeof buf, "the post's %g mm (%d nodes) differs from its pre %lld's (%d nodes): measure the pre with the same resolution",
                  curvature_support_mm(want, post.grid_mm), want, static_cast<long long>(pre_id), window->get<int>());
    return fault(Fault::kRecipeInvalid, invalid("recipe.analysis.resolution_mm", buf));
  }
  return std::nullopt;
}


std::variant<PostStress, FaultError> post_stress(const std::filesystem::path& pre_dir, std::int64_t pre_id, std::int64_t id,
                                                 const Recipe& r, const ProcessOptions& o, const MeasurementResult& m) {
  auto pre = read_measurement(pre_dir);
  if (!pre.ok()) return fault(Fault::kNoPreMeasurement, pre.error());
  if (auto e = pre_pairing_refusal(pre->summary, pre_id, r)) return std::move(*e);
  // The post's own calibration term, as its summary.json will hold it.
  nlohmann::json post_summary = nlohmann::json::object();
  if (!m.calibration_terms.empty()) post_summary["uncertainty"] = {{"calibration", calibration_uncertainty_json(m.calibration_terms)}};
  StoredMeasurement post{m.grid, m.height, m.curvature, post_summary};
  auto M = r.biaxial_modulus_pa();
  if (!M.ok()) return fault(Fault::kRecipeInvalid, M.error());
  const StoneyInputs in{*M, r.substrate_thickness_um * 1e-3, r.film_thickness_nm * 1e-6};
  const double radius = StressSummaryOptions{}.center_radius_mm;
  std::optional<NonlocalOptions> nonlocal;
  if (r.stress_model == "nonlocal") {
    auto nu = r.poisson_ratio();
    if (!nu.ok()) return fault(Fault::kRecipeInvalid, invalid("recipe.analysis.stress_model", nu.error().reason));
    nonlocal = NonlocalOptions{};
    nonlocal->poisson = *nu;
    nonlocal->wafer_radius_mm = 0.5 * r.wafer_diameter_mm;
  }
  auto st = stress_step(std::move(*pre), std::move(post), in, 0.0, radius, "measurement " + std::to_string(id), nonlocal);
  if (!st.ok()) return fault(Fault::kReconstructionFailed, st.error());
  PostStress out{std::move(*st), {}, {}, {}, {}};
  out.extra = stress_step_json(out.step);
  out.extra["pre_id"] = pre_id;
  out.extra["post_id"] = id;
  out.extra["inputs"] = {{"biaxial_modulus_gpa", *M * 1e-9}, {"substrate_thickness_um", r.substrate_thickness_um},
                         {"film_thickness_nm", r.film_thickness_nm}, {"center_radius_mm", radius}, {"smoothing_mm", 0.0},
                         {"resolution_mm", curvature_support_mm(o.curvature.window, o.grid_mm)}};
  out.mean_mpa = finite_or_none(out.step.summary.stress_mean_mpa);
  out.x_center_mpa = finite_or_none(out.step.summary.stress_x_center_mpa);
  out.y_center_mpa = finite_or_none(out.step.summary.stress_y_center_mpa);
  if (out.step.nonlocal) {
    // The recipe's model is what the record reports and judges; the
    // non-local film stress is equibiaxial, so both centre values are its.
    out.mean_mpa = finite_or_none(out.step.nonlocal_mean_mpa);
    out.x_center_mpa = out.y_center_mpa = finite_or_none(out.step.nonlocal_center_mpa);
  }
  return out;
}

std::variant<JudgedMeasurement, FaultError> judge_measurement(const Recipe& r, const MeasurementRecord& values, const PostStress* stress) {
  JudgedMeasurement out;
  bool judged = false, pass = true;
  auto judge = [&](const Limit& l, const std::optional<double>& v) {
    if (l.empty() || !v) return;
    judged = true;
    pass = pass && within(l, *v);
  };
  judge(r.stress_mpa, values.stress_mean_mpa);
  judge(r.bow_um, values.bow_um);
  judge(r.warp_um, values.warp_um);
  if (stress && r.dies) {
    const StressStep& s = stress->step;
    auto d = die_results(*r.dies, r.wafer_diameter_mm, s.nonlocal ? s.nonlocal->sigma : s.stress.sigma_mean, s.mean_curvature_change,
                         s.height_change_mm);
    if (!d.ok()) return fault(Fault::kRecipeInvalid, d.error());
    out.dies = std::move(*d);
    const bool die_limits = !r.die_stress_mpa.empty() || !r.die_curvature_range_per_m.empty() || !r.die_warp_um.empty();
    std::size_t passed = 0, failed = 0, no_data = 0;
    for (const DieResult& die : out.dies) {
      std::string v = "none";
      if (!die.enough_data) {
        v = "no_data";
        ++no_data;
      } else if (die_limits) {
        bool ok = true;
        auto check = [&](const Limit& l, double value) {
          if (!l.empty()) ok = ok && std::isfinite(value) && within(l, value);
        };
        check(r.die_stress_mpa, die.stress_mean_mpa);
        check(r.die_curvature_range_per_m, die.curvature_range_per_m);
        check(r.die_warp_um, die.warp_um);
        v = ok ? "pass" : "fail";
        ++(ok ? passed : failed);
      }
      out.verdicts.push_back(v);
    }
    if (die_limits) {
      judged = true;
      pass = pass && failed == 0;
    }
    out.dies_json = {{"count", out.dies.size()}, {"passed", passed}, {"failed", failed}, {"no_data", no_data},
                     {"table", die_table_json(out.dies, out.verdicts)}, {"file", "stress/dies.csv"}};
  }
  out.judgement = judged ? (pass ? Judgement::kPass : Judgement::kFail) : Judgement::kNone;
  return out;
}

}  // namespace pmd::controller
