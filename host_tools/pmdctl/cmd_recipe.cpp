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

int cmd_recipe_list(const Globals& g) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto r = (*c)->list_recipes();
  if (!r) return report(g, r.error());
  if (g.json) {
    json a = json::array();
    for (const auto& s : *r)
      a.push_back({{"name", s.name()},
                   {"version", s.version()},
                   {"description", s.description()},
                   {"kind", pmd::to_string(s.kind())},
                   {"wafer_diameter_mm", s.wafer_diameter_mm()},
                   {"created_unix_ms", s.created_unix_ms()}});
    std::cout << json{{"ok", true}, {"recipes", a}}.dump(2) << "\n";
    return kOk;
  }
  for (const auto& s : *r)
    std::cout << s.name() << "  v" << s.version() << "  " << pmd::to_string(s.kind()) << "  " << fixed(s.wafer_diameter_mm(), 0)
              << " mm  " << time_text(s.created_unix_ms()) << (s.description().empty() ? "" : "  " + s.description()) << "\n";
  if (r->empty()) std::cout << "no recipes\n";
  return kOk;
}

int cmd_recipe_show(const Globals& g, const std::string& name, int version) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  std::optional<std::uint32_t> v;
  if (version > 0) v = static_cast<std::uint32_t>(version);
  auto r = (*c)->get_recipe(name, v);
  if (!r) return report(g, r.error());
  if (g.json) {
    std::cout << json{{"ok", true},
                      {"name", r->name()},
                      {"version", r->version()},
                      {"created_unix_ms", r->created_unix_ms()},
                      {"deleted", r->deleted()},
                      {"json", r->json()}}
                     .dump(2)
              << "\n";
    return kOk;
  }
  std::cout << "# " << r->name() << " v" << r->version() << ", " << time_text(r->created_unix_ms()) << (r->deleted() ? " (deleted)" : "")
            << "\n"
            << r->json() << (r->json().empty() || r->json().back() != '\n' ? "\n" : "");
  return kOk;
}

int cmd_recipe_put(const Globals& g, const std::string& file) {
  auto text = read_file(file);
  if (!text) return usage_error(g, text.error().message);
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto r = (*c)->put_recipe(*text);
  if (!r) return report(g, r.error(), file);
  if (g.json)
    std::cout << json{{"ok", true}, {"name", r->name()}, {"version", r->version()}, {"created", r->created()}}.dump(2) << "\n";
  else
    std::cout << "recipe " << r->name() << " v" << r->version() << (r->created() ? " stored" : " unchanged (identical to the latest version)")
              << "\n";
  return kOk;
}

int cmd_recipe_validate(const Globals& g, const std::string& file) {
  auto text = read_file(file);
  if (!text) return usage_error(g, text.error().message);
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto r = (*c)->validate_recipe(*text);
  if (!r) return report(g, r.error(), file);
  if (g.json) {
    json j = {{"ok", true}, {"valid", r->valid()}};
    if (r->valid())
      j["normalized_json"] = r->normalized_json();
    else
      j["error"] = to_json(r->error());
    std::cout << j.dump(2) << "\n";
  } else if (r->valid()) {
    std::cout << file << ": valid\n";
  } else {
    const auto& e = r->error();
    std::cout << file << ": not valid: " << e.field() << (e.field().empty() ? "" : ": ") << e.reason()
              << (e.action().empty() ? "" : " (" + e.action() + ")") << "\n";
  }
  return r->valid() ? kOk : kFailed;
}

int cmd_recipe_rm(const Globals& g, const std::string& name) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto r = (*c)->remove_recipe(name);
  if (!r) return report(g, r.error());
  if (g.json)
    std::cout << json{{"ok", true}, {"name", name}}.dump() << "\n";
  else
    std::cout << "recipe " << name << " deleted (its versions stay readable by number)\n";
  return kOk;
}


}  // namespace

void add_recipe_commands(CLI::App& app, const Globals& g, int* code) {
  struct Args {
    std::string name, file;
    int version = 0;
  };
  auto a = std::make_shared<Args>();
  auto* recipe = app.add_subcommand("recipe", "the stored recipes");
  recipe->require_subcommand(1);
  recipe->add_subcommand("list", "the latest version of each recipe")->callback([&g, code] { *code = cmd_recipe_list(g); });
  auto* show = recipe->add_subcommand("show", "one recipe's JSON");
  show->add_option("NAME", a->name, "recipe name")->required();
  show->add_option("--version", a->version, "a version (default: the latest)");
  show->callback([&g, code, a] { *code = cmd_recipe_show(g, a->name, a->version); });
  auto* put = recipe->add_subcommand("put", "store a new version of the recipe in FILE (engineer)");
  put->add_option("FILE", a->file, "recipe JSON (docs/recipes.md)")->required();
  put->callback([&g, code, a] { *code = cmd_recipe_put(g, a->file); });
  auto* validate = recipe->add_subcommand("validate", "check the recipe in FILE without storing it");
  validate->add_option("FILE", a->file, "recipe JSON")->required();
  validate->callback([&g, code, a] { *code = cmd_recipe_validate(g, a->file); });
  auto* rm = recipe->add_subcommand("rm", "delete a recipe name (engineer; its versions stay readable)");
  rm->add_option("NAME", a->name, "recipe name")->required();
  rm->callback([&g, code, a] { *code = cmd_recipe_rm(g, a->name); });
}

}  // namespace pmdctl
