#include "pipeline/result_io.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <utility>

#include "dataset/files.hpp"
#include "dataset/images.hpp"
#include "json/json_fields.hpp"
#include "dataset/paths.hpp"
#include "dataset/result.hpp"

namespace pmd {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

Map scaled(const Map& m, double k) {
  Map out = m;
  for (double& v : out.v) v *= k;
  return out;
}

json number_or_null(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

// How bow and warp were referred (docs/analysis.md): every substitution
// for missing data is visible here, not only in the warnings.
json shape_reference_json(const BowWarp& bw) {
  json points = json::array();
  const bool three_point = bw.bow_reference == BowReference::kThreePoint ||
                           bw.bow_reference == BowReference::kThreePointMoved;
  for (std::size_t k = 0; k < 3; ++k) {
    const ReferencePoint& r = bw.requested_points[k];
    const ReferencePoint& u = bw.reference_points[k];
    points.push_back({{"requested_mm", {r.x_mm, r.y_mm}},
                      {"used_mm", three_point ? json{u.x_mm, u.y_mm} : json(nullptr)},
                      {"moved", three_point && (u.x_mm != r.x_mm || u.y_mm != r.y_mm)}});
  }
  return {{"bow_reference", to_string(bw.bow_reference)},
          {"warp_reference", bw.warp_reference == WarpReference::kThreePoint ? "three_point" : "best_fit_plane"},
          {"center", to_string(bw.center_source)},
          {"center_fit_radius_mm", number_or_null(bw.center_fit_radius_mm)},
          {"center_fit_samples", bw.center_fit_samples},
          {"three_points", points}};
}

json profile_json(const Profile& p) {
  json a = json::array();
  for (const auto& [x, v] : p) a.push_back({x, v});
  return a;
}

}  // namespace

json processing_options_json(const ProcessOptions& o, bool screen_sag) {
  return {{"grid_mm", o.grid_mm},
          {"diameter_mm", o.diameter_mm},
          {"edge_exclusion_mm", o.edge_exclusion_mm},
          {"integrator", to_string(o.integrator)},
          {"iterations", o.iterations},
          {"curvature_window", o.curvature.window},
          {"resolution_mm", curvature_support_mm(o.curvature.window, o.grid_mm)},
          {"screen_sag", screen_sag},
          {"seed_mm", {o.seed_x_mm, o.seed_y_mm, o.seed_z_mm}}};
}

json calibration_uncertainty_json(const std::vector<CalibrationTerm>& terms) {
  json list = json::array();
  double kx2 = 0, ky2 = 0, h2 = 0;
  for (const CalibrationTerm& t : terms) {
    list.push_back({{"parameter", t.parameter}, {"sigma", t.sigma},
                    {"curvature_x_per_m", t.d_kx_per_mm * 1000.0}, {"curvature_y_per_m", t.d_ky_per_mm * 1000.0}});
    kx2 += t.d_kx_per_mm * t.d_kx_per_mm;
    ky2 += t.d_ky_per_mm * t.d_ky_per_mm;
    h2 += 0.25 * (t.d_kx_per_mm + t.d_ky_per_mm) * (t.d_kx_per_mm + t.d_ky_per_mm);
  }
  return {{"correlated", true},
          {"curvature_x_per_m", std::sqrt(kx2) * 1000.0},
          {"curvature_y_per_m", std::sqrt(ky2) * 1000.0},
          {"mean_curvature_per_m", std::sqrt(h2) * 1000.0},
          {"terms", list}};
}

namespace {

// The measurement's maps written into `dir`, and the summary.json that
// lists them (without the caller's extra keys, not yet written).
Expected<json> write_maps(const fs::path& dir, const MeasurementResult& m) {
  struct Out {
    const char* name;
    const Map* map;
    double scale;
    const char* unit;
  };
  const Out outs[] = {
      {"height", &m.height, 1000.0, "um"},
      {"slope_x", &m.slope_x, 1.0, "rad"},
      {"slope_y", &m.slope_y, 1.0, "rad"},
      {"curvature_x", &m.curvature.kx, 1000.0, "1/m"},
      {"curvature_y", &m.curvature.ky, 1000.0, "1/m"},
      {"mean_curvature", &m.curvature.mean, 1000.0, "1/m"},
      {"gaussian_curvature", &m.curvature.gaussian, 1e6, "1/m^2"},
      {"principal_curvature_1", &m.curvature.k1, 1000.0, "1/m"},
      {"principal_curvature_2", &m.curvature.k2, 1000.0, "1/m"},
      {"twist", &m.curvature.twist, 1000.0, "1/m"},
  };
  json maps = json::object();
  for (const Out& o : outs) {
    const std::string file = std::string(o.name) + ".tif";
    PMD_TRY(write_map_tiff(dir / file, scaled(*o.map, o.scale)));
    maps[o.name] = {{"file", file}, {"unit", o.unit}};
  }
  // The uncertainty maps (1 sigma, the units of their maps) and their medians.
  json uncertainty = nullptr;
  if (!m.height_sigma.v.empty() && !m.curvature.u.empty()) {
    const Out sig[] = {
        {"height_sigma", &m.height_sigma, 1000.0, "um"},
        {"slope_x_sigma", &m.slope_x_sigma, 1.0, "rad"},
        {"slope_y_sigma", &m.slope_y_sigma, 1.0, "rad"},
        {"curvature_x_sigma", &m.curvature.u.kx, 1000.0, "1/m"},
        {"curvature_y_sigma", &m.curvature.u.ky, 1000.0, "1/m"},
        {"mean_curvature_sigma", &m.curvature.u.mean, 1000.0, "1/m"},
    };
    json medians = json::object();
    for (const Out& o : sig) {
      const std::string file = std::string(o.name) + ".tif";
      PMD_TRY(write_map_tiff(dir / file, scaled(*o.map, o.scale)));
      maps[o.name] = {{"file", file}, {"unit", o.unit}};
      medians[o.name] = number_or_null(map_median(*o.map) * o.scale);
    }
    uncertainty = {{"median", medians}, {"coverage", "1 sigma"}};
    // The calibration's correlated term, when the calibration had one.
    if (!m.calibration_terms.empty()) uncertainty["calibration"] = calibration_uncertainty_json(m.calibration_terms);
  }
  json rounds = json::array();
  for (const RcRound& r : m.rounds)
    rounds.push_back({{"round", r.round},
                      {"max_change_um", r.max_change_mm * 1000.0},
                      {"pv_change_um", r.pv_change_mm * 1000.0},
                      {"nodes", r.nodes},
                      {"cache_hit", r.cache_hit},
                      {"seconds", r.seconds}});
  json summary{
      {"format", kResultFormat},
      {"grid", grid_to_json(m.grid)},
      {"maps", maps},
      {"metrics",
       {{"bow_um", number_or_null(m.shape.bow_um)},
        {"warp_um", number_or_null(m.shape.warp_um)},
        // A flat wafer has an infinite radius; JSON has no infinity, so the
        // curvature (0 for flat) is the safe number to read.
        {"radius_m", number_or_null(m.shape.radius_m)},
        {"curvature_per_m", number_or_null(m.shape.curvature_per_m)},
        {"sphere_residual_rms_um", number_or_null(m.shape.sphere_residual_rms_um)},
        {"sphere_residual_pv_um", number_or_null(m.shape.sphere_residual_pv_um)},
        {"iterations", m.rounds.size()},
        {"converged", m.converged},
        {"valid_fraction", m.valid_fraction}}},
      {"rc_rounds", rounds},
      {"integration",
       {{"method_islands", m.integration.islands},
        {"nodes", m.integration.samples_used},
        {"dropped_nodes", m.integration.samples_dropped},
        {"bridged_islands", m.integration.islands_bridged},
        {"bridged_nodes", m.integration.samples_bridged},
        {"residual_rms_rad", m.integration.residual_rms},
        {"seed_moved", m.integration.seed_moved},
        {"seed_mm", m.integration.seed_i >= 0
                        ? json{m.grid.x(m.integration.seed_i), m.grid.y(m.integration.seed_j)}
                        : json(nullptr)}}},
      {"shape_reference", shape_reference_json(m.bow_warp)},
      {"uncertainty", uncertainty},
      // The figures; pmdd adds the recipe's limits and the verdict.
      {"quality", {{"figures", quality_figures_to_json(m.quality)}}},
      {"decode",
       {{"pixels", m.decode.pixels},
        {"valid", m.decode.valid},
        {"low_modulation", m.decode.low_modulation},
        {"clipped", m.decode.clipped},
        {"order_errors", m.decode.order_errors},
        {"eroded", m.decode.eroded},
        {"extended", m.decode.extended}}},
      {"warnings", m.warnings},
      {"timing_s", {{"decode", m.decode_s}, {"reconstruct", m.reconstruct_s}, {"analyse", m.analyse_s}}}};
  return summary;
}

Status write_summary(const fs::path& dir, json summary, const json& extra) {
  for (auto it = extra.begin(); it != extra.end(); ++it) summary[it.key()] = it.value();
  return write_text_atomic(dir / "summary.json", summary.dump(2) + "\n");
}

}  // namespace

Status write_measurement_files(const fs::path& dir, const MeasurementResult& m, const json& extra) {
  PMD_TRY_ASSIGN(json summary, write_maps(dir, m));
  return write_summary(dir, std::move(summary), extra);
}

namespace {

Expected<StoredMeasurement> read_measurement_unguarded(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return Error{ErrorCode::kNotFound, dir.string(), "no such result directory"};
  const fs::path sfile = dir / "summary.json";
  StoredMeasurement s;
  // Through read_json_file for its bounds on size and nesting.
  PMD_TRY_ASSIGN(s.summary, jf::read_json_file(sfile));
  if (!s.summary.is_object()) return Error{ErrorCode::kFormat, sfile.string(), "not a JSON object"};
  auto in_file = [&](Error e) {
    e.field = sfile.string() + ": " + e.field;
    return e;
  };
  auto fmt = jf::string(s.summary, "format", "");
  if (!fmt.ok()) return in_file(fmt.error());
  if (*fmt != kResultFormat) return Error{ErrorCode::kFormat, sfile.string() + ": format", "must be \"" + std::string(kResultFormat) + "\""};
  auto g = jf::member(s.summary, "grid", "");
  if (!g.ok()) return in_file(g.error());
  auto grid = grid_from_json(**g, "grid");
  if (!grid.ok()) return in_file(grid.error());
  s.grid = *grid;
  auto read = [&](const char* name, double to_internal) -> Expected<Map> {
    auto maps = jf::member(s.summary, "maps", "");
    if (!maps.ok()) return in_file(maps.error());
    auto entry = jf::member(**maps, name, "maps");
    if (!entry.ok()) return in_file(entry.error());
    auto file = jf::string(**entry, "file", std::string("maps.") + name);
    if (!file.ok()) return in_file(file.error());
    if (Status inside = check_inside_directory(*file, std::string("maps.") + name + ".file", "result"); !inside.ok())
      return in_file(inside.error());
    PMD_TRY_ASSIGN(Map m, read_map_tiff(dir / *file, s.grid));
    return scaled(m, to_internal);
  };
  PMD_TRY_ASSIGN(s.height, read("height", 1e-3));
  PMD_TRY_ASSIGN(s.curvature.kx, read("curvature_x", 1e-3));
  PMD_TRY_ASSIGN(s.curvature.ky, read("curvature_y", 1e-3));
  PMD_TRY_ASSIGN(s.curvature.mean, read("mean_curvature", 1e-3));
  s.curvature.gaussian = s.curvature.k1 = s.curvature.k2 = s.curvature.twist = Map(s.grid);
  // The twist gives the principal stresses; a result that lists none has NaN.
  if (s.summary["maps"].is_object() && s.summary["maps"].contains("twist")) {
    PMD_TRY_ASSIGN(s.curvature.twist, read("twist", 1e-3));
  }
  // The curvature uncertainty gives the stress uncertainty; a result
  // without it (stored before, or measured without) gives none.
  if (s.summary["maps"].is_object() && s.summary["maps"].contains("curvature_x_sigma")) {
    PMD_TRY_ASSIGN(s.curvature.u.kx, read("curvature_x_sigma", 1e-3));
    PMD_TRY_ASSIGN(s.curvature.u.ky, read("curvature_y_sigma", 1e-3));
    PMD_TRY_ASSIGN(s.curvature.u.mean, read("mean_curvature_sigma", 1e-3));
  }
  return s;
}

}  // namespace

Expected<StoredMeasurement> read_measurement(const fs::path& dir) {
  return catch_bad_alloc(dir, [&] { return read_measurement_unguarded(dir); });
}

namespace {

// The stress uncertainty maps by name, Pa.
std::array<std::pair<const char*, const Map*>, 3> stress_sigma_maps(const StressMaps& s) {
  return {{{"stress_x_sigma", &s.u.x}, {"stress_y_sigma", &s.u.y}, {"stress_mean_sigma", &s.u.mean}}};
}

}  // namespace

json stress_uncertainty_json(const StressMaps& stress) {
  if (stress.u.empty()) return nullptr;
  json medians = json::object();
  for (const auto& [name, map] : stress_sigma_maps(stress)) medians[name] = number_or_null(map_median(*map) * 1e-6);
  json u{{"median", medians}, {"coverage", "1 sigma"}, {"unit", "MPa"}, {"includes", "pre and post"}};
  if (std::isfinite(stress.u.calibration_x))
    u["calibration"] = {{"correlated", true},
                        {"stress_x_mpa", stress.u.calibration_x * 1e-6},
                        {"stress_y_mpa", stress.u.calibration_y * 1e-6},
                        {"stress_mean_mpa", stress.u.calibration_mean * 1e-6}};
  return u;
}

Status write_stress_files(const fs::path& dir, const Grid& grid, const StressMaps& stress, const Map& height_change_mm,
                          const Map& mean_curvature_change, const StressSummary& sum, const json& extra, const std::vector<NamedMap>& more) {
  PMD_TRY(write_map_tiff(dir / "stress_x.tif", scaled(stress.sigma_x, 1e-6)));
  PMD_TRY(write_map_tiff(dir / "stress_y.tif", scaled(stress.sigma_y, 1e-6)));
  PMD_TRY(write_map_tiff(dir / "stress_mean.tif", scaled(stress.sigma_mean, 1e-6)));
  PMD_TRY(write_map_tiff(dir / "stress_1.tif", scaled(stress.sigma_1, 1e-6)));
  PMD_TRY(write_map_tiff(dir / "stress_2.tif", scaled(stress.sigma_2, 1e-6)));
  PMD_TRY(write_map_tiff(dir / "stress_angle.tif", stress.angle_deg));
  PMD_TRY(write_map_tiff(dir / "height_change.tif", scaled(height_change_mm, 1000.0)));
  PMD_TRY(write_map_tiff(dir / "mean_curvature_change.tif", scaled(mean_curvature_change, 1000.0)));
  // Midline profiles for people and spreadsheets (what a Toho FLX scan gives).
  std::string csv = "axis,position_mm,stress_mpa\n";
  for (const auto& [x, v] : sum.profile_x_mpa) csv += "x," + std::to_string(x) + "," + std::to_string(v) + "\n";
  for (const auto& [y, v] : sum.profile_y_mpa) csv += "y," + std::to_string(y) + "," + std::to_string(v) + "\n";
  PMD_TRY(write_text_atomic(dir / "midline_profiles.csv", csv));
  json maps{{"stress_x", {{"file", "stress_x.tif"}, {"unit", "MPa"}}},
            {"stress_y", {{"file", "stress_y.tif"}, {"unit", "MPa"}}},
            {"stress_mean", {{"file", "stress_mean.tif"}, {"unit", "MPa"}}},
            {"stress_1", {{"file", "stress_1.tif"}, {"unit", "MPa"}}},
            {"stress_2", {{"file", "stress_2.tif"}, {"unit", "MPa"}}},
            {"stress_angle", {{"file", "stress_angle.tif"}, {"unit", "deg"}}},
            {"height_change", {{"file", "height_change.tif"}, {"unit", "um"}}},
            {"mean_curvature_change", {{"file", "mean_curvature_change.tif"}, {"unit", "1/m"}}}};
  for (const NamedMap& m : more) {
    PMD_TRY(write_map_tiff(dir / (m.name + ".tif"), m.values));
    maps[m.name] = {{"file", m.name + ".tif"}, {"unit", m.unit}};
  }
  if (!stress.u.empty())
    for (const auto& [name, map] : stress_sigma_maps(stress)) {
      const std::string file = std::string(name) + ".tif";
      PMD_TRY(write_map_tiff(dir / file, scaled(*map, 1e-6)));
      maps[name] = {{"file", file}, {"unit", "MPa"}};
    }
  const json uncertainty = stress_uncertainty_json(stress);
  json summary{{"format", kResultFormat},
               {"grid", grid_to_json(grid)},
               {"maps", maps},
               {"uncertainty", uncertainty},
               {"metrics",
                {{"stress_mean_mpa", number_or_null(sum.stress_mean_mpa)},
                 {"stress_x_center_mpa", number_or_null(sum.stress_x_center_mpa)},
                 {"stress_y_center_mpa", number_or_null(sum.stress_y_center_mpa)},
                 {"stress_mean_center_mpa", number_or_null(sum.stress_mean_center_mpa)},
                 {"stress_x_mean_mpa", number_or_null(sum.stress_x_mean_mpa)},
                 {"stress_y_mean_mpa", number_or_null(sum.stress_y_mean_mpa)},
                 {"stress_mean_std_mpa", number_or_null(sum.stress_mean_std_mpa)},
                 {"valid_samples", sum.valid_samples}}},
               {"profiles", {{"stress_x_along_x_mpa", profile_json(sum.profile_x_mpa)},
                             {"stress_y_along_y_mpa", profile_json(sum.profile_y_mpa)}}}};
  for (auto it = extra.begin(); it != extra.end(); ++it) summary[it.key()] = it.value();
  return write_text_atomic(dir / "summary.json", summary.dump(2) + "\n");
}

namespace {

json verification_to_json(const VerificationInputs& in, const SphereVerification& v) {
  return {{"format", "pmd-verification"},
          {"version", 1},
          {"date", in.date},
          {"calibration", {{"file", in.calibration_file}, {"sha256", in.calibration_sha256}}},
          {"screen_sag_compensation", in.screen_sag_compensation},
          {"reference", {{"radius_mm", in.radius_mm}, {"diameter_mm", in.diameter_mm}}},
          {"edge_exclusion_mm", in.edge_exclusion_mm},
          {"tolerance",
           {{"max_radius_error_pct", in.tolerance.max_radius_error_pct},
            {"max_pv_um", in.tolerance.max_pv_um},
            {"max_rms_um", in.tolerance.max_rms_um}}},
          {"measured",
           {{"radius_mm", v.fit.radius_mm},
            {"radius_error_mm", v.radius_error_mm},
            {"radius_error_pct", v.radius_error_pct},
            {"residual_pv_um", v.pv_um},
            {"residual_rms_um", v.rms_um},
            {"samples", v.fit.samples}}},
          {"residual_map", {{"file", "sphere_residual.tif"}, {"unit", "um"}, {"picture", in.picture ? json("sphere_residual.png") : json(nullptr)}}},
          {"passed", v.passed()},
          {"failures", v.failures},
          {"exceeded", v.exceeded}};
}

}  // namespace

Status write_verification_result(const fs::path& dir, const MeasurementResult& m, const json& extra, const VerificationInputs& in,
                                 const SphereVerification& v) {
  PMD_TRY_ASSIGN(json summary, write_maps(dir, m));
  const json vj = verification_to_json(in, v);
  PMD_TRY(write_text_atomic(dir / "verification.json", vj.dump(2) + "\n"));
  Map residual_um = v.residual_mm;  // a result directory's maps are in um (summary.json)
  for (double& z : residual_um.v) z *= 1000.0;
  PMD_TRY(write_map_tiff(dir / "sphere_residual.tif", residual_um));
  // Listed with the measurement's maps, so that whatever reads a result
  // (pmd-lab, the API's FetchMap) finds it as it finds the height.
  summary["maps"]["sphere_residual"] = {{"file", "sphere_residual.tif"}, {"unit", "um"}};
  summary["verification"] = vj;
  return write_summary(dir, std::move(summary), extra);
}

Expected<std::vector<ResultMap>> list_result_maps(const fs::path& dir) {
  std::vector<ResultMap> out;
  for (const char* sub : {"", "stress", "study"}) {
    const fs::path file = dir / sub / "summary.json";
    if (*sub != 0 && !fs::exists(file)) continue;
    PMD_TRY_ASSIGN(nlohmann::json s, jf::read_json_file(file));
    // A capture (a capture-only recipe's result) has frames and no maps.
    if (*sub == 0 && s.is_object() && s.value("capture_only", false)) return out;
    PMD_TRY_ASSIGN(const nlohmann::json* g, jf::member(s, "grid", file.string()));
    PMD_TRY_ASSIGN(Grid grid, grid_from_json(*g, file.string() + ".grid"));
    PMD_TRY_ASSIGN(const nlohmann::json* maps, jf::member(s, "maps", file.string()));
    if (!maps->is_object()) return Error{ErrorCode::kFormat, file.string() + ".maps", "must be an object"};
    for (const auto& [name, m] : maps->items()) {
      PMD_TRY_ASSIGN(std::string f, jf::string(m, "file", file.string() + ".maps." + name));
      if (f.find('/') != std::string::npos || f == "..") return Error{ErrorCode::kFormat, file.string() + ".maps." + name, "bad file name"};
      std::string unit;
      if (m.contains("unit") && m["unit"].is_string()) unit = m["unit"].get<std::string>();
      out.push_back({name, unit, dir / sub / f, grid});
    }
  }
  return out;
}

std::vector<fs::path> list_result_frames(const fs::path& dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir / "frames", ec))
    if (e.is_regular_file() && e.path().extension() == ".png") out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

