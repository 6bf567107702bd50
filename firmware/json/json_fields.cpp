#include "json/json_fields.hpp"

#include <algorithm>
#include <cmath>
#include <string_view>

#include <fstream>
#include <sstream>
#include "metrology/core/limits.hpp"

namespace pmd {

Expected<std::string> read_text(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) return Error{ErrorCode::kNotFound, path.string(), "no such file"};
  if (std::filesystem::is_directory(path, ec)) return Error{ErrorCode::kInvalidArgument, path.string(), "is a directory, not a file"};
  // One read of the file's size: the API server sends frames and maps
  // through here, and a stream copy costs more than the read itself.
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return Error{ErrorCode::kIo, path.string(), "cannot open for reading"};
  const std::streamoff size = in.tellg();
  if (size < 0) return Error{ErrorCode::kIo, path.string(), "cannot tell its size"};
  std::string text(static_cast<std::size_t>(size), '\0');
  in.seekg(0);
  if (!in.read(text.data(), size)) return Error{ErrorCode::kIo, path.string(), "read failed"};
  return text;
}

}  // namespace pmd

namespace pmd::jf {

namespace {

// Deepest nesting of arrays and objects, counted outside strings; stops
// counting once past `limit`. Cheaper than parsing, and done first so that
// a hostile document never reaches the parser's recursion.
int nesting_depth(std::string_view text, int limit) {
  int depth = 0, deepest = 0;
  bool in_string = false, escaped = false;
  for (const char c : text) {
    if (in_string) {
      if (escaped) escaped = false;
      else if (c == '\\') escaped = true;
      else if (c == '"') in_string = false;
      continue;
    }
    if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      deepest = std::max(deepest, ++depth);
      if (deepest > limit) return deepest;
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
  return deepest;
}

}  // namespace

Expected<json> parse_json_text(std::string_view text, const std::string& name) {
  if (text.size() > limits::kMaxJsonBytes)
    return Error{ErrorCode::kFormat, name,
                 std::to_string(text.size()) + " bytes is above the limit of " + std::to_string(limits::kMaxJsonBytes) +
                     " bytes for a JSON file"};
  if (nesting_depth(text, limits::kMaxJsonDepth) > limits::kMaxJsonDepth)
    return Error{ErrorCode::kFormat, name,
                 "nests arrays and objects deeper than " + std::to_string(limits::kMaxJsonDepth) + " levels"};
  try {
    return json::parse(text);
  } catch (const json::exception& e) {
    return Error{ErrorCode::kFormat, name, std::string("not valid JSON: ") + e.what()};
  } catch (const std::bad_alloc&) {
    return Error{ErrorCode::kInternal, name, "out of memory"};
  }
}

Expected<json> read_json_file(const std::filesystem::path& path) {
  // The size is checked before the file is read into memory.
  std::error_code ec;
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (!ec && size > limits::kMaxJsonBytes)
    return Error{ErrorCode::kFormat, path.string(),
                 std::to_string(size) + " bytes is above the limit of " + std::to_string(limits::kMaxJsonBytes) +
                     " bytes for a JSON file"};
  PMD_TRY_ASSIGN(std::string text, read_text(path));
  return parse_json_text(text, path.string());
}

std::string join(const std::string& path, const std::string& key) { return path.empty() ? key : path + "." + key; }

Status check_known_fields(const json& obj, const std::string& path, std::initializer_list<std::string_view> known) {
  if (!obj.is_object()) return invalid(path, "must be an object");
  for (const auto& item : obj.items()) {
    bool found = false;
    for (std::string_view k : known) found = found || item.key() == k;
    if (found) continue;
    std::string list;
    for (std::string_view k : known) list += (list.empty() ? "" : ", ") + std::string(k);
    return invalid(join(path, item.key()), "unknown key (" + list + ")");
  }
  return Status::Ok();
}
std::string index(const std::string& path, std::size_t i) { return path + "[" + std::to_string(i) + "]"; }

Expected<const json*> member(const json& obj, const std::string& key, const std::string& path) {
  if (!obj.is_object()) return Error{ErrorCode::kFormat, path.empty() ? "(top level)" : path, "must be a JSON object"};
  auto it = obj.find(key);
  if (it == obj.end() || it->is_null()) return Error{ErrorCode::kFormat, join(path, key), "missing"};
  return &*it;
}

const json* optional_member(const json& obj, const std::string& key) {
  if (!obj.is_object()) return nullptr;
  auto it = obj.find(key);
  if (it == obj.end() || it->is_null()) return nullptr;
  return &*it;
}

namespace {
Error wrong_type(const std::string& field, const char* expected) {
  return Error{ErrorCode::kFormat, field, std::string("must be ") + expected};
}
}  // namespace

Expected<double> number(const json& obj, const std::string& key, const std::string& path) {
  PMD_TRY_ASSIGN(const json* v, member(obj, key, path));
  if (!v->is_number()) return wrong_type(join(path, key), "a number");
  const double d = v->get<double>();
  if (!std::isfinite(d)) return wrong_type(join(path, key), "a finite number");
  return d;
}

Expected<double> number_or(const json& obj, const std::string& key, const std::string& path, double fallback) {
  if (!optional_member(obj, key)) return fallback;
  return number(obj, key, path);
}

Expected<int> integer(const json& obj, const std::string& key, const std::string& path) {
  PMD_TRY_ASSIGN(const json* v, member(obj, key, path));
  if (!v->is_number_integer()) {
    if (v->is_number_float()) {
      const double d = v->get<double>();
      if (std::isfinite(d) && d == std::floor(d) && std::abs(d) < 2e9) return static_cast<int>(d);
    }
    return wrong_type(join(path, key), "an integer");
  }
  const auto i = v->get<long long>();
  if (i < -2000000000LL || i > 2000000000LL) return wrong_type(join(path, key), "an integer of sensible size");
  return static_cast<int>(i);
}

Expected<int> integer_or(const json& obj, const std::string& key, const std::string& path, int fallback) {
  if (!optional_member(obj, key)) return fallback;
  return integer(obj, key, path);
}

Expected<bool> boolean_or(const json& obj, const std::string& key, const std::string& path, bool fallback) {
  const json* v = optional_member(obj, key);
  if (!v) return fallback;
  if (!v->is_boolean()) return wrong_type(join(path, key), "true or false");
  return v->get<bool>();
}

Expected<std::string> string(const json& obj, const std::string& key, const std::string& path) {
  PMD_TRY_ASSIGN(const json* v, member(obj, key, path));
  if (!v->is_string()) return wrong_type(join(path, key), "a string");
  return v->get<std::string>();
}

Expected<std::string> string_or(const json& obj, const std::string& key, const std::string& path, std::string fallback) {
  if (!optional_member(obj, key)) return fallback;
  return string(obj, key, path);
}

Expected<std::vector<double>> number_list(const json& obj, const std::string& key, const std::string& path,
                                          std::size_t min_n) {
  PMD_TRY_ASSIGN(const json* v, member(obj, key, path));
  if (!v->is_array()) return wrong_type(join(path, key), "an array of numbers");
  std::vector<double> out;
  for (const auto& e : *v) {
    if (!e.is_number() || !std::isfinite(e.get<double>())) return wrong_type(join(path, key), "an array of finite numbers");
    out.push_back(e.get<double>());
  }
  if (out.size() < min_n)
    return Error{ErrorCode::kFormat, join(path, key), "needs at least " + std::to_string(min_n) + " numbers"};
  return out;
}

Expected<std::vector<double>> numbers(const json& obj, const std::string& key, const std::string& path, std::size_t n) {
  PMD_TRY_ASSIGN(std::vector<double> out, number_list(obj, key, path));
  if (out.size() != n)
    return Error{ErrorCode::kFormat, join(path, key),
                 "must hold exactly " + std::to_string(n) + " numbers, got " + std::to_string(out.size())};
  return out;
}

Expected<Eigen::Matrix3d> matrix3(const json& obj, const std::string& key, const std::string& path) {
  PMD_TRY_ASSIGN(std::vector<double> v, numbers(obj, key, path, 9));
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m(r, c) = v[static_cast<std::size_t>(3 * r + c)];
  return m;
}

Expected<Eigen::Vector3d> vector3(const json& obj, const std::string& key, const std::string& path) {
  PMD_TRY_ASSIGN(std::vector<double> v, numbers(obj, key, path, 3));
  return Eigen::Vector3d(v[0], v[1], v[2]);
}

json to_json(const Eigen::Matrix3d& m) {
  json a = json::array();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) a.push_back(m(r, c));
  return a;
}

json to_json(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }

}  // namespace pmd::jf
