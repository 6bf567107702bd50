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


namespace pmdctl {

namespace fs = std::filesystem;

namespace {

// Follows a started measurement to its end (measure --wait, reprocess --wait).
int follow(const Globals& g, pmd::Client& client, const pmd::v1::Measurement& started);


struct MeasureArgs {
  std::string recipe, wafer_id, lot, kind;
  unsigned slot = 0;
  bool wait = false;
};

// The start of `measure` and of each `study repeat` member; nothing when
// --kind is not a kind (the caller's usage error).
std::optional<pmd::StartOptions> start_options(const MeasureArgs& a) {
  pmd::StartOptions o;
  o.wafer_id = a.wafer_id;
  o.lot = a.lot;
  o.slot = a.slot;
  o.recipe = a.recipe;
  if (!a.kind.empty()) {
    auto k = pmd::kind_from_string(a.kind);
    if (!k) return std::nullopt;
    o.kind = *k;
  }
  return o;
}

int bad_kind(const Globals& g, const MeasureArgs& a) {
  return usage_error(g, "--kind must be single, pre or post, got \"" + a.kind + "\"");
}

int cmd_measure(const Globals& g, const MeasureArgs& a) {
  const auto started = start_options(a);
  if (!started) return bad_kind(g, a);
  const pmd::StartOptions& o = *started;
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto m = (*c)->start(o);
  if (!m) return report(g, m.error(), "start");
  if (!a.wait) {
    if (g.json)
      std::cout << json{{"ok", true}, {"measurement", to_json(*m)}}.dump(2) << "\n";
    else
      std::cout << "measurement " << m->id() << " started (" << m->wafer_id() << ", recipe " << m->recipe_name() << " v"
                << m->recipe_version() << ")\n";
    return kOk;
  }
  return follow(g, **c, *m);
}

// --wait: follows a started measurement to its end (a progress bar on a
// terminal), prints the final record; exit 1 if it failed.
int follow(const Globals& g, pmd::Client& client, const pmd::v1::Measurement& started) {
  const pmd::v1::Measurement* m = &started;
  auto* c = &client;
  const bool bar = !g.json && ::isatty(STDOUT_FILENO) != 0;
  if (!g.json && !bar) std::cout << "measurement " << m->id() << " started" << std::endl;
  std::string last_step;
  auto done = c->watch(m->id(), [&](const pmd::v1::MeasurementProgress& p) {
    if (g.json || p.ended()) return true;
    if (bar) {
      const int width = 30;
      const int filled = std::clamp(static_cast<int>(p.progress_percent() / 100.0 * width + 0.5), 0, width);
      std::printf("\r[%s%s] %3.0f %%  %-28.28s", std::string(static_cast<std::size_t>(filled), '#').c_str(),
                  std::string(static_cast<std::size_t>(width - filled), ' ').c_str(), p.progress_percent(), p.step().c_str());
      std::fflush(stdout);
    } else if (p.step() != last_step) {
      std::cout << fixed(p.progress_percent(), 0) << " % " << p.step() << std::endl;
    }
    if (!p.text().empty()) std::cerr << (bar ? "\n" : "") << "warning: " << p.text() << "\n";
    last_step = p.step();
    return true;
  });
  if (bar) std::printf("\n");
  if (!done) return report(g, done.error(), "watching measurement " + std::to_string(m->id()));
  const bool ok = done->state() == pmd::v1::MEASUREMENT_STATE_DONE;
  if (g.json)
    std::cout << json{{"ok", ok}, {"exit_code", ok ? kOk : kFailed}, {"measurement", to_json(*done)}}.dump(2) << "\n";
  else
    print_record(*done);
  if (!ok) {
    std::cerr << "pmdctl: measurement " << done->id() << " " << pmd::to_string(done->state()) << ": " << done->error_code() << " "
              << done->error_name() << ": " << done->error_message() << "\n";
    return kFailed;
  }
  return kOk;
}

// study repeat: the wafer measured `count` times with one recipe, the last
// measurement naming the earlier ones (StartRequest.study_of) so that the
// tool stores the study with it (docs/pmdctl.md "study").
int cmd_study_repeat(const Globals& g, const MeasureArgs& a, int count) {
  if (count < 2 || count > 50) return usage_error(g, "--count must be 2 .. 50 (a study's members), got " + std::to_string(count));
  auto started = start_options(a);
  if (!started) return bad_kind(g, a);
  pmd::StartOptions& o = *started;
  auto c = connect(g);
  if (!c) return report(g, c.error());
  std::vector<std::int64_t> ids;
  for (int k = 0; k < count; ++k) {
    if (k == count - 1) o.study_of = ids;
    auto m = (*c)->start(o);
    if (!m) return report(g, m.error(), "start of member " + std::to_string(k + 1) + " of " + std::to_string(count));
    auto done = (*c)->watch(m->id(), [](const pmd::v1::MeasurementProgress&) { return true; });
    if (!done) return report(g, done.error(), "watching measurement " + std::to_string(m->id()));
    if (done->state() != pmd::v1::MEASUREMENT_STATE_DONE) {
      std::cerr << "pmdctl: study member " << k + 1 << " of " << count << ", measurement " << done->id() << " "
                << pmd::to_string(done->state()) << ": " << done->error_code() << " " << done->error_name() << ": "
                << done->error_message() << "\n";
      if (g.json) std::cout << json{{"ok", false}, {"exit_code", kFailed}, {"members", ids}, {"measurement", to_json(*done)}}.dump(2) << "\n";
      return kFailed;
    }
    ids.push_back(done->id());
    if (!g.json) std::cout << "member " << k + 1 << "/" << count << ": measurement " << done->id() << " done" << std::endl;
  }
  auto s = (*c)->summary(ids.back());
  if (!s) return report(g, s.error(), "summary of measurement " + std::to_string(ids.back()));
  const json summary = json::parse(s->summary_json(), nullptr, false);
  const json study = summary.is_object() ? summary.value("study", json(nullptr)) : json(nullptr);
  if (g.json) {
    std::cout << json{{"ok", true}, {"study_id", ids.back()}, {"members", ids}, {"study", study}}.dump(2) << "\n";
    return kOk;
  }
  std::cout << "study of " << ids.size() << " measurements of " << a.wafer_id << ", stored with measurement " << ids.back()
            << " (maps *_std: pmdctl fetch " << ids.back() << " --map height_std --out height_std.png)\n";
  if (!study.is_object()) return kOk;
  auto num = [](const json& v) {
    if (!v.is_number()) return std::string("-");
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.4g", v.get<double>());
    return std::string(buf);
  };
  // Named, not temporaries: GCC 12 sees iterators of a temporary as uninitialized.
  const json metrics = study.value("metrics", json::object());
  const json maps = study.value("maps", json::object());
  std::cout << "  metric: mean, standard deviation\n";
  for (const auto& [name, m] : metrics.items())
    if (m.value("count", 0) > 0) std::cout << "    " << name << ": " << num(m["mean"]) << ", " << num(m["std"]) << "\n";
  std::cout << "  map: median scatter (1 sigma), median predicted sigma, their ratio\n";
  for (const auto& [name, m] : maps.items())
    std::cout << "    " << name << " [" << m.value("unit", std::string()) << "]: " << num(m["median_std"]) << ", "
              << num(m["median_predicted_sigma"]) << ", " << num(m["median_ratio"]) << "\n";
  return kOk;
}

struct ReprocessArgs {
  std::int64_t id = 0;
  std::string recipe;
  unsigned version = 0;  // 0: the latest
  bool wait = false;
};

int cmd_reprocess(const Globals& g, const ReprocessArgs& a) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto m = (*c)->reprocess(a.id, a.recipe, a.version > 0 ? std::optional<std::uint32_t>(a.version) : std::nullopt);
  if (!m) return report(g, m.error(), "reprocess " + std::to_string(a.id));
  if (!a.wait) {
    if (g.json)
      std::cout << json{{"ok", true}, {"measurement", to_json(*m)}}.dump(2) << "\n";
    else
      std::cout << "measurement " << m->id() << " reprocesses " << a.id << " (recipe " << m->recipe_name() << " v" << m->recipe_version()
                << ")\n";
    return kOk;
  }
  return follow(g, **c, *m);
}

// abort [ID]: the running measurement (or only ID, so that a late abort
// never hits the next wafer). Aborting when nothing runs is not an error:
// it says so.
int cmd_abort(const Globals& g, std::int64_t id) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto r = (*c)->abort(id);
  if (!r) return report(g, r.error(), id != 0 ? "abort " + std::to_string(id) : std::string("abort"));
  if (g.json) {
    std::cout << json{{"ok", true}, {"was_running", r->was_running()}, {"id", r->id()}}.dump(2) << "\n";
  } else if (r->was_running()) {
    std::cout << "measurement " << r->id() << " aborted: the hardware is left safe, the record ends aborted (601)\n";
  } else {
    std::cout << (id != 0 ? "measurement " + std::to_string(id) + " was not running" : std::string("nothing was running")) << "\n";
  }
  return kOk;
}

