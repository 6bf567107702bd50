#include "pmdctl/common.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <span>
#include <sstream>
#include <string>

#include "common/plot.hpp"

namespace pmdctl {

namespace fs = std::filesystem;

namespace {

struct ListArgs {
  std::string wafer_id, lot, kind, state, recipe;
  std::size_t limit = 0;
};

int cmd_results_list(const Globals& g, const ListArgs& a) {
  pmd::v1::MeasurementFilter f;
  if (!a.wafer_id.empty()) f.set_wafer_id(a.wafer_id);
  if (!a.lot.empty()) f.set_lot(a.lot);
  if (!a.recipe.empty()) f.set_recipe_name(a.recipe);
  if (!a.kind.empty()) {
    auto k = pmd::kind_from_string(a.kind);
    if (!k) return usage_error(g, "--kind must be single, pre or post, got \"" + a.kind + "\"");
    f.set_kind(*k);
  }
  if (!a.state.empty()) {
    pmd::v1::MeasurementState s{};
    std::string upper = "MEASUREMENT_STATE_";
    for (char ch : a.state) upper += static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
    if (!pmd::v1::MeasurementState_Parse(upper, &s) || s == pmd::v1::MEASUREMENT_STATE_UNSPECIFIED)
      return usage_error(g, "--state must be running, done, failed, aborted or purged, got \"" + a.state + "\"");
    f.set_state(s);
  }
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto r = (*c)->list(f, a.limit);
  if (!r) return report(g, r.error());
  if (g.json) {
    json arr = json::array();
    for (const auto& m : *r) arr.push_back(to_json(m));
    std::cout << json{{"ok", true}, {"measurements", arr}}.dump(2) << "\n";
    return kOk;
  }
  std::printf("%6s  %-20s  %-6s  %-8s  %-19s  %12s  %10s\n", "id", "wafer", "kind", "state", "started", "stress MPa", "bow um");
  for (const auto& m : *r)
    std::printf("%6lld  %-20s  %-6s  %-8s  %-19s  %12s  %10s\n", static_cast<long long>(m.id()), m.wafer_id().c_str(),
                pmd::to_string(m.kind()).c_str(), pmd::to_string(m.state()).c_str(), time_text(m.started_unix_ms()).c_str(),
                m.has_stress_mean_mpa() ? fixed(m.stress_mean_mpa(), 2).c_str() : "-",
                m.has_bow_um() ? fixed(m.bow_um(), 3).c_str() : "-");
  return kOk;
}

int cmd_results_show(const Globals& g, std::int64_t id) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto s = (*c)->summary(id);
  if (!s) return report(g, s.error());
  if (g.json) {
    json maps = json::array();
    for (const auto& m : s->maps())
      maps.push_back({{"name", m.name()}, {"unit", m.unit()}, {"grid", grid_json(m.grid())}, {"tiff_bytes", m.tiff_bytes()},
                      {"tiff_crc32c", m.tiff_crc32c()}});
    json frames = json::array();
    for (const auto& f : s->frames()) frames.push_back({{"name", f.name()}, {"bytes", f.bytes()}});
    json summary = nullptr;
    if (!s->summary_json().empty()) summary = json::parse(s->summary_json(), nullptr, false);
    std::cout << json{{"ok", true}, {"measurement", to_json(s->measurement())}, {"maps", maps}, {"frames", frames}, {"summary", summary}}
                     .dump(2)
              << "\n";
    return kOk;
  }
  print_record(s->measurement());
  if (s->maps_size() > 0) {
    const auto& g0 = s->maps(0).grid();
    std::cout << "  maps (" << g0.nx() << " x " << g0.ny() << " at " << g0.dx_mm() << " mm):";
    for (const auto& m : s->maps()) std::cout << " " << m.name() << " [" << m.unit() << "]";
    std::cout << "\n";
  }
  if (s->frames_size() > 0) std::cout << "  raw frames: " << s->frames_size() << "\n";
  // The quality figures and the resolution (docs/recipes.md "Quality gates").
  const json summary = s->summary_json().empty() ? json(nullptr) : json::parse(s->summary_json(), nullptr, false);
  if (summary.is_object() && summary.contains("quality") && summary["quality"].is_object()) {
    const json& q = summary["quality"];
    const json f = q.value("figures", json::object());
    auto num = [&](const char* key) {
      const json v = f.value(key, json(nullptr));
      if (!v.is_number()) return std::string("-");
      char buf[32];
      std::snprintf(buf, sizeof buf, "%.3g", v.get<double>());
      return std::string(buf);
    };
    std::cout << "  quality " << (q.value("passed", false) ? "passed" : "not passed") << ": valid " << num("valid_fraction")
              << ", order errors " << num("order_error_fraction") << ", modulation " << num("modulation_median") << ", screen sigma "
              << num("screen_sigma_median_px") << " px, integration residual " << num("integration_residual_rad")
              << " rad, last RC change " << num("rc_last_change_um") << " um\n";
  }
  // The uncertainty maps' medians (docs/analysis.md "Uncertainty").
  auto sigma_line = [&](const char* block, std::initializer_list<std::pair<const char*, const char*>> keys) {
    if (!summary.is_object() || !summary.contains(block) || !summary[block].is_object()) return std::string();
    const json med = summary[block].value("median", json::object());
    std::string out;
    for (const auto& [key, unit] : keys) {
      const json v = med.value(key, json(nullptr));
      if (!v.is_number()) continue;
      char buf[96];
      std::snprintf(buf, sizeof buf, "%s%s %.3g %s", out.empty() ? "" : ", ", key, v.get<double>(), unit);
      out += buf;
    }
    return out;
  };
  const std::string shape_sigma = sigma_line("uncertainty", {{"height_sigma", "um"}, {"curvature_x_sigma", "1/m"}, {"curvature_y_sigma", "1/m"}});
  const std::string stress_sigma = sigma_line("stress_uncertainty", {{"stress_x_sigma", "MPa"}, {"stress_y_sigma", "MPa"}, {"stress_mean_sigma", "MPa"}});
  if (!shape_sigma.empty() || !stress_sigma.empty())
    std::cout << "  uncertainty (1 sigma, median over the map): " << shape_sigma << (shape_sigma.empty() || stress_sigma.empty() ? "" : ", ")
              << stress_sigma << "\n";
  if (summary.is_object() && summary.contains("dies") && summary["dies"].is_object()) {
    const json& d = summary["dies"];
    std::cout << "  dies " << d.value("count", 0) << ": passed " << d.value("passed", 0) << ", failed " << d.value("failed", 0)
              << ", no data " << d.value("no_data", 0) << " (the table: results show --json, or " << d.value("file", std::string("stress/dies.csv"))
              << " in the result)\n";
  }
  if (summary.is_object() && summary.contains("options") && summary["options"].is_object() && summary["options"].contains("resolution_mm") &&
      summary["options"]["resolution_mm"].is_number())
    std::cout << "  resolution " << summary["options"]["resolution_mm"].get<double>() << " mm\n";
  return kOk;
}

int cmd_fetch(const Globals& g, std::int64_t id, const std::string& map, const std::string& out) {
  std::string ext = fs::path(out).extension().string();
  for (char& ch : ext) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  if (ext != ".tif" && ext != ".tiff" && ext != ".csv" && ext != ".png")
    return usage_error(g, "--out must end in .tif (the stored TIFF), .csv (x_mm,y_mm,value) or .png (a heatmap), got \"" + out + "\"");
  auto c = connect(g);
  if (!c) return report(g, c.error());
  std::uint64_t size = 0;
  std::string unit;
  if (ext == ".tif" || ext == ".tiff") {
    auto b = (*c)->fetch_map_bytes(id, map);
    if (!b) return report(g, b.error(), "map \"" + map + "\" of measurement " + std::to_string(id));
    if (int rc = write_output(g, out, *b); rc != kOk) return rc;
    size = b->size();
  } else {
    auto m = (*c)->fetch_map(id, map);
    if (!m) return report(g, m.error(), "map \"" + map + "\" of measurement " + std::to_string(id));
    unit = m->unit;
    const pmd::MapGrid& gr = m->grid;
    if (ext == ".csv") {
      std::string text = "x_mm,y_mm,value\n";
      text.reserve(gr.size() * 24);
      char line[96];
      for (std::uint32_t j = 0; j < gr.ny; ++j)
        for (std::uint32_t i = 0; i < gr.nx; ++i) {
          const float v = m->values[std::size_t{j} * gr.nx + i];
          const double x = gr.x0_mm + i * gr.dx_mm, y = gr.y0_mm + j * gr.dy_mm;
          // No data: an empty value, which spreadsheets read as blank.
          if (std::isfinite(v))
            std::snprintf(line, sizeof line, "%.6g,%.6g,%.9g\n", x, y, static_cast<double>(v));
          else
            std::snprintf(line, sizeof line, "%.6g,%.6g,\n", x, y);
          text += line;
        }
      if (int rc = write_output(g, out, text); rc != kOk) return rc;
      size = text.size();
    } else {
      const pmd::MapSamples<float> samples{gr.x0_mm, gr.y0_mm, gr.dx_mm, gr.dy_mm, static_cast<int>(gr.nx), static_cast<int>(gr.ny),
                                           std::span<const float>(m->values)};
      pmd::HeatmapOptions o;
      o.title = map + " of measurement " + std::to_string(id);
      o.unit = m->unit;
      // A centred grid is the wafer's (the RC grid covers the disc).
      const double span = (gr.nx > 0 ? gr.nx - 1 : 0) * gr.dx_mm;
      if (std::abs(gr.x0_mm + span / 2) < 1e-6 * std::max(1.0, span)) o.wafer_diameter_mm = span;
      auto png = pmd::heatmap_png(samples, o);
      if (!png.ok()) {
        std::cerr << "pmdctl: " << png.error().message() << "\n";
        return kFailed;
      }
      const std::string bytes(png->begin(), png->end());
      if (int rc = write_output(g, out, bytes); rc != kOk) return rc;
      size = bytes.size();
    }
  }
  if (g.json)
    std::cout << json{{"ok", true}, {"id", id}, {"map", map}, {"out", out}, {"bytes", size}, {"unit", unit}}.dump() << "\n";
  else
    std::cout << "map " << map << " of measurement " << id << " -> " << out << " (" << size << " bytes)\n";
  return kOk;
}


}  // namespace

