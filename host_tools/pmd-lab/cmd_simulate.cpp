// pmd-lab simulate SCENE.json --out DATASET
// Renders the scene's fringe sequence with the optical forward model and
// writes a dataset directory in the shared format, truth included.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>

#include "dataset/dataset.hpp"
#include "pmd-lab/commands.hpp"
#include "sim/render.hpp"
#include "sim/scene.hpp"

namespace pmd::lab {

namespace fs = std::filesystem;

namespace {

struct SimulateArgs {
  std::string scene, out;
  int threads = 2;
};

Status run(const SimulateArgs& a) {
  PMD_TRY_ASSIGN(sim::Scene scene, sim::scene_from_file(a.scene));
  for (const std::string& w : period_rule_warnings(scene.sequence))
    std::fprintf(stderr, "pmd-lab: warning: %s\n", w.c_str());
  const auto t0 = std::chrono::steady_clock::now();
  PMD_TRY_ASSIGN(sim::RenderedSequence seq, sim::render(scene, a.threads));
  const double render_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  Dataset ds;
  ds.camera = scene.camera;
  ds.bit_depth = scene.render.bit_depth;
  ds.screen = scene.screen;
  // The known height at the seed point is what a real tool knows from its
  // support pins; the simulator knows it exactly.
  ds.wafer = WaferInfo{scene.wafer.diameter_mm, scene.surface->height(0.0, 0.0), 0.0, 0.0};
  for (const FringeFrame& f : seq.frames) ds.frames.push_back({f, frame_file_name(f)});
  ds.truth = sim::truth_to_json(scene);
  PMD_TRY(write_dataset(a.out, ds, seq.images));
  std::printf("rendered %zu frames %dx%d in %.2f s; dataset in %s\n", seq.images.size(), scene.camera.width,
              scene.camera.height, render_s, a.out.c_str());
  return Status::Ok();
}

}  // namespace

void add_simulate(CLI::App& app, Command* run_out) {
  auto args = std::make_shared<SimulateArgs>();
  CLI::App* sub = app.add_subcommand("simulate", "render a scene's fringe frames into a dataset directory");
  sub->add_option("SCENE", args->scene, "scene JSON (docs/simulator.md)")->required();
  sub->add_option("--out", args->out, "dataset directory to write")->required();
  sub->add_option("--threads", args->threads, "render threads")->check(CLI::Range(1, 64));
  sub->callback([args, run_out] { *run_out = [args] { return run(*args); }; });
}

}  // namespace pmd::lab
