// pmd-lab calibrate verify DATASET --calibration F --radius-mm R --out DIR
//     [--max-radius-error-pct P] [--max-pv-um V] [--max-rms-um S] [--no-sag]
//     [the reconstruction options of process]
//
// Step 5 of docs/calibration.md: reconstruct a reference
// sphere of known radius with the calibration and judge it. Writes the
// whole measurement (as process does) plus verification.json and the
// residual map to the fitted sphere; prints the verdict. Exit 0 when every
// tolerance is met, 3 when the measurement is valid but out of tolerance
// (the result directory is written either way), 2 / 1 as for every command.
#include <chrono>
#include <cstdio>
#include <memory>

#include "pmd-lab/plot_files.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/files.hpp"
#include "dataset/images.hpp"
#include "pipeline/result_io.hpp"
#include "metrology/analysis/verification.hpp"
#include "pmd-lab/commands.hpp"
#include "pmd-lab/process_dataset.hpp"

namespace pmd::lab {

namespace fs = std::filesystem;

namespace {

struct VerifyArgs {
  ProcessArgs process;
  std::string out;
  double radius_mm = 0;
  SphereTolerance tolerance;
};

Status run(VerifyArgs a) {
  // The tolerances and the radius are checked before the slow part.
  if (Status s = validate_sphere_reference(a.radius_mm, a.tolerance); !s) {
    Error e = s.error();  // name the option the user typed
    e.field = e.field == "nominal_radius_mm" ? "--radius-mm" : "--" + e.field;
    for (char& c : e.field) c = c == '_' ? '-' : c;
    return e;
  }
  PMD_TRY_ASSIGN(const std::string cal_sha, sha256_file(a.process.calibration));
  PMD_TRY_ASSIGN(ProcessedDataset p, process_dataset(a.process));
  a.process.diameter_mm = p.options.diameter_mm;
  const MeasurementResult& m = p.result;
  PMD_TRY_ASSIGN(SphereVerification v,
                 verify_reference_sphere(apply_edge_exclusion(m.height, p.options.diameter_mm, p.options.edge_exclusion_mm),
                                         a.radius_mm, a.tolerance));
  VerificationInputs in;
  in.calibration_file = fs::absolute(a.process.calibration).string();
  in.calibration_sha256 = cal_sha;
  in.screen_sag_compensation = !a.process.drop_sag;
  in.radius_mm = a.radius_mm;
  in.diameter_mm = a.process.diameter_mm;
  in.edge_exclusion_mm = a.process.edge_exclusion_mm;
  in.tolerance = a.tolerance;
  in.date = iso8601_utc(std::chrono::system_clock::now());
  in.picture = true;
  PMD_TRY(write_directory_atomic(a.out, [&](const fs::path& tmp) -> Status {
    PMD_TRY(write_verification_result(tmp, m, p.provenance, in, v));
    PMD_TRY(write_process_pictures(tmp, m, p.options.diameter_mm));
    HeatmapOptions o;
    o.wafer_diameter_mm = p.options.diameter_mm;
    char title[160];
    std::snprintf(title, sizeof title, "residual to the best-fit sphere (R = %.3f mm)%s", v.fit.radius_mm,
                  a.process.drop_sag ? ", sag compensation off" : "");
    o.title = title;
    o.unit = "um";
    o.scale = 1000.0;
    o.symmetric = true;
    return write_heatmap_png(v.residual_mm, o, (tmp / "sphere_residual.png").string());
  }));
  std::printf("reference sphere: radius %.3f mm for %.3f mm (%+.4f %%), residual PV %.4f um, RMS %.4f um over %zu "
              "nodes%s; result in %s\n",
              v.fit.radius_mm, a.radius_mm, v.radius_error_pct, v.pv_um, v.rms_um, v.fit.samples,
              a.process.drop_sag ? " (sag compensation off)" : "", a.out.c_str());
  if (v.passed()) {
    std::printf("PASS\n");
    return Status::Ok();
  }
  std::string why;
  for (const std::string& f : v.failures) why += (why.empty() ? "" : "; ") + f;
  return Error{ErrorCode::kOutOfTolerance, a.out + "/verification.json", why};
}

}  // namespace

void add_calibrate_verify(CLI::App* calibrate, Command* run_out) {
  auto a = std::make_shared<VerifyArgs>();
  CLI::App* sub = calibrate->add_subcommand(
      "verify", "measure a reference sphere with a calibration and judge radius and residual (step 5)");
  sub->add_option("DATASET", a->process.dataset, "dataset of the reference sphere on the pins")->required();
  sub->add_option("--calibration", a->process.calibration, "calibration.json to verify")->required();
  sub->add_option("--radius-mm", a->radius_mm, "nominal radius of curvature; > 0 concave (centre above), < 0 convex")
      ->required();
  sub->add_option("--out", a->out, "result directory")->required();
  sub->add_option("--max-radius-error-pct", a->tolerance.max_radius_error_pct, "tolerance on |R - nominal| / |nominal|");
  sub->add_option("--max-pv-um", a->tolerance.max_pv_um, "tolerance on the residual peak-to-valley");
  sub->add_option("--max-rms-um", a->tolerance.max_rms_um, "tolerance on the residual RMS");
  sub->add_flag("--no-sag", a->process.drop_sag, "reconstruct without the calibration's screen sag (comparison)");
  add_process_options(sub, a->process);
  sub->callback([a, run_out] { *run_out = [a] { return run(*a); }; });
}

}  // namespace pmd::lab
