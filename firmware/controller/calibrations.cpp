#include "controller/calibrations.hpp"

#include <algorithm>
#include <chrono>
#include <iomanip>
#include <sstream>
#include <system_error>

#include <nlohmann/json.hpp>

#include "dataset/calibration_file.hpp"
#include "dataset/files.hpp"
#include "json/json_fields.hpp"

namespace pmd::controller {
namespace {

namespace fs = std::filesystem;

std::int64_t now_unix_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

Error io_error(const fs::path& p, const std::error_code& ec) {
  return Error{ec == std::errc::no_space_on_device ? ErrorCode::kNoSpace : ErrorCode::kIo, p.string(), ec.message()};
}

}  // namespace

bool is_calibration_id(const std::string& s) {
  return s.size() == 64 && std::all_of(s.begin(), s.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

CalibrationStore::CalibrationStore(fs::path state_dir) : dir_(std::move(state_dir) / "calibrations") {}

Expected<CalibrationStore::Put> CalibrationStore::put(const std::string& bytes, const std::string& label) {
  if (label.size() > 128) return invalid("label", "must be at most 128 characters");
  for (unsigned char c : label)
    if (c < 0x20 || c > 0x7e) return invalid("label", "must be printable ASCII");
  PMD_TRY_ASSIGN(const std::string id, sha256_bytes(bytes));
  std::error_code ec;
  fs::create_directories(dir_, ec);
  if (ec) return io_error(dir_, ec);
  if (auto known = get(id); known.ok()) return Put{*known, false};
  const fs::path file = dir_ / (id + ".json");
  PMD_TRY(write_text_atomic(file, bytes));
  const std::int64_t now = now_unix_ms();
  PMD_TRY(write_text_atomic(dir_ / (id + ".meta.json"), nlohmann::json{{"label", label}, {"uploaded_unix_ms", now}}.dump() + "\n"));
  return Put{StoredCalibration{id, label, now, bytes.size(), file}, true};
}

Expected<StoredCalibration> CalibrationStore::get(const std::string& id) const {
  if (!is_calibration_id(id)) {
    // Appended, not "\"" + std::string&&: GCC 12's -Wrestrict false
    // positive at -O3 (GCC bug 105329).
    std::string reason("\"");
    reason.append(id.substr(0, 80)).append("\" is not a calibration id (64 hex digits)");
    return Error{ErrorCode::kNotFound, "id", reason};
  }
  StoredCalibration c;
  c.id = id;
  c.file = dir_ / (id + ".json");
  std::error_code ec;
  c.bytes = fs::file_size(c.file, ec);
  if (ec) return Error{ErrorCode::kNotFound, "id", "no calibration " + id + " is stored"};
  // The meta file is written after the file: a crash in between leaves
  // none, and the calibration is listed without its label.
  if (auto meta = jf::read_json_file(dir_ / (id + ".meta.json")); meta.ok() && meta->is_object()) {
    c.label = meta->value("label", "");
    c.uploaded_unix_ms = meta->value("uploaded_unix_ms", std::int64_t{0});
  }
  return c;
}

Expected<std::vector<StoredCalibration>> CalibrationStore::list() const {
  std::vector<StoredCalibration> out;
  std::error_code ec;
  if (!fs::exists(dir_, ec)) return out;
  for (const auto& e : fs::directory_iterator(dir_, ec)) {
    const std::string name = e.path().filename().string();
    if (name.size() != 64 + 5 || name.substr(64) != ".json") continue;  // temporaries, meta, active
    auto c = get(name.substr(0, 64));
    if (c.ok()) out.push_back(std::move(*c));
  }
  if (ec) return io_error(dir_, ec);
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) {
    return a.uploaded_unix_ms != b.uploaded_unix_ms ? a.uploaded_unix_ms > b.uploaded_unix_ms : a.id < b.id;
  });
  return out;
}

Expected<std::optional<std::string>> CalibrationStore::active() const {
  const fs::path mark = dir_ / "active";
  std::error_code ec;
  if (!fs::exists(mark, ec)) return std::optional<std::string>{};
  PMD_TRY_ASSIGN(std::string text, read_text(mark));
  while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
  if (!is_calibration_id(text)) return Error{ErrorCode::kFormat, mark.string(), "does not hold a calibration id"};
  return std::optional<std::string>(text);
}

Status CalibrationStore::set_active(const std::string& id) {
  PMD_TRY(get(id));
  return write_text_atomic(dir_ / "active", id + "\n");
}

// Calibration management.

namespace {

std::string size_text(int w, int h) { return std::to_string(w) + " x " + std::to_string(h); }

}  // namespace

ToolOptics tool_optics(const hal::Devices& devices, std::optional<double> max_age_days) {
  ToolOptics optics;
  optics.max_age_days = max_age_days;
  if (devices.camera) optics.sensor_px = {devices.camera->info().sensor.width, devices.camera->info().sensor.height};
  if (devices.display) optics.panel_px = {devices.display->mode().width, devices.display->mode().height};
  return optics;
}

Calibrations::Calibrations(fs::path state_dir, ToolOptics tool) : store_(std::move(state_dir)), tool_(std::move(tool)) {}

std::optional<FaultError> Calibrations::check_fits(const CalibrationFile& cal, const std::string& what) const {
  CalibrationPolicy policy;
  policy.max_age_days = tool_.max_age_days;
  // Without a measured stage frame the world is the camera frame and no
  // wafer reprojects: every measurement would fail with 302.
  policy.require_stage = true;
  if (Status s = check_calibration(cal, what, policy); !s.ok()) return fault(Fault::kCalibrationInvalid, s.error());
  if (const auto& px = tool_.sensor_px; px && (cal.camera.width != px->first || cal.camera.height != px->second))
    return fault(Fault::kCalibrationMismatch, invalid(what, "is for a " + size_text(cal.camera.width, cal.camera.height) +
                                                                " camera, this one is " + size_text(px->first, px->second)));
  // The fringes are drawn for the panel's mode and decoded in the
  // calibration's screen pixels: they must be the same panel.
  if (const auto& px = tool_.panel_px; px && (cal.screen.width_px != px->first || cal.screen.height_px != px->second))
    return fault(Fault::kCalibrationMismatch, invalid(what, "is for a " + size_text(cal.screen.width_px, cal.screen.height_px) +
                                                                " screen, the display shows " + size_text(px->first, px->second)));
  return std::nullopt;
}

// `id` empty: the file's SHA-256.
std::variant<MeasurementGeometry, FaultError> Calibrations::read_checked(const fs::path& file, const std::string& what,
                                                                         std::string id) const {
  auto cal = read_calibration_file(file);
  if (!cal.ok()) return fault(Fault::kCalibrationInvalid, cal.error());
  if (auto e = check_fits(*cal, what)) return std::move(*e);
  if (id.empty()) {
    auto sha = sha256_file(file);
    if (!sha.ok()) return fault(Fault::kCalibrationInvalid, sha.error());
    id = *sha;
  }
  return MeasurementGeometry{cal->camera, cal->screen, {cal->screen_rotation_std_deg, cal->screen_translation_std_mm}, std::move(id), file,
                             cal->created};
}

Status Calibrations::init(const std::optional<fs::path>& config_file, const std::optional<MeasurementGeometry>& simulated) {
  std::optional<fs::path> source = config_file;
  PMD_TRY_ASSIGN(const std::optional<std::string> active, store_.active());
  if (active) {
    PMD_TRY_ASSIGN(const StoredCalibration stored, store_.get(*active));
    source = stored.file;
  }
  MeasurementGeometry g;
  if (source) {
    auto read = read_checked(*source, source->string(), "");
    if (auto* e = std::get_if<FaultError>(&read)) return e->error;
    g = std::get<MeasurementGeometry>(std::move(read));
  } else if (simulated) {
    g = *simulated;
  } else {
    return invalid("calibration", "a tool with real hardware needs a calibration file");
  }
  std::lock_guard lock(mu_);
  active_ = std::move(g);
  return Status::Ok();
}

MeasurementGeometry Calibrations::active() const {
  std::lock_guard lock(mu_);
  return active_;
}

std::string Calibrations::active_id() const {
  std::lock_guard lock(mu_);
  return active_.calibration_id;
}

std::optional<Error> Calibrations::stale(std::chrono::system_clock::time_point now) const {
  if (!tool_.max_age_days) return std::nullopt;
  std::string created, id;
  {
    std::lock_guard lock(mu_);
    created = active_.created;
    id = active_.calibration_id;
  }
  const auto when = parse_iso8601_utc(created);
  if (!when) return std::nullopt;  // the simulator's own geometry: no file, no age
  const double age_days = std::chrono::duration<double>(now - *when).count() / 86400.0;
  if (age_days <= *tool_.max_age_days) return std::nullopt;
  std::ostringstream os;
  os << std::fixed << std::setprecision(1) << "the active calibration " << id.substr(0, 12) << " (created " << created << ") is "
     << age_days << " days old, the limit is " << *tool_.max_age_days
     << " days: it is stale, recalibrate and activate the new one (docs/calibration.md)";
  return Error{ErrorCode::kInvalidArgument, "calibration", os.str()};
}

CalibrationOutcome Calibrations::upload(const std::string& bytes, const std::string& label, bool activate, const Busy& busy) {
  CalibrationOutcome out;
  auto doc = jf::parse_json_text(bytes, "calibration");
  if (!doc.ok()) {
    out.error = fault(Fault::kCalibrationInvalid, doc.error());
    return out;
  }
  auto cal = calibration_from_json(*doc, "calibration");
  if (!cal.ok()) {
    out.error = fault(Fault::kCalibrationInvalid, cal.error());
    return out;
  }
  if (auto e = check_fits(*cal, "calibration")) {
    out.error = std::move(e);
    return out;
  }
  auto put = store_.put(bytes, label);
  if (!put.ok()) {
    out.error = store_write_fault(put.error());
    return out;
  }
  out.calibration = put->calibration;
  out.created = put->created;
  if (activate) {
    CalibrationOutcome a = this->activate(out.calibration.id, busy);
    if (!a.ok()) out.error = a.error;
  }
  return out;
}

CalibrationOutcome Calibrations::activate(const std::string& id, const Busy& busy) {
  CalibrationOutcome out;
  auto stored = store_.get(id);
  if (!stored.ok()) {
    out.error = fault(Fault::kCalibrationInvalid, stored.error());
    return out;
  }
  out.calibration = *stored;
  if (auto why = busy()) {
    out.error = std::move(why);
    return out;
  }
  // Checked again as it is now (age, this camera and panel), then marked
  // active before it is used, so a restart comes back with it.
  auto read = read_checked(stored->file, "calibration " + id, id);
  if (auto* e = std::get_if<FaultError>(&read)) {
    out.error = std::move(*e);
    return out;
  }
  if (Status s = store_.set_active(id); !s.ok()) {
    out.error = store_write_fault(s.error());
    return out;
  }
  std::lock_guard lock(mu_);
  active_ = std::get<MeasurementGeometry>(std::move(read));
  return out;
}

std::variant<MeasurementGeometry, FaultError> Calibrations::stored_geometry(const std::string& id) const {
  auto stored = store_.get(id);
  if (!stored.ok()) return fault(Fault::kCalibrationInvalid, stored.error());
  return read_checked(stored->file, "calibration " + id, id);
}

Expected<std::vector<StoredCalibration>> Calibrations::list() const {
  PMD_TRY_ASSIGN(std::vector<StoredCalibration> out, store_.list());
  const MeasurementGeometry g = active();
  const bool stored = std::any_of(out.begin(), out.end(), [&](const StoredCalibration& c) { return c.id == g.calibration_id; });
  if (!stored && g.file) {
    StoredCalibration c;
    c.id = g.calibration_id;
    c.label = g.file->string();
    c.file = *g.file;
    std::error_code ec;
    c.bytes = fs::file_size(*g.file, ec);
    out.insert(out.begin(), std::move(c));
  }
  return out;
}

}  // namespace pmd::controller
