// The stage I/O map of the config, shared by every StageIo backend:
//
//   "outputs": { "vacuum":        { "line": 3, "active_low": false, "safe": false } },
//   "inputs":  { "wafer_present": { "line": "WAFER_SENSE", "debounce_ms": 10 } }
//
// `line` is what the backend addresses: a GPIO line name or offset, a
// Modbus coil or discrete-input number. Also the polling that gives a
// debounced level and an edge wait to backends that can only read levels.
#pragma once

#include <chrono>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "base/status.hpp"

namespace pmd::hal {

struct IoLine {
  std::string name;               // "vacuum"
  std::string line_name;          // the line by name, or
  int line_offset = -1;           // by number (>= 0)
  bool active_low = false;
  bool safe = false;              // outputs: the level of the safe state (logical)
  std::chrono::milliseconds debounce{0};  // inputs
  std::string field;              // "hardware.stage.inputs.vacuum_ok", for messages
  std::string line_text() const;  // "WAFER_SENSE" or "3"
};

struct IoMap {
  std::vector<IoLine> outputs, inputs;
  const IoLine* output(std::string_view name) const;
  const IoLine* input(std::string_view name) const;
};

inline constexpr int kMaxIoLines = 64;
inline constexpr std::chrono::milliseconds kMaxDebounce{10000};

// `numeric_only`: lines must be numbers (Modbus addresses), not names.
Expected<IoMap> parse_io_map(const nlohmann::json& stage, const std::string& path, bool numeric_only);

// A raw (not debounced) logical read of one input.
using RawRead = std::function<Expected<bool>()>;

// Reads until the level has held for `debounce` (one read when 0), reading
// every `poll`. kTimeout when it has not settled by `deadline`.
Expected<bool> debounced_level(const RawRead& read, std::chrono::milliseconds debounce, std::chrono::milliseconds poll,
                               std::chrono::steady_clock::time_point deadline, const std::string& field);
// Returns once the debounced level is `level`; kTimeout after `timeout`.
Status wait_level(const RawRead& read, bool level, std::chrono::milliseconds debounce, std::chrono::milliseconds poll,
                  std::chrono::milliseconds timeout, const std::string& field);

}  // namespace pmd::hal
