// pmd-lab stress --pre DIR --post DIR --out DIR --substrate-thickness-um T
//                --film-thickness-nm F
//                (--biaxial-modulus-gpa M | --youngs-gpa E --poisson NU | --material si100)
// Stoney stress from the curvature change between two results on one grid.
#include <cstdio>
#include <filesystem>
#include <memory>

#include "pmd-lab/plot_files.hpp"
#include "dataset/files.hpp"
#include "pipeline/result_io.hpp"
#include "pipeline/stress.hpp"
#include "metrology/analysis/maps.hpp"
#include "metrology/core/limits.hpp"
#include "pmd-lab/commands.hpp"

namespace pmd::lab {

namespace fs = std::filesystem;

namespace {

struct StressArgs {
  std::string pre, post, out, material;
  double substrate_um = 0, film_nm = 0;
  double biaxial_gpa = 0, youngs_gpa = 0, poisson = 0;
  bool has_biaxial = false, has_youngs = false, has_poisson = false;
  double center_radius_mm = StressSummaryOptions{}.center_radius_mm;
  double smoothing_mm = 0.0;
  std::string stress_model = "stoney";  // or "nonlocal" (docs/analysis.md "Non-uniform films")
};

Expected<double> modulus(const StressArgs& a) {
  const int given = int(a.has_biaxial) + int(a.has_youngs || a.has_poisson) + int(!a.material.empty());
  if (given != 1)
    return invalid("--biaxial-modulus-gpa", "give exactly one of --biaxial-modulus-gpa, --youngs-gpa with --poisson, --material");
  if (!a.material.empty()) {
    auto m = biaxial_modulus_pa(a.material);
    if (!m.ok()) return Error{m.error().code, "--material", m.error().reason};
    return m;
  }
  if (a.has_biaxial) {
    if (!(a.biaxial_gpa > 0)) return invalid("--biaxial-modulus-gpa", "must be > 0");
    return a.biaxial_gpa * 1e9;
  }
  if (!a.has_youngs) return invalid("--youngs-gpa", "needed with --poisson");
  if (!a.has_poisson) return invalid("--poisson", "needed with --youngs-gpa");
  auto m = biaxial_modulus_pa(a.youngs_gpa * 1e9, a.poisson);
  if (!m.ok()) {
    Error e = m.error();
    e.field = e.field == "poisson" ? "--poisson" : "--youngs-gpa";
    return e;
  }
  return m;
}

Status write_pictures(const fs::path& dir, const StressMaps& s, const StressSummary& sum, double diameter_mm) {
  HeatmapOptions o;
  o.wafer_diameter_mm = diameter_mm;
  o.unit = "MPa";
  o.scale = 1e-6;
  o.title = "film stress sigma_x (Stoney, from Kx)";
  PMD_TRY(write_heatmap_png(s.sigma_x, o, (dir / "stress_x.png").string()));
  o.title = "film stress sigma_y (Stoney, from Ky)";
  PMD_TRY(write_heatmap_png(s.sigma_y, o, (dir / "stress_y.png").string()));
  o.title = "film stress from mean curvature";
  PMD_TRY(write_heatmap_png(s.sigma_mean, o, (dir / "stress_mean.png").string()));
  if (!s.u.empty()) {
    // The uncertainty maps beside them (docs/analysis.md "Uncertainty").
    o.title = "1-sigma of sigma_x (pre and post)";
    PMD_TRY(write_heatmap_png(s.u.x, o, (dir / "stress_x_sigma.png").string()));
    o.title = "1-sigma of sigma_y (pre and post)";
    PMD_TRY(write_heatmap_png(s.u.y, o, (dir / "stress_y_sigma.png").string()));
  }
  ProfilePlotOptions p;
  p.title = "midline stress profiles (as a Toho FLX scan)";
  p.x_label = "position (mm)";
  p.y_label = "stress (MPa)";
  return write_profile_png({{"sigma_x along y = 0", sum.profile_x_mpa, false},
                            {"sigma_y along x = 0", sum.profile_y_mpa, true}},
                           p, (dir / "midline_profiles.png").string());
}

Status run(const StressArgs& a) {
  PMD_TRY_ASSIGN(double M, modulus(a));
  StoneyInputs in{M, a.substrate_um * 1e-3, a.film_nm * 1e-6};
  if (!(a.substrate_um > 0)) return invalid("--substrate-thickness-um", "must be > 0");
  if (!(a.film_nm > 0)) return invalid("--film-thickness-nm", "must be > 0");
  if (Status st = validate(in); !st.ok()) {
    Error e = st.error();
    if (e.field == "substrate_thickness") e.field = "--substrate-thickness-um";
    if (e.field == "film_thickness") e.field = "--film-thickness-nm";
    return e;
  }
  PMD_TRY_ASSIGN(StoredMeasurement pre, read_measurement(a.pre));
  PMD_TRY_ASSIGN(StoredMeasurement post, read_measurement(a.post));
  const double diameter = pre.summary.value("options", nlohmann::json::object()).value("diameter_mm", 0.0);
  std::optional<NonlocalOptions> nonlocal;
  if (a.stress_model == "nonlocal") {
    double nu = a.poisson;
    if (!a.has_poisson) {
      if (a.material.empty()) return invalid("--stress-model", "nonlocal needs the substrate's Poisson ratio: --youngs-gpa with --poisson, or --material");
      PMD_TRY_ASSIGN(nu, poisson_ratio(a.material));
    }
    if (!(diameter > 0)) return invalid("--stress-model", "nonlocal needs the wafer's diameter, which the pre's summary.json does not give (options.diameter_mm)");
    nonlocal = NonlocalOptions{};
    nonlocal->poisson = nu;
    nonlocal->wafer_radius_mm = 0.5 * diameter;
  } else if (a.stress_model != "stoney") {
    return invalid("--stress-model", "must be stoney or nonlocal, got \"" + a.stress_model + "\"");
  }
  auto step = stress_step(std::move(pre), std::move(post), in, a.smoothing_mm, a.center_radius_mm, a.post, nonlocal);
  if (!step.ok()) {
    Error e = step.error();
    if (e.field == "smoothing_mm") e.field = "--smoothing-mm";
    return e;
  }
  const StressSummary& sum = step->summary;
  nlohmann::json extra = stress_step_json(*step);
  extra["pre"] = fs::absolute(a.pre).string();
  extra["post"] = fs::absolute(a.post).string();
  extra["inputs"] = {{"biaxial_modulus_gpa", M * 1e-9},
                     {"substrate_thickness_um", a.substrate_um},
                     {"film_thickness_nm", a.film_nm},
                     {"center_radius_mm", a.center_radius_mm},
                     {"smoothing_mm", a.smoothing_mm}};
  for (const std::string& w : step->warnings) std::fprintf(stderr, "pmd-lab stress: warning: %s\n", w.c_str());
  PMD_TRY(write_directory_atomic(a.out, [&](const fs::path& tmp) -> Status {
    PMD_TRY(write_stress_files(tmp, step->grid, step->stress, step->height_change_mm, step->mean_curvature_change, sum, extra,
                               stress_step_maps(*step)));
    return write_pictures(tmp, step->stress, sum, diameter);
  }));
  std::printf("stress: centre sigma_x %.1f MPa, sigma_y %.1f MPa, mean %.1f MPa; result in %s\n",
              sum.stress_x_center_mpa, sum.stress_y_center_mpa, sum.stress_mean_mpa, a.out.c_str());
  if (step->nonlocal)
    std::printf("non-local model: centre %.1f MPa, mean %.1f MPa (stress_nonlocal.tif)\n", step->nonlocal_center_mpa, step->nonlocal_mean_mpa);
  return Status::Ok();
}

}  // namespace

void add_stress(CLI::App& app, Command* run_out) {
  auto a = std::make_shared<StressArgs>();
  CLI::App* sub = app.add_subcommand("stress", "Stoney film stress from a pre and a post measurement");
  sub->add_option("--pre", a->pre, "result directory before deposition")->required();
  sub->add_option("--post", a->post, "result directory after deposition")->required();
  sub->add_option("--out", a->out, "stress result directory")->required();
  sub->add_option("--substrate-thickness-um", a->substrate_um, "substrate thickness (um)")->required();
  sub->add_option("--film-thickness-nm", a->film_nm, "film thickness (nm)")->required();
  sub->add_option_function<double>("--biaxial-modulus-gpa", [a](double v) { a->biaxial_gpa = v; a->has_biaxial = true; },
                                   "substrate biaxial modulus E/(1-nu) (GPa)");
  sub->add_option_function<double>("--youngs-gpa", [a](double v) { a->youngs_gpa = v; a->has_youngs = true; },
                                   "substrate Young's modulus (GPa), with --poisson");
  sub->add_option_function<double>("--poisson", [a](double v) { a->poisson = v; a->has_poisson = true; },
                                   "substrate Poisson ratio, with --youngs-gpa");
  sub->add_option("--material", a->material, "substrate from the table: si100 | si111");
  sub->add_option("--center-radius-mm", a->center_radius_mm, "radius averaged for the centre value");
  sub->add_option("--stress-model", a->stress_model, "stoney (default) or nonlocal: a non-uniform film, beyond Stoney");
  sub->add_option("--smoothing-mm", a->smoothing_mm,
                  "box mean of +-this half width applied to the curvature before Stoney (0 = raw per node)");
  sub->callback([a, run_out] { *run_out = [a] { return run(*a); }; });
}

}  // namespace pmd::lab
