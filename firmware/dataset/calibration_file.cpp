#include "dataset/calibration_file.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <iomanip>
#include <sstream>

#include <Eigen/LU>
#include <openssl/evp.h>

#include "dataset/dataset.hpp"
#include "dataset/files.hpp"
#include "json/json_fields.hpp"
#include "json/model_json.hpp"
#include "dataset/paths.hpp"

namespace pmd {

namespace fs = std::filesystem;
using nlohmann::json;

// ---------------------------------------------------------------- hashes

namespace {

std::string hex(const unsigned char* d, unsigned n) {
  static const char* digits = "0123456789abcdef";
  std::string s;
  s.reserve(2 * n);
  for (unsigned i = 0; i < n; ++i) {
    s.push_back(digits[d[i] >> 4]);
    s.push_back(digits[d[i] & 15]);
  }
  return s;
}

struct MdCtx {
  EVP_MD_CTX* ctx = EVP_MD_CTX_new();
  ~MdCtx() { EVP_MD_CTX_free(ctx); }
  MdCtx() = default;
  MdCtx(const MdCtx&) = delete;
  MdCtx& operator=(const MdCtx&) = delete;
};

bool is_hash(const std::string& s) {
  return s.size() == 64 && std::all_of(s.begin(), s.end(), [](char ch) { return (ch >= '0' && ch <= '9') || (ch >= 'a' && ch <= 'f'); });
}

}  // namespace

Expected<std::string> sha256_bytes(const std::string& bytes) {
  MdCtx c;
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned n = 0;
  if (!c.ctx || EVP_DigestInit_ex(c.ctx, EVP_sha256(), nullptr) != 1 ||
      EVP_DigestUpdate(c.ctx, bytes.data(), bytes.size()) != 1 || EVP_DigestFinal_ex(c.ctx, md, &n) != 1)
    return Error{ErrorCode::kInternal, "sha256", "OpenSSL digest failed"};
  return hex(md, n);
}

Expected<std::string> sha256_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Error{ErrorCode::kNotFound, path.string(), "cannot open for hashing"};
  MdCtx c;
  if (!c.ctx || EVP_DigestInit_ex(c.ctx, EVP_sha256(), nullptr) != 1)
    return Error{ErrorCode::kInternal, "sha256", "OpenSSL digest failed"};
  std::vector<char> buf(1 << 16);
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    const std::streamsize got = in.gcount();
    if (got > 0 && EVP_DigestUpdate(c.ctx, buf.data(), static_cast<std::size_t>(got)) != 1)
      return Error{ErrorCode::kInternal, "sha256", "OpenSSL digest failed"};
  }
  if (in.bad()) return Error{ErrorCode::kIo, path.string(), "read error while hashing"};
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned n = 0;
  if (EVP_DigestFinal_ex(c.ctx, md, &n) != 1) return Error{ErrorCode::kInternal, "sha256", "OpenSSL digest failed"};
  return hex(md, n);
}

Expected<std::string> sha256_dataset(const fs::path& dir) {
  PMD_TRY_ASSIGN(const json j, jf::read_json_file(dir / "dataset.json"));
  std::vector<std::string> files{"dataset.json"};
  if (const json* fr = jf::optional_member(j, "frames"); fr && fr->is_array())
    for (std::size_t i = 0; i < fr->size(); ++i) {
      const json& f = (*fr)[i];
      if (!f.is_object() || !f.contains("file") || !f["file"].is_string()) continue;
      const std::string file = f["file"].get<std::string>();
      // Hashing reads the file: it must be one of the dataset's own.
      if (Status inside = check_inside_directory(file, jf::index("frames", i) + ".file", "dataset"); !inside.ok())
        return Error{inside.error().code, (dir / "dataset.json").string() + ": " + inside.error().field,
                     inside.error().reason};
      files.push_back(file);
    }
  std::sort(files.begin(), files.end());
  files.erase(std::unique(files.begin(), files.end()), files.end());
  std::string listing;
  for (const std::string& f : files) {
    PMD_TRY_ASSIGN(std::string h, sha256_file(dir / f));
    listing += h + "  " + f + "\n";
  }
  return sha256_bytes(listing);
}

