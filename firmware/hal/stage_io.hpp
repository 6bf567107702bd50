// The wafer stage's digital I/O by name: outputs such as "vacuum" and
// "lift_pins", inputs such as "wafer_present", "door_closed", "vacuum_ok".
// Names and their lines come from the config (hal/stage_config.hpp); levels
// here are logical (true = active), the backend applies active-low. Every
// output has a safe value, applied on error, on safe_state() and when the
// object is destroyed.
#pragma once

#include <chrono>
#include <string>
#include <string_view>
#include <vector>

#include "base/status.hpp"

namespace pmd::hal {

class StageIo {
 public:
  virtual ~StageIo() = default;

  virtual std::vector<std::string> output_names() const = 0;
  virtual std::vector<std::string> input_names() const = 0;

  // Errors: an unknown name (kNotFound), the device refusing (kIo,
  // kTimeout, kDeviceLost); after a device error the backend has tried to
  // apply the safe state.
  virtual Status set_output(std::string_view name, bool active) = 0;
  virtual Expected<bool> output(std::string_view name) = 0;  // what the line is driven to
  // The input's debounced level: stable for its debounce time.
  virtual Expected<bool> input(std::string_view name) = 0;
  // Returns once the input is (debounced) at `level`; kTimeout otherwise.
  virtual Status wait_input(std::string_view name, bool level, std::chrono::milliseconds timeout) = 0;
  // Every output to its safe value.
  virtual Status safe_state() = 0;
};

}  // namespace pmd::hal
