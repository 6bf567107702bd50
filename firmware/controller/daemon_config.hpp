// pmdd's config file (docs/config.md): which part each room reads. The
// controller's keys (hardware, state_dir, calibration, capture, processing,
// store) are parsed here; the sections the servers own ("api", "plc",
// "log") are each parsed by their module (api_config_from_json,
// plc_config_from_json), and the hardware section's schema is the hal's
// (hal::check_hardware_config, then each backend's own keys when it opens).
// pmdd, the API's config check and Config.Set all split a file the same way.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "hal/thread_priority.hpp"
#include "base/status.hpp"

namespace pmd::controller {

// The top-level sections that belong to the servers, not to the controller.
inline constexpr const char* kServerSections[] = {"api", "plc", "log"};

// The document without its comments: a key "//" is a comment wherever it
// stands (a config file is JSON, which has none of its own), so an example
// config can say what each section is for.
nlohmann::json strip_comments(const nlohmann::json& doc);

// A config document without the servers' sections: what
// controller_config_from_json reads.
nlohmann::json controller_part(const nlohmann::json& doc);

struct ControllerConfig {
  nlohmann::json hardware;                        // hal::open_devices; empty: the simulated tool
  std::filesystem::path state_dir;
  std::optional<std::filesystem::path> calibration;  // calibration.json; none: the simulator's own geometry (sim only)
  std::optional<double> calibration_max_age_days;
  int frame_retries = 2;
  std::chrono::milliseconds frame_timeout{5000};
  bool overlap = true;
  std::uint64_t quota_bytes = 0;
  int threads = 2;                                // for decode and reconstruction
  hal::BulkPriority processing_priority;          // the worker's and the decode feed's: below the sequencer and the API
};

// The config file's "controller" part (docs/config.md); errors name the field.
Expected<ControllerConfig> controller_config_from_json(const nlohmann::json& j, const std::string& path);
// The simulated tool's hardware config (every device "sim").
nlohmann::json default_sim_hardware();

}  // namespace pmd::controller
