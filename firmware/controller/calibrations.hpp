// The calibration files pmdd holds (the API's Calibration service,
// docs/config.md "Calibration"): files uploaded through the API, stored by
// their SHA-256, and which one is active.
//
//   <state>/calibrations/<sha256>.json       the file, byte for byte, never changed
//   <state>/calibrations/<sha256>.meta.json  {"label", "uploaded_unix_ms"}
//   <state>/calibrations/active              the active id; absent: the config's file
//
// Every file is written under a temporary name, fsynced and renamed
// (dataset/files.hpp), the file before its meta before the active mark, so
// a crash leaves at worst a file without meta (listed with an empty label)
// and never an active id without its file.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "controller/faults.hpp"
#include "dataset/calibration_file.hpp"
#include "hal/registry.hpp"
#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"
#include "metrology/reconstruction/uncertainty.hpp"

namespace pmd::controller {

struct StoredCalibration {
  std::string id;  // SHA-256 of the file, 64 hex digits: what measurements record
  std::string label;
  std::int64_t uploaded_unix_ms = 0;
  std::uint64_t bytes = 0;
  std::filesystem::path file;
};

class CalibrationStore {
 public:
  explicit CalibrationStore(std::filesystem::path state_dir);

  // Stores `bytes` (already validated by the caller) under their hash;
  // `created` false when the same bytes were stored before (the first
  // label stays). label: 0 .. 128 printable ASCII.
  struct Put {
    StoredCalibration calibration;
    bool created = false;
  };
  Expected<Put> put(const std::string& bytes, const std::string& label);
  // Every stored file, newest upload first.
  Expected<std::vector<StoredCalibration>> list() const;
  // kNotFound naming `id` when it is not stored (or not 64 hex digits).
  Expected<StoredCalibration> get(const std::string& id) const;
  // The id marked active, if any.
  Expected<std::optional<std::string>> active() const;
  Status set_active(const std::string& id);

 private:
  std::filesystem::path dir_;
};

bool is_calibration_id(const std::string& s);

// The geometry a measurement is processed with and where it came from: a
// calibration file (its SHA-256 is the id measurements record) or the
// simulator's own ("sim-truth", no file).
struct MeasurementGeometry {
  CameraModel camera;
  ScreenModel screen;
  ScreenPoseSigma screen_sigma;  // the calibration's, for the correlated uncertainty term (zero for the simulator's)
  std::string calibration_id;
  std::optional<std::filesystem::path> file;
  std::string created;  // the file's ISO 8601 UTC time; empty for the simulator's
};
inline constexpr const char* kSimTruthCalibrationId = "sim-truth";

// What a calibration must fit on this tool: the camera's sensor and the
// panel's mode (unset: no such device), and how old it may be.
struct ToolOptics {
  std::optional<std::pair<int, int>> sensor_px;  // width, height
  std::optional<std::pair<int, int>> panel_px;
  std::optional<double> max_age_days;
};

// What these devices ask of a calibration.
ToolOptics tool_optics(const hal::Devices& devices, std::optional<double> max_age_days);

// What an upload or activation of a calibration did.
struct CalibrationOutcome {
  std::optional<FaultError> error;  // 304 invalid or stale, 305 for another camera or screen, 405 busy
  StoredCalibration calibration;
  bool created = false;             // upload: new bytes (false: the same file was stored before)
  bool ok() const { return !error; }
};

// Calibration management (docs/config.md "Calibration"): the stored files,
// which one is active and its geometry. Every file is checked against the
// tool before it is used (304, 305). Thread-safe; the active geometry is
// read whole (a measurement keeps the one it started with).
class Calibrations {
 public:
  Calibrations(std::filesystem::path state_dir, ToolOptics tool);

  // At start: the one last activated (kept in the state directory), else
  // the config's file, else `simulated` (the simulated tool's own
  // geometry); without any, a real tool cannot measure.
  Status init(const std::optional<std::filesystem::path>& config_file, const std::optional<MeasurementGeometry>& simulated);

  MeasurementGeometry active() const;
  std::string active_id() const;
  // Why the active calibration may no longer be used at `now`: older than
  // calibration_max_age_days (it was within it when pmdd started or it was
  // activated, and has aged since). None when it is valid.
  std::optional<Error> stale(std::chrono::system_clock::time_point now = std::chrono::system_clock::now()) const;
  // Upload: validates and stores the bytes by their SHA-256, then activates
  // them if asked. Activate: refused with what `busy` returns (a
  // measurement in flight); measurements started after it use it.
  using Busy = std::function<std::optional<FaultError>()>;
  CalibrationOutcome upload(const std::string& bytes, const std::string& label, bool activate, const Busy& busy);
  CalibrationOutcome activate(const std::string& id, const Busy& busy);
  // The stored files, newest first, and the config's file when it is the
  // active one and was never uploaded.
  Expected<std::vector<StoredCalibration>> list() const;
  // A stored calibration's geometry, checked as an activation checks it
  // (a verification with another calibration than the active one).
  std::variant<MeasurementGeometry, FaultError> stored_geometry(const std::string& id) const;
  CalibrationStore& store() { return store_; }

 private:
  // A calibration pmdd can measure with on this tool, or why not.
  std::optional<FaultError> check_fits(const CalibrationFile& cal, const std::string& what) const;
  std::variant<MeasurementGeometry, FaultError> read_checked(const std::filesystem::path& file, const std::string& what, std::string id) const;

  CalibrationStore store_;
  ToolOptics tool_;
  mutable std::mutex mu_;
  MeasurementGeometry active_;
};

}  // namespace pmd::controller
