#include "json/model_json.hpp"

#include "json/json_fields.hpp"

namespace pmd {

using nlohmann::json;

Expected<CameraModel> camera_from_json(const json& j, const std::string& path, PoseRequirement pose) {
  if (!j.is_object()) return Error{ErrorCode::kFormat, path, "must be a JSON object"};
  CameraModel c;
  PMD_TRY_ASSIGN(c.width, jf::integer(j, "width", path));
  PMD_TRY_ASSIGN(c.height, jf::integer(j, "height", path));
  PMD_TRY_ASSIGN(c.K, jf::matrix3(j, "K", path));
  PMD_TRY_ASSIGN(std::vector<double> d, jf::numbers(j, "dist", path, 5));
  for (std::size_t i = 0; i < 5; ++i) c.dist[i] = d[i];
  const bool has_pose = jf::optional_member(j, "R_wc") || jf::optional_member(j, "t_wc_mm");
  if (pose == PoseRequirement::kRequired || has_pose) {
    PMD_TRY_ASSIGN(c.R_wc, jf::matrix3(j, "R_wc", path));
    PMD_TRY_ASSIGN(c.t_wc, jf::vector3(j, "t_wc_mm", path));
  }
  PMD_TRY(validate(c, path.c_str()));
  return c;
}

json camera_to_json(const CameraModel& c) {
  return json{{"width", c.width},
              {"height", c.height},
              {"K", jf::to_json(c.K)},
              {"dist", json::array({c.dist[0], c.dist[1], c.dist[2], c.dist[3], c.dist[4]})},
              {"R_wc", jf::to_json(c.R_wc)},
              {"t_wc_mm", jf::to_json(c.t_wc)}};
}

Expected<SagGrid> sag_from_json(const json& j, const std::string& path) {
  SagGrid s;
  PMD_TRY_ASSIGN(std::string model, jf::string(j, "model", path));
  if (model != "grid") return Error{ErrorCode::kFormat, jf::join(path, "model"), "only \"grid\" is known"};
  PMD_TRY_ASSIGN(s.nx, jf::integer(j, "nx", path));
  PMD_TRY_ASSIGN(s.ny, jf::integer(j, "ny", path));
  PMD_TRY_ASSIGN(s.u0, jf::number(j, "u0", path));
  PMD_TRY_ASSIGN(s.v0, jf::number(j, "v0", path));
  PMD_TRY_ASSIGN(s.du, jf::number(j, "du", path));
  PMD_TRY_ASSIGN(s.dv, jf::number(j, "dv", path));
  PMD_TRY_ASSIGN(s.z_mm, jf::number_list(j, "z_mm", path));
  PMD_TRY(validate(s, path.c_str()));
  return s;
}

json sag_to_json(const SagGrid& s) {
  return json{{"model", "grid"}, {"nx", s.nx}, {"ny", s.ny}, {"u0", s.u0}, {"v0", s.v0},
              {"du", s.du},      {"dv", s.dv}, {"z_mm", s.z_mm}};
}

Expected<ScreenModel> screen_from_json(const json& j, const std::string& path, PoseRequirement pose) {
  if (!j.is_object()) return Error{ErrorCode::kFormat, path, "must be a JSON object"};
  ScreenModel s;
  PMD_TRY_ASSIGN(s.width_px, jf::integer(j, "width_px", path));
  PMD_TRY_ASSIGN(s.height_px, jf::integer(j, "height_px", path));
  PMD_TRY_ASSIGN(std::vector<double> pitch, jf::numbers(j, "pitch_mm", path, 2));
  s.pitch_u_mm = pitch[0];
  s.pitch_v_mm = pitch[1];
  const bool has_pose = jf::optional_member(j, "R_sc") || jf::optional_member(j, "t_sc_mm");
  if (pose == PoseRequirement::kRequired || has_pose) {
    PMD_TRY_ASSIGN(s.R_sc, jf::matrix3(j, "R_sc", path));
    PMD_TRY_ASSIGN(s.t_sc, jf::vector3(j, "t_sc_mm", path));
  }
  if (const json* sag = jf::optional_member(j, "sag")) {
    PMD_TRY_ASSIGN(s.sag, sag_from_json(*sag, jf::join(path, "sag")));
  }
  PMD_TRY(validate(s, path.c_str()));
  return s;
}

json screen_to_json(const ScreenModel& s) {
  return json{{"width_px", s.width_px},
              {"height_px", s.height_px},
              {"pitch_mm", json::array({s.pitch_u_mm, s.pitch_v_mm})},
              {"R_sc", jf::to_json(s.R_sc)},
              {"t_sc_mm", jf::to_json(s.t_sc)},
              {"sag", s.sag ? sag_to_json(*s.sag) : json(nullptr)}};
}

}  // namespace pmd