namespace {
constexpr const char* kFileList = "files.json";
constexpr const char* kFileListFormat = "pmd-result-files/1";
}  // namespace

Status write_result_file_list(const fs::path& dir, const ResultChecksum& crc32c) {
  json files = json::object();
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (!it->is_regular_file()) continue;
    const std::string rel = it->path().lexically_relative(dir).generic_string();
    if (rel == kFileList) continue;
    PMD_TRY_ASSIGN(const std::string bytes, read_text(it->path()));
    files[rel] = {{"bytes", bytes.size()}, {"crc32c", crc32c(bytes)}};
  }
  if (ec) return Error{ErrorCode::kIo, dir.string(), "cannot list: " + ec.message()};
  return write_text_atomic(dir / kFileList, json{{"format", kFileListFormat}, {"files", files}}.dump(1) + "\n");
}

Expected<std::map<std::string, ResultFile>> read_result_file_list(const fs::path& dir) {
  std::map<std::string, ResultFile> out;
  const fs::path file = dir / kFileList;
  std::error_code ec;
  if (!fs::exists(file, ec)) return out;
  PMD_TRY_ASSIGN(const json doc, jf::read_json_file(file));
  PMD_TRY_ASSIGN(const std::string format, jf::string(doc, "format", file.string()));
  if (format != kFileListFormat) return Error{ErrorCode::kFormat, file.string() + ".format", "\"" + format + "\" is not " + kFileListFormat};
  PMD_TRY_ASSIGN(const json* files, jf::member(doc, "files", file.string()));
  if (!files->is_object()) return Error{ErrorCode::kFormat, file.string() + ".files", "must be an object"};
  for (const auto& [name, f] : files->items()) {
    const json* bytes = jf::optional_member(f, "bytes");
    const json* crc = jf::optional_member(f, "crc32c");
    if (bytes == nullptr || crc == nullptr || !bytes->is_number_unsigned() || !crc->is_number_unsigned() ||
        crc->get<std::uint64_t>() > 0xFFFFFFFFu)
      return Error{ErrorCode::kFormat, file.string() + ".files." + name, "must be {\"bytes\": N, \"crc32c\": N}"};
    out[name] = {bytes->get<std::uint64_t>(), static_cast<std::uint32_t>(crc->get<std::uint64_t>())};
  }
  return out;
}

