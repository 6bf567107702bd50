// pmdctl config get|set: pmdd's config file through the API (docs/config.md
// "Changing it through the API"): read as stored or as running, replaced
// whole (or only checked), with the keys in effect now and at the next
// start said.
#include "pmdctl/common.hpp"

#include <iostream>
#include <string>

namespace pmdctl {

namespace {

int cmd_config_get(const Globals& g, bool effective) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto r = (*c)->get_config();
  if (!r) return report(g, r.error());
  const std::string& text = effective ? r->effective_json() : r->json();
  if (g.json) {
    json parsed = json::parse(text, nullptr, false);
    std::cout << json{{"ok", true}, {"revision", r->revision()}, {"effective", effective}, {"config", parsed}}.dump(2) << "\n";
  } else {
    std::cout << text << (text.empty() || text.back() != '\n' ? "\n" : "");
  }
  return kOk;
}

int cmd_config_set(const Globals& g, const std::string& file, const std::string& revision, bool validate_only) {
  auto text = read_file(file);
  if (!text) return usage_error(g, text.error().message);
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto r = (*c)->set_config(*text, revision, validate_only);
  if (!r) return report(g, r.error(), file);
  const std::vector<std::string> now(r->applied().begin(), r->applied().end());
  const std::vector<std::string> later(r->restart_required().begin(), r->restart_required().end());
  if (g.json) {
    std::cout << json{{"ok", true}, {"validate_only", validate_only}, {"revision", r->revision()}, {"applied", now}, {"restart_required", later}}
                     .dump(2)
              << "\n";
    return kOk;
  }
  auto list = [](const std::vector<std::string>& keys) {
    std::string s;
    for (const auto& k : keys) s += (s.empty() ? "" : ", ") + k;
    return s.empty() ? std::string("-") : s;
  };
  std::cout << file << (validate_only ? ": valid (nothing written)" : ": written, revision " + r->revision()) << "\n"
            << (validate_only ? "would take effect now: " : "in effect now: ") << list(now) << "\n"
            << "at pmdd's next start: " << list(later) << "\n";
  return kOk;
}

}  // namespace

void add_config_commands(CLI::App& app, const Globals& g, int* code) {
  struct Args {
    std::string file, revision;
    bool effective = false, validate_only = false;
  };
  auto a = std::make_shared<Args>();
  auto* config = app.add_subcommand("config", "pmdd's config file (engineer: get; admin: set)");
  config->require_subcommand(1);
  auto* get = config->add_subcommand("get", "the config as stored, or as pmdd runs it (--effective)");
  get->add_flag("--effective", a->effective, "the running config: as pmdd started, with what a set applied at once");
  get->callback([&g, code, a] { *code = cmd_config_get(g, a->effective); });
  auto* set = config->add_subcommand("set", "replace the config with FILE (admin); says which keys take effect now and which at the next start");
  set->add_option("FILE", a->file, "config JSON (docs/config.md)")->required();
  set->add_option("--revision", a->revision, "only if the stored config still has this revision (config get --json shows it)");
  set->add_flag("--validate", a->validate_only, "check only, write nothing");
  set->callback([&g, code, a] { *code = cmd_config_set(g, a->file, a->revision, a->validate_only); });
}

}  // namespace pmdctl
