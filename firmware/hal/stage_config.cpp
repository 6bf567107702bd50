#include "hal/stage_config.hpp"

#include <thread>

#include <nlohmann/json.hpp>

#include "json/json_fields.hpp"

namespace pmd::hal {
namespace {

Expected<std::vector<IoLine>> parse_lines(const nlohmann::json& stage, const std::string& key, const std::string& path,
                                          bool numeric_only, bool outputs) {
  std::vector<IoLine> lines;
  const nlohmann::json* obj = jf::optional_member(stage, key);
  const std::string field = jf::join(path, key);
  if (obj == nullptr) return lines;
  if (!obj->is_object()) return invalid(field, "must be an object of name: {\"line\": ...}");
  if (obj->size() > static_cast<std::size_t>(kMaxIoLines))
    return invalid(field, "has " + std::to_string(obj->size()) + " lines, at most " + std::to_string(kMaxIoLines));
  for (const auto& [name, spec] : obj->items()) {
    IoLine l;
    l.name = name;
    l.field = jf::join(field, name);
    if (!spec.is_object()) return invalid(l.field, "must be an object with a \"line\"");
    PMD_TRY_ASSIGN(const nlohmann::json* line, jf::member(spec, "line", l.field));
    if (line->is_number_integer()) {
      const auto v = line->get<long long>();
      if (v < 0 || v > 65535) return invalid(jf::join(l.field, "line"), "must be 0 .. 65535, got " + std::to_string(v));
      l.line_offset = static_cast<int>(v);
    } else if (line->is_string() && !numeric_only) {
      l.line_name = line->get<std::string>();
      if (l.line_name.empty()) return invalid(jf::join(l.field, "line"), "is empty");
    } else {
      return invalid(jf::join(l.field, "line"), numeric_only ? "must be an address number" : "must be a line name or offset");
    }
    PMD_TRY_ASSIGN(l.active_low, jf::boolean_or(spec, "active_low", l.field, false));
    if (outputs) {
      PMD_TRY_ASSIGN(l.safe, jf::boolean_or(spec, "safe", l.field, false));
    } else {
      PMD_TRY_ASSIGN(const int ms, jf::integer_or(spec, "debounce_ms", l.field, 0));
      if (ms < 0 || std::chrono::milliseconds(ms) > kMaxDebounce)
        return invalid(jf::join(l.field, "debounce_ms"), "must be 0 .. " + std::to_string(kMaxDebounce.count()) + ", got " + std::to_string(ms));
      l.debounce = std::chrono::milliseconds(ms);
    }
    for (const auto& known : spec.items())
      if (known.key() != "line" && known.key() != "active_low" && known.key() != (outputs ? "safe" : "debounce_ms"))
        return invalid(jf::join(l.field, known.key()), "unknown field");
    lines.push_back(std::move(l));
  }
  return lines;
}

}  // namespace

std::string IoLine::line_text() const { return line_offset >= 0 ? std::to_string(line_offset) : line_name; }

const IoLine* IoMap::output(std::string_view name) const {
  for (const auto& l : outputs)
    if (l.name == name) return &l;
  return nullptr;
}

const IoLine* IoMap::input(std::string_view name) const {
  for (const auto& l : inputs)
    if (l.name == name) return &l;
  return nullptr;
}

Expected<IoMap> parse_io_map(const nlohmann::json& stage, const std::string& path, bool numeric_only) {
  IoMap map;
  PMD_TRY_ASSIGN(map.outputs, parse_lines(stage, "outputs", path, numeric_only, true));
  PMD_TRY_ASSIGN(map.inputs, parse_lines(stage, "inputs", path, numeric_only, false));
  return map;
}

Expected<bool> debounced_level(const RawRead& read, std::chrono::milliseconds debounce, std::chrono::milliseconds poll,
                               std::chrono::steady_clock::time_point deadline, const std::string& field) {
  PMD_TRY_ASSIGN(bool level, read());
  if (debounce.count() == 0) return level;
  auto since = std::chrono::steady_clock::now();
  for (;;) {
    const auto now = std::chrono::steady_clock::now();
    if (now - since >= debounce) return level;
    if (now >= deadline) return Error{ErrorCode::kTimeout, field, "did not hold a level for " + std::to_string(debounce.count()) + " ms (bouncing)"};
    std::this_thread::sleep_for(poll);
    PMD_TRY_ASSIGN(const bool v, read());
    if (v != level) {
      level = v;
      since = std::chrono::steady_clock::now();
    }
  }
}

Status wait_level(const RawRead& read, bool level, std::chrono::milliseconds debounce, std::chrono::milliseconds poll,
                  std::chrono::milliseconds timeout, const std::string& field) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    auto v = debounced_level(read, debounce, poll, deadline, field);
    if (!v.ok() && v.error().code != ErrorCode::kTimeout) return v.error();
    if (v.ok() && *v == level) return Status::Ok();
    if (std::chrono::steady_clock::now() >= deadline)
      return Error{ErrorCode::kTimeout, field, std::string("did not become ") + (level ? "active" : "inactive") + " within " +
                                                   std::to_string(timeout.count()) + " ms"};
    std::this_thread::sleep_for(poll);
  }
}

}  // namespace pmd::hal
