#include "sim/scene.hpp"

#include <cmath>
#include <filesystem>
#include <numbers>
#include <sstream>

#include "json/json_fields.hpp"
#include "json/model_json.hpp"
#include "metrology/geometry/rotation.hpp"

namespace pmd::sim {

using nlohmann::json;

inline constexpr const char* kSceneFormat = "pmd-scene/1";

// ---------------------------------------------------------------- wafer

bool WaferOutline::contains(double x, double y) const {
  const double R = radius_mm();
  if (x * x + y * y > R * R) return false;
  if (!notch || notch_depth_mm <= 0) return true;
  // V with its apex on the -y axis, notch_depth_mm inside the rim, opening
  // toward -y with half-angle notch_angle_deg / 2.
  const double apex_y = -(R - notch_depth_mm);
  const double below = apex_y - y;  // distance below the apex along -y
  if (below <= 0) return true;
  const double half = 0.5 * notch_angle_deg * std::numbers::pi / 180.0;
  return std::abs(x) > below * std::tan(half);
}

bool WaferOutline::in_quality_area(double x, double y) const {
  const double r = radius_mm() - edge_exclusion_mm;
  return contains(x, y) && x * x + y * y <= r * r;
}

bool scatters(const Scene& s, double x, double y) {
  for (const ScatteringRegion& r : s.scattering)
    if (r.contains(x, y)) return true;
  return false;
}

// ---------------------------------------------------------------- validation

namespace {
Status check(bool ok, const char* field, const char* reason) {
  if (ok) return Status::Ok();
  return invalid(field, reason);
}
}  // namespace

Status validate(const Scene& s) {
  PMD_TRY(validate(s.camera, "camera"));
  PMD_TRY(validate(s.screen, "screen"));
  PMD_TRY(check(s.screen.width_px >= 2 && s.screen.height_px >= 2, "screen.width_px", "panel needs at least 2x2 pixels"));
  const WaferOutline& w = s.wafer;
  PMD_TRY(check(w.diameter_mm > 0 && w.diameter_mm <= 1000, "wafer.diameter_mm", "must be > 0 and <= 1000"));
  PMD_TRY(check(w.notch_depth_mm >= 0 && w.notch_depth_mm < w.radius_mm(), "wafer.notch_depth_mm",
                "must be >= 0 and less than the radius"));
  PMD_TRY(check(w.notch_angle_deg > 0 && w.notch_angle_deg < 180, "wafer.notch_angle_deg", "must be inside (0, 180)"));
  PMD_TRY(check(w.edge_exclusion_mm >= 0 && w.edge_exclusion_mm < w.radius_mm(), "wafer.edge_exclusion_mm",
                "must be >= 0 and less than the radius"));
  PMD_TRY(check(s.surface != nullptr, "surface", "missing"));
  PMD_TRY(check(s.reflectance >= 0 && s.reflectance <= 1, "reflectance", "must be inside 0..1"));
  for (std::size_t i = 0; i < s.scattering.size(); ++i) {
    const ScatteringRegion& g = s.scattering[i];
    const bool finite = std::isfinite(g.x_min_mm) && std::isfinite(g.y_min_mm) && std::isfinite(g.x_max_mm) &&
                        std::isfinite(g.y_max_mm);
    if (!finite || !(g.x_min_mm < g.x_max_mm) || !(g.y_min_mm < g.y_max_mm))
      return invalid("scattering[" + std::to_string(i) + "]", "must be finite [x_min, y_min, x_max, y_max] with min < max");
  }
  const RenderSettings& r = s.render;
  PMD_TRY(check(r.bit_depth == 8 || r.bit_depth == 10 || r.bit_depth == 12, "render.bit_depth", "must be 8, 10 or 12"));
  PMD_TRY(check(r.exposure > 0 && std::isfinite(r.exposure), "render.exposure", "must be > 0"));
  PMD_TRY(check(r.dark_level_fs >= 0 && r.dark_level_fs <= 1, "render.dark_level_fs", "must be inside 0..1"));
  PMD_TRY(check(r.stage_level_fs >= 0 && r.stage_level_fs <= 1, "render.stage_level_fs", "must be inside 0..1"));
  PMD_TRY(check(r.blur_sigma_px >= 0 && r.blur_sigma_px <= 50, "render.blur_sigma_px", "must be inside 0..50"));
  PMD_TRY(check(r.read_noise_fs >= 0 && r.read_noise_fs <= 1, "render.read_noise_fs", "must be >= 0 (and <= 1)"));
  PMD_TRY(check(r.full_well_e >= 0 && std::isfinite(r.full_well_e), "render.full_well_e", "must be >= 0 (0 = no photon noise)"));
  PMD_TRY(check(r.panel_gamma > 0 && r.panel_gamma <= 10, "render.panel_gamma", "must be inside (0, 10]"));
  PMD_TRY(check(r.precomp_gamma > 0 && r.precomp_gamma <= 10, "render.precomp_gamma", "must be inside (0, 10]"));
  if (s.rear) {
    PMD_TRY(check(s.rear->thickness_mm >= 0 && s.rear->thickness_mm <= 100, "rear_reflection.thickness_mm",
                  "must be inside 0..100"));
    PMD_TRY(check(s.rear->refractive_index >= 1 && s.rear->refractive_index <= 10, "rear_reflection.refractive_index",
                  "must be inside 1..10"));
    PMD_TRY(check(s.rear->m2_over_m1 >= 0 && s.rear->m2_over_m1 <= 10, "rear_reflection.m2_over_m1",
                  "must be inside 0..10"));
  }
  if (Status st = validate(s.sequence, s.screen.width_px, s.screen.height_px); !st.ok()) {
    Error e = st.error();
    e.field = "sequence." + e.field;
    return e;
  }
  return Status::Ok();
}

// ---------------------------------------------------------------- default rig

Scene default_scene(double wafer_diameter_mm) {
  Scene s;
  // Camera: MER2-230-168U3M (1920x1200, 5.86 um) with a 16 mm lens.
  CameraModel& c = s.camera;
  c.width = 1920;
  c.height = 1200;
  const double f_px = 16.0 / 0.00586;
  c.K << f_px, 0, 0.5 * (c.width - 1), 0, f_px, 0.5 * (c.height - 1), 0, 0, 1;
  c.dist = {-0.05, 0.0, 0.0, 0.0, 0.0};
  // 700 mm from the wafer centre, 25 deg from the z axis on the +x side,
  // aimed 15 mm toward itself so that the (foreshortened, perspective
  // enlarged near side) wafer is centred; image x along world +y.
  const double alpha = deg2rad(25.0);
  const Eigen::Vector3d eye(700.0 * std::sin(alpha), 0.0, 700.0 * std::cos(alpha));
  c.R_wc = look_at_R(eye, Eigen::Vector3d(15.0, 0.0, 0.0), Eigen::Vector3d::UnitY());
  c.t_wc = -c.R_wc * eye;

  // Panel: 3840x2160 at 0.2451 mm, 400 mm from the wafer centre along the
  // mirror direction of the camera (25 deg on the -x side), facing the
  // wafer, shifted 20 mm toward the camera side so the reflection of the
  // wafer is centred. S axes: u along world +y, +z of S from the wafer
  // into the panel.
  ScreenModel& sc = s.screen;
  sc.width_px = 3840;
  sc.height_px = 2160;
  sc.pitch_u_mm = sc.pitch_v_mm = 0.2451;
  Eigen::Vector3d centre(-400.0 * std::sin(alpha), 0.0, 400.0 * std::cos(alpha));
  const Eigen::Matrix3d R_sw = look_at_R(Eigen::Vector3d::Zero(), centre, Eigen::Vector3d::UnitY()).transpose();
  centre += -20.0 * R_sw.col(1);
  const Eigen::Vector3d origin_s = centre - 0.5 * (sc.width_px - 1) * sc.pitch_u_mm * R_sw.col(0) -
                                   0.5 * (sc.height_px - 1) * sc.pitch_v_mm * R_sw.col(1);
  sc.R_sc = c.R_wc * R_sw;
  sc.t_sc = c.R_wc * origin_s + c.t_wc;

  s.wafer.diameter_mm = wafer_diameter_mm;
  s.surface = std::make_shared<Plane>();
  s.sequence = default_sequence(sc.width_px, sc.height_px);
  s.render.exposure = 0.85 / (s.sequence.mean + s.sequence.amp);
  return s;
}

// ---------------------------------------------------------------- JSON

namespace {

Expected<std::uint64_t> seed_or(const json& j, const std::string& key, const std::string& path, std::uint64_t fallback) {
  const json* v = jf::optional_member(j, key);
  if (!v) return fallback;
  if (v->is_number_unsigned()) return v->get<std::uint64_t>();
  if (v->is_number_integer() && v->get<long long>() >= 0) return static_cast<std::uint64_t>(v->get<long long>());
  return Error{ErrorCode::kFormat, jf::join(path, key), "must be a non-negative integer"};
}

Status read_wafer(const json& j, WaferOutline& w) {
  const std::string p = "wafer";
  PMD_TRY_ASSIGN(w.diameter_mm, jf::number(j, "diameter_mm", p));
  PMD_TRY_ASSIGN(w.notch, jf::boolean_or(j, "notch", p, w.notch));
  PMD_TRY_ASSIGN(w.notch_depth_mm, jf::number_or(j, "notch_depth_mm", p, w.notch_depth_mm));
  PMD_TRY_ASSIGN(w.notch_angle_deg, jf::number_or(j, "notch_angle_deg", p, w.notch_angle_deg));
  PMD_TRY_ASSIGN(w.edge_exclusion_mm, jf::number_or(j, "edge_exclusion_mm", p, w.edge_exclusion_mm));
  return Status::Ok();
}

Status read_render(const json& j, RenderSettings& r, bool& exposure_given) {
  const std::string p = "render";
  if (!j.is_object()) return Error{ErrorCode::kFormat, p, "must be a JSON object"};
  PMD_TRY_ASSIGN(r.bit_depth, jf::integer_or(j, "bit_depth", p, r.bit_depth));
  exposure_given = jf::optional_member(j, "exposure") != nullptr;
  PMD_TRY_ASSIGN(r.exposure, jf::number_or(j, "exposure", p, r.exposure));
  PMD_TRY_ASSIGN(r.dark_level_fs, jf::number_or(j, "dark_level_fs", p, r.dark_level_fs));
  PMD_TRY_ASSIGN(r.stage_level_fs, jf::number_or(j, "stage_level_fs", p, r.stage_level_fs));
  PMD_TRY_ASSIGN(r.blur_sigma_px, jf::number_or(j, "blur_sigma_px", p, r.blur_sigma_px));
  PMD_TRY_ASSIGN(r.read_noise_fs, jf::number_or(j, "read_noise_fs", p, r.read_noise_fs));
  PMD_TRY_ASSIGN(r.full_well_e, jf::number_or(j, "full_well_e", p, r.full_well_e));
  PMD_TRY_ASSIGN(r.panel_gamma, jf::number_or(j, "panel_gamma", p, r.panel_gamma));
  PMD_TRY_ASSIGN(r.precomp_gamma, jf::number_or(j, "precomp_gamma", p, r.precomp_gamma));
  PMD_TRY_ASSIGN(r.seed, seed_or(j, "seed", p, r.seed));
  return Status::Ok();
}

Status read_sequence(const json& j, FringeSequence& q) {
  const std::string p = "sequence";
  if (!j.is_object()) return Error{ErrorCode::kFormat, p, "must be a JSON object"};
  if (jf::optional_member(j, "periods_u_px")) {
    PMD_TRY_ASSIGN(q.periods_u_px, jf::number_list(j, "periods_u_px", p, 1));
  }
  if (jf::optional_member(j, "periods_v_px")) {
    PMD_TRY_ASSIGN(q.periods_v_px, jf::number_list(j, "periods_v_px", p, 1));
  }
  PMD_TRY_ASSIGN(q.steps, jf::integer_or(j, "steps", p, q.steps));
  PMD_TRY_ASSIGN(q.mean, jf::number_or(j, "mean", p, q.mean));
  PMD_TRY_ASSIGN(q.amp, jf::number_or(j, "amp", p, q.amp));
  return Status::Ok();
}

json wafer_to_json(const WaferOutline& w) {
  return {{"diameter_mm", w.diameter_mm},
          {"notch", w.notch},
          {"notch_depth_mm", w.notch_depth_mm},
          {"notch_angle_deg", w.notch_angle_deg},
          {"edge_exclusion_mm", w.edge_exclusion_mm}};
}

json render_to_json(const RenderSettings& r) {
  return {{"bit_depth", r.bit_depth},         {"exposure", r.exposure},
          {"dark_level_fs", r.dark_level_fs}, {"stage_level_fs", r.stage_level_fs},
          {"blur_sigma_px", r.blur_sigma_px}, {"read_noise_fs", r.read_noise_fs},
          {"full_well_e", r.full_well_e},     {"panel_gamma", r.panel_gamma},
          {"precomp_gamma", r.precomp_gamma}, {"seed", r.seed}};
}

json scattering_to_json(const std::vector<ScatteringRegion>& regions) {
  json a = json::array();
  for (const ScatteringRegion& r : regions) a.push_back({r.x_min_mm, r.y_min_mm, r.x_max_mm, r.y_max_mm});
  return a;
}

json rear_to_json(const std::optional<RearReflection>& rear) {
  if (!rear) return nullptr;
  return {{"thickness_mm", rear->thickness_mm},
          {"refractive_index", rear->refractive_index},
          {"m2_over_m1", rear->m2_over_m1}};
}

}  // namespace

namespace {

Expected<Scene> scene_from_json_unguarded(const json& j) {
  if (!j.is_object()) return Error{ErrorCode::kFormat, "(top level)", "a scene must be a JSON object"};
  PMD_TRY_ASSIGN(std::string format, jf::string_or(j, "format", "", kSceneFormat));
  if (format != kSceneFormat)
    return Error{ErrorCode::kFormat, "format", "must be \"" + std::string(kSceneFormat) + "\", got \"" + format + "\""};

  PMD_TRY_ASSIGN(const json* wj, jf::member(j, "wafer", ""));
  WaferOutline wafer;
  PMD_TRY(read_wafer(*wj, wafer));
  if (!(wafer.diameter_mm > 0 && wafer.diameter_mm <= 1000))
    return invalid("wafer.diameter_mm", "must be > 0 and <= 1000");

  Scene s = default_scene(wafer.diameter_mm);
  s.wafer = wafer;
  if (const json* cj = jf::optional_member(j, "camera")) {
    PMD_TRY_ASSIGN(CameraModel cam, camera_from_json(*cj, "camera"));
    // The default panel keeps its place in the world: re-express its pose
    // in the given camera's frame.
    const Eigen::Matrix3d R_c1c0 = cam.R_wc * s.camera.R_wc.transpose();
    s.screen.t_sc = R_c1c0 * (s.screen.t_sc - s.camera.t_wc) + cam.t_wc;
    s.screen.R_sc = R_c1c0 * s.screen.R_sc;
    s.camera = cam;
  }
  if (const json* sj = jf::optional_member(j, "screen")) {
    PMD_TRY_ASSIGN(s.screen, screen_from_json(*sj, "screen"));
    s.sequence = default_sequence(s.screen.width_px, s.screen.height_px);
  }
  PMD_TRY_ASSIGN(const json* surf, jf::member(j, "surface", ""));
  PMD_TRY_ASSIGN(s.surface, surface_from_json(*surf, "surface"));
  PMD_TRY_ASSIGN(s.reflectance, jf::number_or(j, "reflectance", "", s.reflectance));
  if (const json* gj = jf::optional_member(j, "scattering")) {
    if (!gj->is_array()) return Error{ErrorCode::kFormat, "scattering", "must be an array of [x_min, y_min, x_max, y_max]"};
    for (std::size_t i = 0; i < gj->size(); ++i) {
      const json& e = (*gj)[i];
      const std::string f = "scattering[" + std::to_string(i) + "]";
      if (!e.is_array() || e.size() != 4) return Error{ErrorCode::kFormat, f, "must be [x_min, y_min, x_max, y_max] (mm)"};
      for (const json& v : e)
        if (!v.is_number()) return Error{ErrorCode::kFormat, f, "must hold 4 numbers (mm)"};
      s.scattering.push_back({e[0].get<double>(), e[1].get<double>(), e[2].get<double>(), e[3].get<double>()});
    }
  }
  if (const json* qj = jf::optional_member(j, "sequence")) PMD_TRY(read_sequence(*qj, s.sequence));
  bool exposure_given = false;
  if (const json* rj = jf::optional_member(j, "render")) PMD_TRY(read_render(*rj, s.render, exposure_given));
  if (!exposure_given && s.reflectance > 0)  // auto exposure: mean + amp at 85 % of full scale
    s.render.exposure = 0.85 / ((s.sequence.mean + s.sequence.amp) * s.reflectance);
  if (const json* bj = jf::optional_member(j, "rear_reflection")) {
    const std::string p = "rear_reflection";
    if (!bj->is_object()) return Error{ErrorCode::kFormat, p, "must be a JSON object or null"};
    RearReflection rr;
    PMD_TRY_ASSIGN(rr.thickness_mm, jf::number(*bj, "thickness_mm", p));
    PMD_TRY_ASSIGN(rr.refractive_index, jf::number(*bj, "refractive_index", p));
    PMD_TRY_ASSIGN(rr.m2_over_m1, jf::number(*bj, "m2_over_m1", p));
    s.rear = rr;
  }
  PMD_TRY(validate(s));
  return s;
}

}  // namespace

Expected<Scene> scene_from_json(const json& j) {
  return catch_bad_alloc("scene", [&] { return scene_from_json_unguarded(j); });
}

Expected<Scene> scene_from_file(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) return Error{ErrorCode::kNotFound, path, "cannot open the scene file"};
  // read_json_file bounds the size and nesting of the document.
  PMD_TRY_ASSIGN(const json j, jf::read_json_file(path));
  return scene_from_json(j);
}

