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

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "metrology/core/status.hpp"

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

}  // namespace pmd::controller