std::string iso8601_utc(std::chrono::system_clock::time_point t) {
  const std::time_t tt = std::chrono::system_clock::to_time_t(t);
  std::tm tm{};
  gmtime_r(&tt, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::optional<std::chrono::system_clock::time_point> parse_iso8601_utc(const std::string& s) {
  int Y = 0, M = 0, D = 0, h = 0, m = 0, sec = 0;
  char z = 0;
  if (std::sscanf(s.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d%c", &Y, &M, &D, &h, &m, &sec, &z) != 7 || z != 'Z' ||
      s.size() != 20)
    return std::nullopt;
  if (M < 1 || M > 12 || D < 1 || D > 31 || h > 23 || m > 59 || sec > 60 || Y < 1970) return std::nullopt;
  std::tm tm{};
  tm.tm_year = Y - 1900;
  tm.tm_mon = M - 1;
  tm.tm_mday = D;
  tm.tm_hour = h;
  tm.tm_min = m;
  tm.tm_sec = sec;
  const std::time_t tt = timegm(&tm);
  if (tt == static_cast<std::time_t>(-1)) return std::nullopt;
  return std::chrono::system_clock::from_time_t(tt);
}

// ---------------------------------------------------------------- shared blocks

namespace {

json sources_json(const std::vector<SourceRecord>& v) {
  json a = json::array();
  for (const SourceRecord& s : v) a.push_back({{"role", s.role}, {"path", s.path}, {"sha256", s.sha256}});
  return a;
}

Expected<std::vector<SourceRecord>> sources_from(const json& j, const std::string& p) {
  std::vector<SourceRecord> out;
  PMD_TRY_ASSIGN(const json* a, jf::member(j, "sources", p));
  const std::string path = jf::join(p, "sources");
  if (!a->is_array()) return Error{ErrorCode::kFormat, path, "must be an array"};
  for (std::size_t i = 0; i < a->size(); ++i) {
    const std::string q = jf::index(path, i);
    SourceRecord s;
    PMD_TRY_ASSIGN(s.role, jf::string((*a)[i], "role", q));
    PMD_TRY_ASSIGN(s.path, jf::string((*a)[i], "path", q));
    PMD_TRY_ASSIGN(s.sha256, jf::string((*a)[i], "sha256", q));
    if (!is_hash(s.sha256)) return Error{ErrorCode::kFormat, q + ".sha256", "must be 64 lower-case hex digits"};
    out.push_back(std::move(s));
  }
  return out;
}

json std_json(const IntrinsicsStdRecord& s) {
  return {{"fx", s.fx}, {"fy", s.fy}, {"cx", s.cx}, {"cy", s.cy},
          {"k1", s.dist[0]}, {"k2", s.dist[1]}, {"p1", s.dist[2]}, {"p2", s.dist[3]}, {"k3", s.dist[4]}};
}

Expected<double> non_negative(const json& j, const std::string& key, const std::string& p) {
  PMD_TRY_ASSIGN(double v, jf::number(j, key, p));
  if (v < 0) return Error{ErrorCode::kFormat, jf::join(p, key), "must be >= 0"};
  return v;
}

Expected<IntrinsicsStdRecord> std_from(const json& j, const std::string& key, const std::string& p) {
  PMD_TRY_ASSIGN(const json* s, jf::member(j, key, p));
  const std::string q = jf::join(p, key);
  IntrinsicsStdRecord r;
  PMD_TRY_ASSIGN(r.fx, non_negative(*s, "fx", q));
  PMD_TRY_ASSIGN(r.fy, non_negative(*s, "fy", q));
  PMD_TRY_ASSIGN(r.cx, non_negative(*s, "cx", q));
  PMD_TRY_ASSIGN(r.cy, non_negative(*s, "cy", q));
  const char* names[5] = {"k1", "k2", "p1", "p2", "k3"};
  for (std::size_t k = 0; k < 5; ++k) {
    PMD_TRY_ASSIGN(r.dist[k], non_negative(*s, names[k], q));
  }
  return r;
}

// "views": [{"image", "board_mm": [x y z ...], "pixel": [u v ...], "R", "t_mm"}]
// Flat lists keep a 25-view file small and readable by any JSON tool.
json views_json(const std::vector<BoardViewRecord>& v) {
  json a = json::array();
  for (const BoardViewRecord& r : v) {
    json board = json::array(), pixel = json::array();
    for (const Eigen::Vector3d& b : r.board_mm) board.insert(board.end(), {b.x(), b.y(), b.z()});
    for (const Eigen::Vector2d& q : r.pixel) pixel.insert(pixel.end(), {q.x(), q.y()});
    a.push_back({{"image", r.image}, {"board_mm", board}, {"pixel", pixel}, {"R", jf::to_json(r.R)},
                 {"t_mm", jf::to_json(r.t_mm)}});
  }
  return a;
}

Expected<std::vector<BoardViewRecord>> views_from(const json& j) {
  std::vector<BoardViewRecord> out;
  PMD_TRY_ASSIGN(const json* a, jf::member(j, "views", ""));
  if (!a->is_array()) return Error{ErrorCode::kFormat, "views", "must be an array"};
  for (std::size_t i = 0; i < a->size(); ++i) {
    const std::string q = jf::index("views", i);
    const json& e = (*a)[i];
    BoardViewRecord r;
    PMD_TRY_ASSIGN(r.image, jf::string(e, "image", q));
    PMD_TRY_ASSIGN(const std::vector<double> board, jf::number_list(e, "board_mm", q));
    PMD_TRY_ASSIGN(const std::vector<double> pixel, jf::number_list(e, "pixel", q));
    if (board.size() % 3 != 0) return Error{ErrorCode::kFormat, q + ".board_mm", "must hold x y z per corner"};
    if (pixel.size() % 2 != 0) return Error{ErrorCode::kFormat, q + ".pixel", "must hold u v per corner"};
    if (board.size() / 3 != pixel.size() / 2)
      return Error{ErrorCode::kFormat, q + ".pixel",
                   std::to_string(pixel.size() / 2) + " corners for " + std::to_string(board.size() / 3) + " in board_mm"};
    for (std::size_t k = 0; k < board.size(); k += 3) r.board_mm.emplace_back(board[k], board[k + 1], board[k + 2]);
    for (std::size_t k = 0; k < pixel.size(); k += 2) r.pixel.emplace_back(pixel[k], pixel[k + 1]);
    PMD_TRY_ASSIGN(r.R, jf::matrix3(e, "R", q));
    // A joint refinement starts from this pose: a matrix that is not a
    // rotation would start it from nonsense.
    if ((r.R.transpose() * r.R - Eigen::Matrix3d::Identity()).norm() > 1e-6 || r.R.determinant() < 0)
      return Error{ErrorCode::kFormat, q + ".R", "must be a rotation matrix (orthonormal, determinant +1)"};
    PMD_TRY_ASSIGN(r.t_mm, jf::vector3(e, "t_mm", q));
    out.push_back(std::move(r));
  }
  return out;
}

json residual_json(const ResidualRecord& r) {
  return {{"count", r.count}, {"rms_mm", r.rms_mm}, {"rms_px", r.rms_px}, {"median_mm", r.median_mm},
          {"p95_mm", r.p95_mm}, {"max_mm", r.max_mm}};
}

Expected<ResidualRecord> residual_from(const json& j, const std::string& key, const std::string& p) {
  PMD_TRY_ASSIGN(const json* s, jf::member(j, key, p));
  const std::string q = jf::join(p, key);
  ResidualRecord r;
  PMD_TRY_ASSIGN(int n, jf::integer(*s, "count", q));
  if (n < 0) return Error{ErrorCode::kFormat, q + ".count", "must be >= 0"};
  r.count = static_cast<std::size_t>(n);
  PMD_TRY_ASSIGN(r.rms_mm, non_negative(*s, "rms_mm", q));
  PMD_TRY_ASSIGN(r.rms_px, non_negative(*s, "rms_px", q));
  PMD_TRY_ASSIGN(r.median_mm, non_negative(*s, "median_mm", q));
  PMD_TRY_ASSIGN(r.p95_mm, non_negative(*s, "p95_mm", q));
  PMD_TRY_ASSIGN(r.max_mm, non_negative(*s, "max_mm", q));
  return r;
}

// Field "created", unprefixed: the reader names the file once, for every
// error of its body alike.
Expected<std::string> created_from(const json& j) {
  PMD_TRY_ASSIGN(std::string c, jf::string(j, "created", ""));
  if (!parse_iso8601_utc(c))
    return Error{ErrorCode::kFormat, "created", "must be an ISO 8601 UTC time like 2025-11-20T14:03:07Z"};
  return c;
}

Error prefixed(Error e, const std::string& file) {
  if (!e.field.empty() && e.field.front() == '.') e.field.erase(0, 1);
  e.field = e.field.empty() ? file : file + ": " + e.field;
  return e;
}

json board_json(const BoardRecord& b) {
  if (b.type == "charuco")
    return {{"type", b.type},           {"squares_x", b.squares_x}, {"squares_y", b.squares_y},
            {"square_mm", b.square_mm}, {"marker_mm", b.marker_mm}, {"dictionary", b.dictionary}};
  return {{"type", b.type}, {"cols", b.cols}, {"rows", b.rows}, {"square_mm", b.square_mm}};
}

// "type" is absent in a camera.json from before ChArUco boards: a checkerboard.
Expected<BoardRecord> board_from(const json& b) {
  BoardRecord r;
  PMD_TRY_ASSIGN(r.type, jf::string_or(b, "type", "board", std::string("checkerboard")));
  PMD_TRY_ASSIGN(r.square_mm, jf::number(b, "square_mm", "board"));
  if (r.type == "checkerboard") {
    PMD_TRY_ASSIGN(r.cols, jf::integer(b, "cols", "board"));
    PMD_TRY_ASSIGN(r.rows, jf::integer(b, "rows", "board"));
  } else if (r.type == "charuco") {
    PMD_TRY_ASSIGN(r.squares_x, jf::integer(b, "squares_x", "board"));
    PMD_TRY_ASSIGN(r.squares_y, jf::integer(b, "squares_y", "board"));
    PMD_TRY_ASSIGN(r.marker_mm, jf::number(b, "marker_mm", "board"));
    PMD_TRY_ASSIGN(r.dictionary, jf::string(b, "dictionary", "board"));
  } else {
    return Error{ErrorCode::kFormat, "board.type", "is \"" + r.type + "\", expected \"checkerboard\" or \"charuco\""};
  }
  return r;
}

}  // namespace

// ---------------------------------------------------------------- camera.json

json camera_file_to_json(const CameraFile& c) {
  json images = json::array();
  for (const BoardImageRecord& i : c.images) {
    json e{{"file", i.file}, {"detected", i.detected}};
    e["rms_px"] = i.detected ? json(i.rms_px) : json(nullptr);
    images.push_back(e);
  }
  json out{{"format", kCameraFileFormat},
              {"width", c.camera.width},
              {"height", c.camera.height},
              {"K", jf::to_json(c.camera.K)},
              {"dist", json::array({c.camera.dist[0], c.camera.dist[1], c.camera.dist[2], c.camera.dist[3], c.camera.dist[4]})},
              {"rms_px", c.rms_px},
              {"std", std_json(c.std)},
              {"board", board_json(c.board)},
              {"images", images},
              {"views", views_json(c.views)},
              {"sources", sources_json(c.sources)},
              {"warnings", c.warnings}};
  if (c.fit)
    out["fit"] = {{"square_pixels", c.fit->square_pixels},
                  {"fix_k3", c.fit->fix_k3},
                  {"fix_tangential", c.fit->fix_tangential}};
  // "created" is optional in camera.json; an empty one would not read back
  // (found by fuzz_camera_json).
  if (!c.created.empty()) out["created"] = c.created;
  return out;
}

Expected<CameraFile> camera_file_from_json(const json& j, const std::string& file) {
  auto body = [&]() -> Expected<CameraFile> {
    CameraFile c;
    PMD_TRY_ASSIGN(std::string fmt, jf::string(j, "format", ""));
    if (fmt != kCameraFileFormat)
      return Error{ErrorCode::kFormat, "format", "is \"" + fmt + "\", expected \"" + kCameraFileFormat + "\""};
    PMD_TRY_ASSIGN(c.camera, camera_from_json(j, "", PoseRequirement::kOptional));
    PMD_TRY_ASSIGN(c.rms_px, non_negative(j, "rms_px", ""));
    PMD_TRY_ASSIGN(c.std, std_from(j, "std", ""));
    if (const json* b = jf::optional_member(j, "board")) {
      PMD_TRY_ASSIGN(c.board, board_from(*b));
    }
    if (const json* f = jf::optional_member(j, "fit")) {
      CameraFitRecord r;
      PMD_TRY_ASSIGN(r.square_pixels, jf::boolean_or(*f, "square_pixels", "fit", false));
      PMD_TRY_ASSIGN(r.fix_k3, jf::boolean_or(*f, "fix_k3", "fit", false));
      PMD_TRY_ASSIGN(r.fix_tangential, jf::boolean_or(*f, "fix_tangential", "fit", false));
      c.fit = r;
    }
    if (const json* im = jf::optional_member(j, "images"); im && im->is_array())
      for (std::size_t i = 0; i < im->size(); ++i) {
        const std::string q = jf::index("images", i);
        BoardImageRecord r;
        PMD_TRY_ASSIGN(r.file, jf::string((*im)[i], "file", q));
        PMD_TRY_ASSIGN(r.detected, jf::boolean_or((*im)[i], "detected", q, false));
        PMD_TRY_ASSIGN(r.rms_px, jf::number_or((*im)[i], "rms_px", q, 0.0));
        c.images.push_back(r);
      }
    if (jf::optional_member(j, "views")) {
      PMD_TRY_ASSIGN(c.views, views_from(j));
    }
    if (jf::optional_member(j, "sources")) {
      PMD_TRY_ASSIGN(c.sources, sources_from(j, ""));
    }
    if (jf::optional_member(j, "created")) {
      PMD_TRY_ASSIGN(c.created, created_from(j));
    }
    return c;
  };
  auto r = body();
  if (!r.ok()) {
    // created_from() names the file already.
    Error e = r.error();
    if (e.field.rfind(file, 0) != 0) e = prefixed(e, file);
    return e;
  }
  return r;
}

Status write_camera_file(const fs::path& path, const CameraFile& c) {
  return write_text_atomic(path, camera_file_to_json(c).dump(2) + "\n");
}

Expected<CameraFile> read_camera_file(const fs::path& path) {
  return catch_bad_alloc(path, [&]() -> Expected<CameraFile> {
    PMD_TRY_ASSIGN(json j, jf::read_json_file(path));
    return camera_file_from_json(j, path.string());
  });
}

// ---------------------------------------------------------------- calibration.json

json calibration_to_json(const CalibrationFile& c) {
  json cam = camera_to_json(c.camera);
  if (!c.has_stage) {
    cam.erase("R_wc");
    cam.erase("t_wc_mm");
  }
  json mirrors = json::array();
  for (const MirrorRecord& m : c.mirrors)
    mirrors.push_back({{"dataset", m.dataset},
                       {"normal_c", jf::to_json(m.normal_c)},
                       {"distance_mm", m.distance_mm},
                       {"normal_std_deg", m.normal_std_deg},
                       {"distance_std_mm", m.distance_std_mm},
                       {"residuals", residual_json(m.residuals)}});
  json stage = nullptr;
  if (c.stage) {
    const StageRecord& s = *c.stage;
    stage = {{"dataset", s.dataset},
             {"flat_thickness_mm", s.flat_thickness_mm},
             {"orientation", s.orientation},
             {"edge_diameter_mm", s.edge_diameter_mm},
             {"edge_rms_mm", s.edge_rms_mm},
             {"residuals", residual_json(s.residuals)}};
  }
  json unc{{"camera", {{"rms_px", c.camera_rms_px}, {"std", std_json(c.camera_std)}}},
           {"screen",
            {{"rotation_std_deg", jf::to_json(c.screen_rotation_std_deg)},
             {"translation_std_mm", jf::to_json(c.screen_translation_std_mm)}}},
           {"sigma0_mm", c.sigma0_mm}};
  if (c.stage)
    unc["stage"] = {{"normal_std_deg", c.stage->flat_normal_std_deg},
                    {"distance_std_mm", c.stage->flat_distance_std_mm},
                    {"centre_std_mm", c.stage->centre_std_mm},
                    {"orientation_std_deg", c.stage->orientation_std_deg}};
  return json{{"format", kCalibrationFileFormat},
              {"camera", cam},
              {"screen", screen_to_json(c.screen)},
              {"mirrors", mirrors},
              {"stage", stage},
              {"uncertainty", unc},
              {"residuals",
               {{"all_poses", residual_json(c.residuals)},
                {"without_sag", residual_json(c.residuals_without_sag)},
                {"sag_pv_mm", c.sag_pv_mm}}},
              {"sources", sources_json(c.sources)},
              {"created", c.created},
              {"software", c.software},
              {"method", c.method},
              {"warnings", c.warnings}};
}

Expected<CalibrationFile> calibration_from_json(const json& j, const std::string& file) {
  auto body = [&]() -> Expected<CalibrationFile> {
    CalibrationFile c;
    PMD_TRY_ASSIGN(std::string fmt, jf::string(j, "format", ""));
    if (fmt != kCalibrationFileFormat)
      return Error{ErrorCode::kFormat, "format",
                   "is \"" + fmt + "\", expected \"" + kCalibrationFileFormat + "\" (an older or newer calibration?)"};
    PMD_TRY_ASSIGN(const json* cam, jf::member(j, "camera", ""));
    PMD_TRY_ASSIGN(c.camera, camera_from_json(*cam, "camera", PoseRequirement::kOptional));
    c.has_stage = jf::optional_member(*cam, "R_wc") != nullptr;
    PMD_TRY_ASSIGN(const json* scr, jf::member(j, "screen", ""));
    PMD_TRY_ASSIGN(c.screen, screen_from_json(*scr, "screen", PoseRequirement::kRequired));
    PMD_TRY_ASSIGN(const json* mir, jf::member(j, "mirrors", ""));
    if (!mir->is_array()) return Error{ErrorCode::kFormat, "mirrors", "must be an array"};
    if (mir->size() < 3) return Error{ErrorCode::kFormat, "mirrors", "a calibration needs at least 3 mirror poses"};
    for (std::size_t i = 0; i < mir->size(); ++i) {
      const std::string q = jf::index("mirrors", i);
      const json& m = (*mir)[i];
      MirrorRecord r;
      PMD_TRY_ASSIGN(r.dataset, jf::string(m, "dataset", q));
      PMD_TRY_ASSIGN(r.normal_c, jf::vector3(m, "normal_c", q));
      if (std::abs(r.normal_c.norm() - 1.0) > 1e-6) return Error{ErrorCode::kFormat, q + ".normal_c", "must be a unit vector"};
      PMD_TRY_ASSIGN(r.distance_mm, jf::number(m, "distance_mm", q));
      if (!(r.distance_mm > 0)) return Error{ErrorCode::kFormat, q + ".distance_mm", "must be > 0"};
      PMD_TRY_ASSIGN(r.normal_std_deg, non_negative(m, "normal_std_deg", q));
      PMD_TRY_ASSIGN(r.distance_std_mm, non_negative(m, "distance_std_mm", q));
      PMD_TRY_ASSIGN(r.residuals, residual_from(m, "residuals", q));
      c.mirrors.push_back(r);
    }
    PMD_TRY_ASSIGN(const json* unc, jf::member(j, "uncertainty", ""));
    PMD_TRY_ASSIGN(const json* uc, jf::member(*unc, "camera", "uncertainty"));
    PMD_TRY_ASSIGN(c.camera_rms_px, non_negative(*uc, "rms_px", "uncertainty.camera"));
    PMD_TRY_ASSIGN(c.camera_std, std_from(*uc, "std", "uncertainty.camera"));
    PMD_TRY_ASSIGN(const json* us, jf::member(*unc, "screen", "uncertainty"));
    PMD_TRY_ASSIGN(c.screen_rotation_std_deg, jf::vector3(*us, "rotation_std_deg", "uncertainty.screen"));
    PMD_TRY_ASSIGN(c.screen_translation_std_mm, jf::vector3(*us, "translation_std_mm", "uncertainty.screen"));
    if (c.screen_rotation_std_deg.minCoeff() < 0 || c.screen_translation_std_mm.minCoeff() < 0)
      return Error{ErrorCode::kFormat, "uncertainty.screen", "standard deviations must be >= 0"};
    PMD_TRY_ASSIGN(c.sigma0_mm, non_negative(*unc, "sigma0_mm", "uncertainty"));
    if (const json* st = jf::optional_member(j, "stage")) {
      if (!c.has_stage)
        return Error{ErrorCode::kFormat, "camera.R_wc", "missing although a stage block is present"};
      StageRecord s;
      PMD_TRY_ASSIGN(s.dataset, jf::string(*st, "dataset", "stage"));
      PMD_TRY_ASSIGN(s.flat_thickness_mm, non_negative(*st, "flat_thickness_mm", "stage"));
      PMD_TRY_ASSIGN(s.orientation, jf::string(*st, "orientation", "stage"));
      if (s.orientation != "notch" && s.orientation != "fiducials")
        return Error{ErrorCode::kFormat, "stage.orientation", "must be \"notch\" or \"fiducials\""};
      PMD_TRY_ASSIGN(s.edge_diameter_mm, non_negative(*st, "edge_diameter_mm", "stage"));
      PMD_TRY_ASSIGN(s.edge_rms_mm, non_negative(*st, "edge_rms_mm", "stage"));
      PMD_TRY_ASSIGN(s.residuals, residual_from(*st, "residuals", "stage"));
      PMD_TRY_ASSIGN(const json* ust, jf::member(*unc, "stage", "uncertainty"));
      PMD_TRY_ASSIGN(s.flat_normal_std_deg, non_negative(*ust, "normal_std_deg", "uncertainty.stage"));
      PMD_TRY_ASSIGN(s.flat_distance_std_mm, non_negative(*ust, "distance_std_mm", "uncertainty.stage"));
      PMD_TRY_ASSIGN(s.centre_std_mm, non_negative(*ust, "centre_std_mm", "uncertainty.stage"));
      PMD_TRY_ASSIGN(s.orientation_std_deg, non_negative(*ust, "orientation_std_deg", "uncertainty.stage"));
      c.stage = s;
    }
    PMD_TRY_ASSIGN(const json* res, jf::member(j, "residuals", ""));
    PMD_TRY_ASSIGN(c.residuals, residual_from(*res, "all_poses", "residuals"));
    PMD_TRY_ASSIGN(c.residuals_without_sag, residual_from(*res, "without_sag", "residuals"));
    PMD_TRY_ASSIGN(c.sag_pv_mm, non_negative(*res, "sag_pv_mm", "residuals"));
    PMD_TRY_ASSIGN(c.sources, sources_from(j, ""));
    if (c.sources.empty()) return Error{ErrorCode::kFormat, "sources", "must list the datasets the calibration came from"};
    PMD_TRY_ASSIGN(c.created, created_from(j));
    PMD_TRY_ASSIGN(c.software, jf::string_or(j, "software", "", ""));
    if (const json* m = jf::optional_member(j, "method")) c.method = *m;
    if (const json* w = jf::optional_member(j, "warnings"); w && w->is_array())
      for (const json& s : *w)
        if (s.is_string()) c.warnings.push_back(s.get<std::string>());
    return c;
  };
  auto r = body();
  if (!r.ok()) return prefixed(r.error(), file);
  return r;
}

Status write_calibration_file(const fs::path& path, const CalibrationFile& c) {
  // Never write what would not read back.
  const json j = calibration_to_json(c);
  auto back = calibration_from_json(j, path.string());
  if (!back.ok()) return Error{ErrorCode::kInternal, back.error().field, "refusing to write: " + back.error().reason};
  return write_text_atomic(path, j.dump(2) + "\n");
}

Expected<CalibrationFile> read_calibration_file(const fs::path& path) {
  return catch_bad_alloc(path, [&]() -> Expected<CalibrationFile> {
    PMD_TRY_ASSIGN(json j, jf::read_json_file(path));
    return calibration_from_json(j, path.string());
  });
}

Status check_calibration(const CalibrationFile& c, const std::string& file, const CalibrationPolicy& p) {
  const auto created = parse_iso8601_utc(c.created);
  if (!created) return Error{ErrorCode::kFormat, file + ": created", "not an ISO 8601 UTC time"};
  const double age_days = std::chrono::duration<double>(p.now - *created).count() / 86400.0;
  if (age_days < -1.0 / 24.0)
    return Error{ErrorCode::kInvalidArgument, file + ": created",
                 c.created + " lies in the future: the clock or the file is wrong"};
  if (p.max_age_days && age_days > *p.max_age_days) {
    std::ostringstream os;
    os << std::fixed << std::setprecision(1) << c.created << " is " << age_days << " days old, the limit is "
       << *p.max_age_days << " days: the calibration is stale, recalibrate (docs/calibration.md)";
    return Error{ErrorCode::kInvalidArgument, file + ": created", os.str()};
  }
  if (p.require_stage && !c.has_stage)
    return Error{ErrorCode::kInvalidArgument, file + ": camera.R_wc",
                 "the calibration has no measured stage frame: run pmd-lab calibrate screen with --stage"};
  if (p.verify_sources)
    for (std::size_t i = 0; i < c.sources.size(); ++i) {
      const SourceRecord& s = c.sources[i];
      std::error_code ec;
      if (!fs::exists(s.path, ec)) continue;  // archived elsewhere: nothing to compare
      Expected<std::string> h = fs::is_directory(s.path, ec) ? sha256_dataset(s.path) : sha256_file(s.path);
      if (!h.ok()) return h.error();
      if (*h != s.sha256)
        return Error{ErrorCode::kInvalidArgument, file + ": " + jf::index("sources", i) + ".sha256",
                     s.path + " has changed since the calibration was made: the calibration is stale"};
    }
  return Status::Ok();
}

Status check_calibration_matches(const CalibrationFile& c, const std::string& file, const Dataset& ds,
                                 const std::string& name) {
  if (c.camera.width != ds.camera.width || c.camera.height != ds.camera.height)
    return Error{ErrorCode::kInvalidArgument, file + ": camera.width",
                 "the calibration is for a " + std::to_string(c.camera.width) + "x" + std::to_string(c.camera.height) +
                     " camera, " + name + " was taken with " + std::to_string(ds.camera.width) + "x" +
                     std::to_string(ds.camera.height)};
  if (c.screen.width_px != ds.screen.width_px || c.screen.height_px != ds.screen.height_px)
    return Error{ErrorCode::kInvalidArgument, file + ": screen.width_px",
                 "the calibration is for a " + std::to_string(c.screen.width_px) + "x" +
                     std::to_string(c.screen.height_px) + " panel, " + name + " shows " +
                     std::to_string(ds.screen.width_px) + "x" + std::to_string(ds.screen.height_px)};
  if (std::abs(c.screen.pitch_u_mm - ds.screen.pitch_u_mm) > 1e-6 || std::abs(c.screen.pitch_v_mm - ds.screen.pitch_v_mm) > 1e-6)
    return Error{ErrorCode::kInvalidArgument, file + ": screen.pitch_mm", "differs from " + name + "'s panel pitch"};
  return Status::Ok();
}

void apply_calibration(const CalibrationFile& c, Dataset& ds) {
  const Eigen::Matrix3d R = ds.camera.R_wc;
  const Eigen::Vector3d t = ds.camera.t_wc;
  ds.camera = c.camera;
  if (!c.has_stage) {
    ds.camera.R_wc = R;
    ds.camera.t_wc = t;
  }
  ds.screen = c.screen;
}

}  // namespace pmd