// reset: ERROR -> READY, once the cause is dealt with; no change otherwise.
int cmd_reset(const Globals& g) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto before = (*c)->status();
  if (!before) return report(g, before.error(), "status");
  auto r = (*c)->reset_error();
  if (!r) return report(g, r.error(), "reset");
  const bool was_error = before->state() == pmd::v1::TOOL_STATE_ERROR;
  if (g.json) {
    std::cout << json{{"ok", true}, {"was_error", was_error}, {"state", pmd::to_string(*r)}}.dump(2) << "\n";
  } else if (was_error) {
    std::cout << "reset: the tool was in error (" << before->last_error().code() << " " << before->last_error().name() << "), now "
              << pmd::to_string(*r) << "\n";
  } else {
    std::cout << "reset: the tool was not in error (" << pmd::to_string(before->state()) << "); nothing changed\n";
  }
  return kOk;
}

}  // namespace

void add_measure_commands(CLI::App& app, const Globals& g, int* code) {
  auto ma = std::make_shared<MeasureArgs>();
  auto* measure = app.add_subcommand("measure", "start a measurement (operator)");
  measure->add_option("--recipe", ma->recipe, "recipe name (empty: a simulated wafer's built-in recipe)");
  measure->add_option("--wafer-id", ma->wafer_id, "wafer id, 1 .. 32 printable ASCII")->required();
  measure->add_option("--lot", ma->lot, "lot, 0 .. 16 printable ASCII");
  measure->add_option("--slot", ma->slot, "slot 0 .. 255");
  measure->add_option("--kind", ma->kind, "single, pre or post (default: the recipe's)");
  measure->add_flag("--wait", ma->wait, "follow it until it ends (a progress bar on a terminal); exit 1 if it failed");
  measure->callback([&g, code, ma] { *code = cmd_measure(g, *ma); });

  auto* study = app.add_subcommand("study", "repeatability (gauge) studies (operator)");
  study->require_subcommand(1);
  auto sa = std::make_shared<MeasureArgs>();
  auto study_count = std::make_shared<int>(0);
  auto* repeat = study->add_subcommand("repeat", "measure one wafer --count times with one recipe; the tool stores the study with the last");
  repeat->add_option("--recipe", sa->recipe, "recipe name (empty: a simulated wafer's built-in recipe)");
  repeat->add_option("--wafer-id", sa->wafer_id, "wafer id, 1 .. 32 printable ASCII")->required();
  repeat->add_option("--count", *study_count, "measurements, 2 .. 50")->required();
  repeat->add_option("--lot", sa->lot, "lot, 0 .. 16 printable ASCII");
  repeat->add_option("--slot", sa->slot, "slot 0 .. 255");
  repeat->add_option("--kind", sa->kind, "single, pre or post (default: the recipe's); post: each pairs with the wafer's latest pre");
  repeat->callback([&g, code, sa, study_count] { *code = cmd_study_repeat(g, *sa, *study_count); });

  auto ra = std::make_shared<ReprocessArgs>();
  auto* reprocess = app.add_subcommand("reprocess", "process a stored measurement's raw frames again into a new measurement (operator)");
  reprocess->add_option("ID", ra->id, "measurement id (its recipe kept raw frames)")->required();
  reprocess->add_option("--recipe", ra->recipe, "recipe name (default: the one it was measured with)");
  reprocess->add_option("--version", ra->version, "recipe version (default: the latest)")->check(CLI::PositiveNumber);
  reprocess->add_flag("--wait", ra->wait, "follow it until it ends; exit 1 if it failed");
  reprocess->callback([&g, code, ra] { *code = cmd_reprocess(g, *ra); });

  auto abort_id = std::make_shared<std::int64_t>(0);
  auto* abort = app.add_subcommand("abort", "abort the running measurement, or only ID (operator); the hardware is left safe");
  abort->add_option("ID", *abort_id, "only this measurement (a late abort never hits the next wafer)")->check(CLI::PositiveNumber);
  abort->callback([&g, code, abort_id] { *code = cmd_abort(g, *abort_id); });
  app.add_subcommand("reset", "bring the tool from ERROR back to READY once the cause is dealt with (operator)")
      ->callback([&g, code] { *code = cmd_reset(g); });
}

}  // namespace pmdctl
