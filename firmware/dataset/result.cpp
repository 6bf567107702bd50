#include "dataset/result.hpp"

#include <cstdint>

#include "json/json_fields.hpp"
#include "metrology/core/limits.hpp"

namespace pmd {

nlohmann::json grid_to_json(const Grid& g) {
  return {{"x0_mm", g.x0_mm}, {"y0_mm", g.y0_mm}, {"dx_mm", g.dx_mm}, {"dy_mm", g.dy_mm}, {"nx", g.nx}, {"ny", g.ny}};
}

Expected<Grid> grid_from_json(const nlohmann::json& j, const std::string& path) {
  Grid g;
  PMD_TRY_ASSIGN(g.x0_mm, jf::number(j, "x0_mm", path));
  PMD_TRY_ASSIGN(g.y0_mm, jf::number(j, "y0_mm", path));
  PMD_TRY_ASSIGN(g.dx_mm, jf::number(j, "dx_mm", path));
  PMD_TRY_ASSIGN(g.dy_mm, jf::number(j, "dy_mm", path));
  PMD_TRY_ASSIGN(g.nx, jf::integer(j, "nx", path));
  PMD_TRY_ASSIGN(g.ny, jf::integer(j, "ny", path));
  if (!(g.dx_mm > 0)) return invalid(jf::join(path, "dx_mm"), "spacing must be > 0");
  if (!(g.dy_mm > 0)) return invalid(jf::join(path, "dy_mm"), "spacing must be > 0");
  if (g.nx < 1 || g.ny < 1) return invalid(jf::join(path, "nx"), "grid must have at least one node");
  // Maps of this grid are allocated from it.
  if (std::int64_t{g.nx} * g.ny > limits::kMaxGridNodes)
    return invalid(jf::join(path, "nx"), std::to_string(g.nx) + " x " + std::to_string(g.ny) +
                                             " nodes is above the limit of " + std::to_string(limits::kMaxGridNodes));
  return g;
}

}  // namespace pmd
