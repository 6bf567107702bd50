// Repeatability studies (docs/analysis.md "Repeatability studies"): one
// wafer measured N times with one recipe, without unloading. From the N
// result directories: per node the sample standard deviation of every map
// that has a predicted sigma (height, curvature_x, curvature_y and, for
// posts, stress_x, stress_y, stress_mean), that predicted sigma (RMS over
// the members), the median over the nodes of their ratio (the honesty of
// the uncertainty maps on this tool), and the mean and standard deviation
// of every summary metric. What a gauge study reports.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

// Fewest and most members of a study.
inline constexpr int kMinStudyCount = 2;
inline constexpr int kMaxStudyCount = 50;

struct StudyMember {
  std::int64_t id = 0;
  std::filesystem::path dir;                         // its result directory
  std::map<std::string, std::optional<double>> metrics;  // name -> value (stress_mean_mpa, bow_um, ...)
};

struct StudyMap {
  std::string name, unit;   // the measured map ("height", "stress_x", ...) and its unit
  Map std;                  // per node, over the members with a value at every member; NaN elsewhere
  double median_std = kNaN, median_predicted = kNaN, median_ratio = kNaN;  // over its nodes
  std::size_t nodes = 0;
};

struct StudyMetric {
  std::string name;
  std::size_t count = 0;    // members with a value
  double mean = kNaN, std = kNaN;
};

struct Study {
  Grid grid;
  std::vector<std::int64_t> members;
  std::vector<StudyMap> maps;
  std::vector<StudyMetric> metrics;
};

// Errors: "study" (fewer than kMinStudyCount or more than kMaxStudyCount
// members; members on different grids), a member's files (named).
Expected<Study> repeat_study(const std::vector<StudyMember>& members);

// `dir`/<name>_std.tif for every map, and summary.json (format, grid, maps,
// the "study" block of study_json, plus `extra`).
Status write_study_files(const std::filesystem::path& dir, const Study& study, const nlohmann::json& extra);

// The study's figures: members, per map its medians (std, predicted, ratio),
// per metric its mean and std.
nlohmann::json study_json(const Study& study);

}  // namespace pmd