Expected<std::string> read_summary_text(const fs::path& dir) { return read_text(dir / "summary.json"); }

Expected<nlohmann::json> read_summary(const fs::path& dir) { return jf::read_json_file(dir / "summary.json"); }

Status add_to_summary(const fs::path& dir, const std::string& key, const nlohmann::json& block) {
  PMD_TRY_ASSIGN(nlohmann::json summary, read_summary(dir));
  summary[key] = block;
  return write_text_atomic(dir / "summary.json", summary.dump(2) + "\n");
}

Expected<StoredVerification> read_verification(const fs::path& dir) {
  const fs::path file = dir / "verification.json";
  StoredVerification v;
  PMD_TRY_ASSIGN(v.json_text, read_text(file));
  PMD_TRY_ASSIGN(const nlohmann::json doc, jf::parse_json_text(v.json_text, file.string()));
  try {
    const nlohmann::json& m = doc.at("measured");
    v.calibration_sha256 = doc.at("calibration").at("sha256").get<std::string>();
    v.passed = doc.at("passed").get<bool>();
    v.nominal_radius_mm = doc.at("reference").at("radius_mm").get<double>();
    v.measured_radius_mm = m.at("radius_mm").get<double>();
    v.radius_error_pct = m.at("radius_error_pct").get<double>();
    v.residual_pv_um = m.at("residual_pv_um").get<double>();
    v.residual_rms_um = m.at("residual_rms_um").get<double>();
    v.nodes = m.at("samples").get<std::uint64_t>();
    for (const auto& name : doc.at("exceeded")) v.exceeded.push_back(name.get<std::string>());
  } catch (const nlohmann::json::exception& e) {
    return Error{ErrorCode::kFormat, file.string(), e.what()};
  }
  return v;
}

}  // namespace pmd
