// Typed reads of JSON fields with errors that name the full key path
// ("camera.K", "frames[3].axis"). Used by every reader of our JSON formats
// (dataset, scene, result, calibration) so that each reports bad input the
// same way.
#pragma once

#include <initializer_list>
#include <string_view>

#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "base/status.hpp"

namespace pmd {

// The whole file as bytes. Errors: kNotFound, a directory, kIo.
Expected<std::string> read_text(const std::filesystem::path& path);

}  // namespace pmd

namespace pmd::jf {

using nlohmann::json;

// The JSON document in a file. Errors: the file's (read_text), or
// "PATH: not valid JSON: <the parser's reason>" (kFormat). Files above
// limits::kMaxJsonBytes are refused before they are read, documents nested
// deeper than limits::kMaxJsonDepth before they are parsed.
Expected<json> read_json_file(const std::filesystem::path& path);
// The same for text in memory; `name` is the field of errors.
Expected<json> parse_json_text(std::string_view text, const std::string& name);

// "a" + "b" -> "a.b"; "" + "b" -> "b".
std::string join(const std::string& path, const std::string& key);

// kInvalidArgument naming the first member of `obj` that is not in `known`
// ("unknown key (a, b, ...)"), or naming `path` when `obj` is not an
// object. The one check of every config section and recipe part.
Status check_known_fields(const json& obj, const std::string& path, std::initializer_list<std::string_view> known);
std::string index(const std::string& path, std::size_t i);

// A required member; missing or null is an error.
Expected<const json*> member(const json& obj, const std::string& key, const std::string& path);
// An optional member; null counts as absent.
const json* optional_member(const json& obj, const std::string& key);

Expected<double> number(const json& obj, const std::string& key, const std::string& path);
Expected<double> number_or(const json& obj, const std::string& key, const std::string& path, double fallback);
Expected<int> integer(const json& obj, const std::string& key, const std::string& path);
Expected<int> integer_or(const json& obj, const std::string& key, const std::string& path, int fallback);
Expected<bool> boolean_or(const json& obj, const std::string& key, const std::string& path, bool fallback);
Expected<std::string> string(const json& obj, const std::string& key, const std::string& path);
Expected<std::string> string_or(const json& obj, const std::string& key, const std::string& path, std::string fallback);
// An array of exactly n finite numbers.
Expected<std::vector<double>> numbers(const json& obj, const std::string& key, const std::string& path, std::size_t n);
// An array of any length >= min_n of finite numbers.
Expected<std::vector<double>> number_list(const json& obj, const std::string& key, const std::string& path, std::size_t min_n = 0);

Expected<Eigen::Matrix3d> matrix3(const json& obj, const std::string& key, const std::string& path);
Expected<Eigen::Vector3d> vector3(const json& obj, const std::string& key, const std::string& path);

json to_json(const Eigen::Matrix3d& m);  // row-major, 9 numbers
json to_json(const Eigen::Vector3d& v);

}  // namespace pmd::jf