json scene_to_json(const Scene& s) {
  return {{"format", kSceneFormat},
          {"camera", camera_to_json(s.camera)},
          {"screen", screen_to_json(s.screen)},
          {"wafer", wafer_to_json(s.wafer)},
          {"surface", s.surface ? s.surface->to_json() : json(nullptr)},
          {"reflectance", s.reflectance},
          {"scattering", scattering_to_json(s.scattering)},
          {"render", render_to_json(s.render)},
          {"rear_reflection", rear_to_json(s.rear)},
          {"sequence",
           {{"periods_u_px", s.sequence.periods_u_px},
            {"periods_v_px", s.sequence.periods_v_px},
            {"steps", s.sequence.steps},
            {"mean", s.sequence.mean},
            {"amp", s.sequence.amp}}}};
}

json truth_to_json(const Scene& s) {
  json t{{"generator", "pmd_sim"},
         {"surface", s.surface ? s.surface->to_json() : json(nullptr)},
         {"wafer", wafer_to_json(s.wafer)},
         {"reflectance", s.reflectance},
         {"scattering", scattering_to_json(s.scattering)},
         {"render", render_to_json(s.render)},
         {"rear_reflection", rear_to_json(s.rear)}};
  t["nominal_z_mm"] = s.surface ? json(s.surface->height(0.0, 0.0)) : json(nullptr);
  return t;
}

}  // namespace pmd::sim
