// pmd-lab process DATASET --out DIR [--grid-mm G] [--diameter-mm D]
//                 [--integrator slih|sli|hfli|tfli] [--iterations N]
// Decode, RC reconstruction, curvature and shape metrics; writes a result
// directory (maps, summary.json, pictures).
#include <cstdio>
#include <filesystem>
#include <memory>

#include "common/plot.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/dataset.hpp"
#include "dataset/files.hpp"
#include "dataset/result_io.hpp"
#include "pipeline/measure.hpp"
#include "pmd-lab/commands.hpp"

namespace pmd::lab {

namespace fs = std::filesystem;

namespace {

struct ProcessArgs {
  std::string dataset, out, integrator = "slih", calibration;
  double max_calibration_age_days = 0;  // 0: no limit
  double grid_mm = 0.5, diameter_mm = 0.0, edge_exclusion_mm = 3.0;
  int iterations = 4;
  int curvature_window = 5;
};

Status write_pictures(const fs::path& dir, const MeasurementResult& m, double diameter_mm) {
  HeatmapOptions o;
  o.wafer_diameter_mm = diameter_mm;
  o.title = "height";
  o.unit = "um";
  o.scale = 1000.0;
  PMD_TRY(write_heatmap_png(m.height, o, (dir / "height.png").string()));
  o.unit = "1/m";
  o.title = "mean curvature H";
  PMD_TRY(write_heatmap_png(m.curvature.mean, o, (dir / "mean_curvature.png").string()));
  o.title = "curvature Kx = L/E";
  PMD_TRY(write_heatmap_png(m.curvature.kx, o, (dir / "curvature_x.png").string()));
  o.title = "curvature Ky = N/G";
  return write_heatmap_png(m.curvature.ky, o, (dir / "curvature_y.png").string());
}

Status run(const ProcessArgs& a) {
  PMD_TRY_ASSIGN(Integrator method, parse_integrator(a.integrator));
  PMD_TRY_ASSIGN(Dataset ds, read_dataset(a.dataset));
  if (!a.calibration.empty()) {
    // Camera and screen come from the calibration file; an invalid, stale
    // or mismatched one is refused before any work is done.
    PMD_TRY_ASSIGN(CalibrationFile cal, read_calibration_file(a.calibration));
    CalibrationPolicy policy;
    if (a.max_calibration_age_days > 0) policy.max_age_days = a.max_calibration_age_days;
    PMD_TRY(check_calibration(cal, a.calibration, policy));
    PMD_TRY(check_calibration_matches(cal, a.calibration, ds, a.dataset));
    apply_calibration(cal, ds);
  }
  ProcessOptions o;
  o.diameter_mm = a.diameter_mm > 0 ? a.diameter_mm : ds.wafer->diameter_mm;
  o.grid_mm = a.grid_mm;
  o.edge_exclusion_mm = a.edge_exclusion_mm;
  o.iterations = a.iterations;
  o.integrator = method;
  o.seed_x_mm = ds.wafer->seed_x_mm;
  o.seed_y_mm = ds.wafer->seed_y_mm;
  o.seed_z_mm = ds.wafer->nominal_z_mm;
  o.curvature.window = a.curvature_window;
  PMD_TRY(validate(o));  // before reading the frames, the slow part
  PMD_TRY_ASSIGN(std::vector<Image<std::uint16_t>> images, load_frames(a.dataset, ds));
  const auto frames = captured_frames(ds, images);
  auto m = process_frames(frames, ds.bit_depth, ds.camera, ds.screen, o);
  if (!m.ok()) {
    Error e = m.error();
    if (e.field.rfind("frames", 0) == 0) e.field = (fs::path(a.dataset) / "dataset.json").string() + ": " + e.field;
    return e;
  }
  for (const std::string& w : m->warnings) std::fprintf(stderr, "pmd-lab: warning: %s\n", w.c_str());
  const nlohmann::json extra{
      {"dataset", fs::absolute(a.dataset).string()},
      {"calibration", a.calibration.empty() ? nlohmann::json(nullptr) : nlohmann::json(fs::absolute(a.calibration).string())},
      {"options",
       {{"grid_mm", o.grid_mm}, {"diameter_mm", o.diameter_mm}, {"edge_exclusion_mm", o.edge_exclusion_mm},
        {"integrator", to_string(o.integrator)}, {"iterations", o.iterations},
        {"curvature_window", o.curvature.window},
        {"seed_mm", {o.seed_x_mm, o.seed_y_mm, o.seed_z_mm}}}}};
  PMD_TRY(write_directory_atomic(a.out, [&](const fs::path& tmp) -> Status {
    PMD_TRY(write_measurement_files(tmp, *m, extra));
    return write_pictures(tmp, *m, o.diameter_mm);
  }));
  std::printf("bow %.2f um, warp %.2f um, radius %.2f m, %zu RC rounds, %.1f %% valid; result in %s\n",
              m->shape.bow_um, m->shape.warp_um, m->shape.radius_m, m->rounds.size(), 100.0 * m->valid_fraction,
              a.out.c_str());
  return Status::Ok();
}

}  // namespace

void add_process(CLI::App& app, Command* run_out) {
  auto args = std::make_shared<ProcessArgs>();
  CLI::App* sub = app.add_subcommand("process", "decode and reconstruct a wafer: height, slopes, curvature, bow, warp");
  sub->add_option("DATASET", args->dataset, "dataset directory")->required();
  sub->add_option("--out", args->out, "result directory")->required();
  sub->add_option("--grid-mm", args->grid_mm, "grid spacing (mm)");
  sub->add_option("--diameter-mm", args->diameter_mm, "reconstruction diameter (default: the dataset's wafer)");
  sub->add_option("--edge-exclusion-mm", args->edge_exclusion_mm, "edge exclusion for bow, warp and radius");
  sub->add_option("--integrator", args->integrator, "slih | sli | hfli | tfli");
  sub->add_option("--iterations", args->iterations, "RC rounds");
  sub->add_option("--calibration", args->calibration, "calibration.json: camera and screen from it, not the dataset");
  sub->add_option("--max-calibration-age-days", args->max_calibration_age_days,
                  "refuse a calibration older than this (0: no limit)");
  sub->add_option("--curvature-window", args->curvature_window, "nodes per side of the local slope fit (odd)");
  sub->callback([args, run_out] { *run_out = [args] { return run(*args); }; });
}

}  // namespace pmd::lab
