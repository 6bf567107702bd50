// pmd-lab process DATASET --out DIR [--grid-mm G] [--diameter-mm D]
//                 [--integrator slih|sli|hfli|tfli] [--iterations N] [--calibration F]
// Decode, RC reconstruction, curvature and shape metrics; writes a result
// directory (maps, summary.json, pictures).
#include <cstdio>
#include <memory>

#include "dataset/files.hpp"
#include "pipeline/result_io.hpp"
#include "pmd-lab/commands.hpp"
#include "pmd-lab/process_dataset.hpp"

namespace pmd::lab {

namespace fs = std::filesystem;

namespace {

struct Args {
  ProcessArgs process;
  std::string out;
};

Status run(const Args& a) {
  PMD_TRY_ASSIGN(ProcessedDataset p, process_dataset(a.process));
  const MeasurementResult& m = p.result;
  PMD_TRY(write_directory_atomic(a.out, [&](const fs::path& tmp) -> Status {
    PMD_TRY(write_measurement_files(tmp, m, p.provenance));
    return write_process_pictures(tmp, m, p.options.diameter_mm);
  }));
  std::printf("bow %.2f um, warp %.2f um, radius %.2f m, %zu RC rounds, %.1f %% valid; result in %s\n",
              m.shape.bow_um, m.shape.warp_um, m.shape.radius_m, m.rounds.size(), 100.0 * m.valid_fraction,
              a.out.c_str());
  return Status::Ok();
}

}  // namespace

void add_process(CLI::App& app, Command* run_out) {
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("process", "decode and reconstruct a wafer: height, slopes, curvature, bow, warp");
  sub->add_option("DATASET", args->process.dataset, "dataset directory")->required();
  sub->add_option("--out", args->out, "result directory")->required();
  sub->add_option("--calibration", args->process.calibration,
                  "calibration.json: camera and screen from it, not the dataset");
  add_process_options(sub, args->process);
  sub->callback([args, run_out] { *run_out = [args] { return run(*args); }; });
}

}  // namespace pmd::lab
