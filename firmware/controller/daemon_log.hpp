// pmdd's log: one named logger per component, a level for each, and one
// destination for all: the systemd journal when pmdd runs as a service
// whose output goes there, stderr otherwise (docs/config.md "log").
#pragma once

#include <map>
#include <memory>
#include <string>

#include <nlohmann/json_fwd.hpp>
#include <spdlog/common.h>
#include <spdlog/logger.h>

#include "base/status.hpp"

namespace pmd::controller {

enum class LogComponent { kDaemon, kApi, kController, kPlc };
enum class LogTarget { kAuto, kJournal, kStderr };

struct LogConfig {
  spdlog::level::level_enum level = spdlog::level::info;
  std::map<LogComponent, spdlog::level::level_enum> components;  // overrides of `level`
  LogTarget target = LogTarget::kAuto;  // auto: the journal when stderr is the journal's stream (JOURNAL_STREAM)
};

// The config's "log" section: {"level", "components": {"api": "debug", ...},
// "target": "auto" | "journal" | "stderr"}; a missing section is the default.
Expected<LogConfig> log_config_from_json(const nlohmann::json* section, const std::string& path);

// Makes the loggers and their destination; called once, first, by pmdd.
// Until then (and in tests) each component logs to stderr at info.
void configure_logging(const LogConfig& config);
// Every component to `sink` at the config's levels: a test that reads the
// log, an application that embeds the controller and has its own.
void configure_logging(const LogConfig& config, spdlog::sink_ptr sink);

// The component's logger (shared: configure_logging may replace it while
// a caller still logs through the one it got).
std::shared_ptr<spdlog::logger> log_of(LogComponent component);
// New levels for the loggers made (Config.Set applies log.level and
// log.components so, without a restart); the destination stays.
void set_log_levels(const LogConfig& config);

// A measurement's fault, logged as a warning whose journal entry carries
// PMD_FAULT=<number> (and PMD_MEASUREMENT=<id>) as fields to filter on:
// `journalctl -u pmdd PMD_FAULT=502`.
void log_fault(LogComponent component, int fault_code, long long measurement_id, const std::string& text);

}  // namespace pmd::controller
