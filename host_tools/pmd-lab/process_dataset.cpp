#include "pmd-lab/process_dataset.hpp"

#include <chrono>
#include <cstdio>

#include "pmd-lab/plot_files.hpp"
#include "dataset/calibration_file.hpp"
#include "pipeline/result_io.hpp"

namespace pmd::lab {

namespace fs = std::filesystem;

void add_process_options(CLI::App* sub, ProcessArgs& a) {
  sub->add_option("--grid-mm", a.grid_mm, "grid spacing (mm)");
  sub->add_option("--diameter-mm", a.diameter_mm, "reconstruction diameter (default: the dataset's wafer)");
  sub->add_option("--edge-exclusion-mm", a.edge_exclusion_mm, "edge exclusion for bow, warp and radius");
  sub->add_option("--integrator", a.integrator, "slih | sli | hfli | tfli");
  sub->add_option("--iterations", a.iterations, "RC rounds");
  sub->add_option("--max-calibration-age-days", a.max_calibration_age_days,
                  "refuse a calibration older than this (0: no limit)");
  sub->add_option("--curvature-window", a.curvature_window, "nodes per side of the local slope fit (odd)");
  sub->add_option("--resolution-mm", a.resolution_mm,
                  "the curvature estimator's support in mm (docs/analysis.md \"Resolution\"), instead of --curvature-window; "
                  "the recipe key analysis.resolution_mm");
}

Expected<ProcessedDataset> process_dataset(const ProcessArgs& a) {
  PMD_TRY_ASSIGN(Integrator method, parse_integrator(a.integrator));
  ProcessedDataset p;
  PMD_TRY_ASSIGN(p.dataset, read_dataset(a.dataset));
  Dataset& ds = p.dataset;
  if (!a.calibration.empty()) {
    // Camera and screen come from the calibration file; an invalid, stale
    // or mismatched one is refused before any work is done.
    PMD_TRY_ASSIGN(CalibrationFile cal, read_calibration_file(a.calibration));
    CalibrationPolicy policy;
    if (a.max_calibration_age_days > 0) policy.max_age_days = a.max_calibration_age_days;
    PMD_TRY(check_calibration(cal, a.calibration, policy));
    PMD_TRY(check_calibration_matches(cal, a.calibration, ds, a.dataset));
    apply_calibration(cal, ds);
    p.options.screen_pose_sigma = {cal.screen_rotation_std_deg, cal.screen_translation_std_mm};
  }
  if (a.drop_sag) ds.screen.sag.reset();
  ProcessOptions& o = p.options;
  o.diameter_mm = a.diameter_mm > 0 ? a.diameter_mm : ds.wafer->diameter_mm;
  o.grid_mm = a.grid_mm;
  o.edge_exclusion_mm = a.edge_exclusion_mm;
  o.iterations = a.iterations;
  o.integrator = method;
  o.seed_x_mm = ds.wafer->seed_x_mm;
  o.seed_y_mm = ds.wafer->seed_y_mm;
  o.seed_z_mm = ds.wafer->nominal_z_mm;
  o.curvature.window = a.curvature_window;
  if (a.resolution_mm != 0) {
    PMD_TRY_ASSIGN(o.curvature.window, curvature_window_for(a.resolution_mm, o.grid_mm, o.diameter_mm / 2, "--resolution-mm"));
  }
  PMD_TRY(validate(o));  // before reading the frames, the slow part
  // The frames are read and decoded together, a group of phase steps at a
  // time; a decode error is about what dataset.json says of the frames:
  // named in that file.
  const auto t0 = std::chrono::steady_clock::now();
  DatasetDecodeStep failed = DatasetDecodeStep::kFrames;
  auto decoded = require_decoded_pixels(decode_dataset_frames(a.dataset, ds, o.decode, failed));
  if (!decoded.ok()) {
    Error e = decoded.error();
    if (failed == DatasetDecodeStep::kFrames) e.field = (fs::path(a.dataset) / "dataset.json").string() + ": " + e.field;
    return e;
  }
  const double decode_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  PMD_TRY_ASSIGN(p.result, process_decoded(*decoded, ds.camera, ds.screen, o));
  p.result.decode_s = decode_s;
  for (const std::string& w : p.result.warnings) std::fprintf(stderr, "pmd-lab: warning: %s\n", w.c_str());
  p.provenance = nlohmann::json{
      {"dataset", fs::absolute(a.dataset).string()},
      {"calibration", a.calibration.empty() ? nlohmann::json(nullptr) : nlohmann::json(fs::absolute(a.calibration).string())},
      {"options", processing_options_json(o, ds.screen.sag.has_value())}};
  return p;
}

Status write_process_pictures(const fs::path& dir, const MeasurementResult& m, double diameter_mm) {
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

}  // namespace pmd::lab
