// pmd-lab decode DATASET --out DIR
// Writes u.tif v.tif modulation.tif sigma_u.tif sigma_v.tif (camera grid,
// float32, NaN where rejected), reject.png (RejectReason bits), pictures
// u.png v.png modulation.png, and summary.json.
#include <cstdio>
#include <filesystem>
#include <memory>

#include "dataset/dataset.hpp"
#include "dataset/files.hpp"
#include "dataset/images.hpp"
#include "pmd-lab/commands.hpp"
#include "pmd-lab/plot_files.hpp"

namespace pmd::lab {

namespace fs = std::filesystem;

namespace {

struct DecodeArgs {
  std::string dataset, out;
  double min_modulation = 0.02;
  int erode_px = pmd::DecodeOptions{}.erode_px;
  int extend_px = pmd::DecodeOptions{}.extend_px;
};

nlohmann::json stats_json(const DecodeStats& s) {
  return {{"pixels", s.pixels},         {"valid", s.valid},           {"low_modulation", s.low_modulation},
          {"clipped", s.clipped},       {"order_errors", s.order_errors}, {"eroded", s.eroded},
          {"extended", s.extended}};
}

Status write_pictures(const fs::path& dir, const DecodeResult& r) {
  HeatmapOptions o;
  o.title = "decoded screen coordinate u";
  o.unit = "screen px";
  PMD_TRY(write_image_heatmap_png(r.u, o, (dir / "u.png").string()));
  o.title = "decoded screen coordinate v";
  PMD_TRY(write_image_heatmap_png(r.v, o, (dir / "v.png").string()));
  o.title = "fringe modulation (smallest over all periods)";
  o.unit = "fraction of full scale";
  return write_image_heatmap_png(r.modulation, o, (dir / "modulation.png").string());
}

Status run(const DecodeArgs& a) {
  PMD_TRY_ASSIGN(Dataset ds, read_dataset(a.dataset));
  DecodeOptions opt;
  opt.min_modulation_fs = a.min_modulation;
  opt.erode_px = a.erode_px;
  opt.extend_px = a.extend_px;
  PMD_TRY_ASSIGN(const DecodeResult r, decode_dataset_frames(a.dataset, ds, opt));
  for (const std::string& w : r.warnings) std::fprintf(stderr, "pmd-lab: warning: %s\n", w.c_str());
  if (r.stats.valid == 0)
    return Error{ErrorCode::kDegenerate, a.dataset, "no pixel decoded (no fringes seen: check exposure and geometry)"};

  PMD_TRY(write_directory_atomic(a.out, [&](const fs::path& tmp) -> Status {
    PMD_TRY(write_tiff(tmp / "u.tif", r.u));
    PMD_TRY(write_tiff(tmp / "v.tif", r.v));
    PMD_TRY(write_tiff(tmp / "sigma_u.tif", r.sigma_u));
    PMD_TRY(write_tiff(tmp / "sigma_v.tif", r.sigma_v));
    PMD_TRY(write_tiff(tmp / "modulation.tif", r.modulation));
    Image<std::uint16_t> reject(r.reject.width, r.reject.height);
    for (std::size_t i = 0; i < reject.size(); ++i) reject.data[i] = r.reject.data[i];
    PMD_TRY(write_frame_png(tmp / "reject.png", reject, 8));
    PMD_TRY(write_pictures(tmp, r));
    nlohmann::json summary{
        {"format", "pmd-decode/1"},
        {"dataset", fs::absolute(a.dataset).string()},
        {"camera", {{"width", r.u.width}, {"height", r.u.height}}},
        {"screen", {{"width_px", ds.screen.width_px}, {"height_px", ds.screen.height_px}}},
        {"maps",
         {{"u", {{"file", "u.tif"}, {"unit", "screen px"}}},
          {"v", {{"file", "v.tif"}, {"unit", "screen px"}}},
          {"sigma_u", {{"file", "sigma_u.tif"}, {"unit", "screen px"}}},
          {"sigma_v", {{"file", "sigma_v.tif"}, {"unit", "screen px"}}},
          {"modulation", {{"file", "modulation.tif"}, {"unit", "fraction of full scale"}}},
          {"reject", {{"file", "reject.png"}, {"unit", "bits: 1 low modulation, 2 clipped, 4 order error, 8 eroded"}}}}},
        {"stats", stats_json(r.stats)},
        {"valid_fraction", static_cast<double>(r.stats.valid) / static_cast<double>(r.stats.pixels)},
        {"warnings", r.warnings},
        {"options", {{"min_modulation_fs", opt.min_modulation_fs}, {"erode_px", opt.erode_px}, {"extend_px", opt.extend_px},
                     {"max_order_residual", opt.max_order_residual}}}};
    return write_text_atomic(tmp / "summary.json", summary.dump(2) + "\n");
  }));
  std::printf("decoded %zu of %zu pixels; maps in %s (pictures: %s, %s)\n", r.stats.valid, r.stats.pixels,
              a.out.c_str(), (fs::path(a.out) / "u.png").c_str(), (fs::path(a.out) / "v.png").c_str());
  return Status::Ok();
}

}  // namespace

void add_decode(CLI::App& app, Command* run_out) {
  auto args = std::make_shared<DecodeArgs>();
  CLI::App* sub = app.add_subcommand("decode", "decode fringe frames to absolute screen coordinates per camera pixel");
  sub->add_option("DATASET", args->dataset, "dataset directory")->required();
  sub->add_option("--out", args->out, "output directory")->required();
  sub->add_option("--min-modulation", args->min_modulation, "minimum fringe modulation, fraction of full scale")
      ->check(CLI::Range(0.0, 1.0));
  sub->add_option("--erode-px", args->erode_px, "erode the valid mask by this many pixels")->check(CLI::Range(0, 50));
  sub->add_option("--extend-px", args->extend_px,
                  "give the inner eroded rings (at most erode-px - 1) coordinates fitted from the kept pixels; 0 = off")
      ->check(CLI::Range(0, 50));
  sub->callback([args, run_out] { *run_out = [args] { return run(*args); }; });
}

}  // namespace pmd::lab
