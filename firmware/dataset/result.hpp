// Result directories (docs/dataset-format.md "Result"): the grid
// block and summary.json helpers.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

nlohmann::json grid_to_json(const Grid& g);
// Validates: nx, ny >= 1 with at most limits::kMaxGridNodes nodes; dx, dy > 0;
// finite origin.
Expected<Grid> grid_from_json(const nlohmann::json& j, const std::string& path);

}  // namespace pmd
