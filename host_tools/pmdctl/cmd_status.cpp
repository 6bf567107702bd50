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

int cmd_status(const Globals& g) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  const auto& info = (*c)->cached_info();
  auto s = (*c)->status();
  if (!s) return report(g, s.error());
  if (g.json) {
    json caps = json::array();
    for (const auto& x : info.capabilities()) caps.push_back(x);
    json backends = json::object();
    for (const auto& [k, v] : info.backends()) backends[k] = v;
    json j = {{"ok", true},
              {"target", (*c)->target()},
              {"role", (*c)->role()},
              {"info",
               {{"product", info.product()},
                {"daemon_version", info.daemon_version()},
                {"build_revision", info.build_revision()},
                {"api_major", info.api_major()},
                {"api_minor", info.api_minor()},
                {"capabilities", caps},
                {"tool_id", info.tool_id()},
                {"hostname", info.hostname()},
                {"simulated", info.simulated()},
                {"backends", backends},
                {"active_calibration_id", info.active_calibration_id()}}},
              {"status",
               {{"state", pmd::to_string(s->state())},
                {"last_error", to_json(s->last_error())},
                {"current_measurement_id", s->current_measurement_id()},
                {"progress_percent", s->progress_percent()},
                {"step", s->step()},
                {"results_since_start", s->results_since_start()},
                {"last_result_id", s->last_result_id()},
                {"calibration_valid", s->calibration_valid()},
                {"calibration_problem", s->calibration_problem()},
                {"time_unix_ms", s->time_unix_ms()}}}};
    std::cout << j.dump(2) << "\n";
    return kOk;
  }
  std::cout << info.product() << " " << info.daemon_version() << " (API " << info.api_major() << "." << info.api_minor() << ") at "
            << (*c)->target() << ", tool " << info.tool_id() << (info.simulated() ? " (simulated)" : "") << "\n"
            << "state: " << pmd::to_string(s->state());
  const bool busy = s->state() == pmd::v1::TOOL_STATE_LOADING || s->state() == pmd::v1::TOOL_STATE_CAPTURING ||
                    s->state() == pmd::v1::TOOL_STATE_PROCESSING || s->state() == pmd::v1::TOOL_STATE_ABORTING;
  if (busy && s->current_measurement_id() != 0)
    std::cout << "  measurement " << s->current_measurement_id() << " " << fixed(s->progress_percent(), 0) << " % " << s->step();
  std::cout << "\n";
  if (s->last_error().code() != 0)
    std::cout << "last fault: " << s->last_error().code() << " " << s->last_error().name() << ": " << s->last_error().reason()
              << (s->last_error().action().empty() ? "" : " (" + s->last_error().action() + ")") << "\n";
  std::cout << "results since start: " << s->results_since_start() << ", last " << s->last_result_id() << "\n"
            << "calibration: " << (info.active_calibration_id().empty() ? "none" : info.active_calibration_id())
            << (s->calibration_valid() ? "" : "  NOT VALID: " + s->calibration_problem()) << "\n";
  return kOk;
}

int cmd_watch(const Globals& g, int count) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  int seen = 0;
  auto r = (*c)->watch_events([&](const pmd::v1::Event& e) {
    if (g.json) {
      std::cout << json{{"type", pmd::to_string(e.type())},
                        {"sequence", e.sequence()},
                        {"time_unix_ms", e.time_unix_ms()},
                        {"state", pmd::to_string(e.state())},
                        {"measurement_id", e.measurement_id()},
                        {"progress_percent", e.progress_percent()},
                        {"step", e.step()},
                        {"text", e.text()},
                        {"fault", to_json(e.fault())},
                        {"lost", e.lost()}}
                       .dump()
                << std::endl;
    } else {
      std::cout << time_text(e.time_unix_ms()) << "  " << pmd::to_string(e.type()) << "  " << pmd::to_string(e.state());
      if (e.measurement_id() != 0) std::cout << "  measurement " << e.measurement_id();
      if (e.type() == pmd::v1::EVENT_TYPE_PROGRESS) std::cout << "  " << fixed(e.progress_percent(), 0) << " % " << e.step();
      if (!e.text().empty()) std::cout << "  " << e.text();
      if (e.fault().code() != 0) std::cout << "  fault " << e.fault().code() << " " << e.fault().name() << ": " << e.fault().reason();
      if (e.type() == pmd::v1::EVENT_TYPE_LOST) std::cout << "  " << e.lost() << " events lost";
      std::cout << std::endl;
    }
    return count <= 0 || ++seen < count;
  });
  if (!r) return report(g, r.error());
  return kOk;
}


}  // namespace

void add_status_commands(CLI::App& app, const Globals& g, int* code) {
  app.add_subcommand("status", "the daemon and the tool's state")->callback([&g, code] { *code = cmd_status(g); });
  auto count = std::make_shared<int>(0);
  auto* watch = app.add_subcommand("watch", "print the tool's events as they happen (Ctrl-C ends)");
  watch->add_option("--count", *count, "stop after this many events");
  watch->callback([&g, code, count] { *code = cmd_watch(g, *count); });
}

}  // namespace pmdctl