void add_results_commands(CLI::App& app, const Globals& g, int* code) {
  auto* results = app.add_subcommand("results", "stored measurements");
  results->require_subcommand(1);
  auto la = std::make_shared<ListArgs>();
  auto* rlist = results->add_subcommand("list", "records, newest first");
  rlist->add_option("--wafer-id", la->wafer_id, "only this wafer");
  rlist->add_option("--lot", la->lot, "only this lot");
  rlist->add_option("--kind", la->kind, "single, pre or post");
  rlist->add_option("--state", la->state, "running, done, failed, aborted or purged");
  rlist->add_option("--recipe", la->recipe, "only this recipe name");
  rlist->add_option("--limit", la->limit, "at most this many (default all)");
  rlist->callback([&g, code, la] { *code = cmd_results_list(g, *la); });
  struct FetchArgs {
    std::int64_t id = 0;
    std::string map, out;
  };
  auto fa = std::make_shared<FetchArgs>();
  auto* rshow = results->add_subcommand("show", "one record and what its result holds");
  rshow->add_option("ID", fa->id, "measurement id")->required();
  rshow->callback([&g, code, fa] { *code = cmd_results_show(g, fa->id); });

  auto* fetch = app.add_subcommand("fetch", "save one map of a result");
  fetch->add_option("ID", fa->id, "measurement id")->required();
  fetch->add_option("--map", fa->map, "map name (results show ID lists them)")->required();
  fetch->add_option("--out", fa->out, "FILE.tif (the stored float32 TIFF), FILE.csv (x_mm,y_mm,value) or FILE.png (a heatmap)")->required();
  fetch->callback([&g, code, fa] { *code = cmd_fetch(g, fa->id, fa->map, fa->out); });
}

}  // namespace pmdctl
