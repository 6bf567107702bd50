#include "controller/daemon_log.hpp"

#include <sys/stat.h>
#include <sys/uio.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <vector>

#include <nlohmann/json.hpp>
#include <spdlog/sinks/base_sink.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <systemd/sd-journal.h>

#include "json/json_fields.hpp"

namespace pmd::controller {
namespace {

constexpr std::array<const char*, 4> kComponentNames{"daemon", "api", "controller", "plc"};
constexpr const char* kLevels[] = {"trace", "debug", "info", "warn", "error", "critical", "off"};

// What log_fault puts beside its message: the journal sink runs on the
// calling thread (the loggers are synchronous), so a thread-local reaches it.
struct FaultFields {
  int fault = 0;
  long long measurement = 0;
};
thread_local FaultFields t_fault;

int syslog_priority(spdlog::level::level_enum l) {
  switch (l) {
    case spdlog::level::trace:
    case spdlog::level::debug: return 7;
    case spdlog::level::info: return 6;
    case spdlog::level::warn: return 4;
    case spdlog::level::err: return 3;
    case spdlog::level::critical: return 2;
    default: return 6;
  }
}

// Native journal entries: the message, its priority, the component, and
// the fault's number and measurement when log_fault gave them.
class JournalSink final : public spdlog::sinks::base_sink<std::mutex> {
 protected:
  void sink_it_(const spdlog::details::log_msg& msg) override {
    std::vector<std::string> fields;
    fields.push_back("MESSAGE=" + std::string(msg.payload.data(), msg.payload.size()));
    fields.push_back("PRIORITY=" + std::to_string(syslog_priority(msg.level)));
    fields.push_back("SYSLOG_IDENTIFIER=pmdd");
    fields.push_back("PMD_COMPONENT=" + std::string(msg.logger_name.data(), msg.logger_name.size()));
    if (t_fault.fault != 0) {
      fields.push_back("PMD_FAULT=" + std::to_string(t_fault.fault));
      fields.push_back("PMD_MEASUREMENT=" + std::to_string(t_fault.measurement));
    }
    std::vector<iovec> iov;
    for (auto& f : fields) iov.push_back(iovec{f.data(), f.size()});
    (void)sd_journal_sendv(iov.data(), static_cast<int>(iov.size()));  // a journal that is gone loses the line, never pmdd
  }
  void flush_() override {}
};

// The four loggers, remade by configure_logging; stderr at info before.
struct Loggers {
  std::mutex mu;
  std::array<std::shared_ptr<spdlog::logger>, 4> of;
};

void make(Loggers& l, spdlog::sink_ptr sink, const LogConfig& c) {
  for (std::size_t k = 0; k < kComponentNames.size(); ++k) {
    auto logger = std::make_shared<spdlog::logger>(kComponentNames[k], sink);
    const auto it = c.components.find(static_cast<LogComponent>(k));
    logger->set_level(it != c.components.end() ? it->second : c.level);
    logger->flush_on(spdlog::level::warn);
    l.of[k] = std::move(logger);
  }
}

spdlog::sink_ptr stderr_sink() {
  auto s = std::make_shared<spdlog::sinks::stderr_sink_mt>();
  s->set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%l] [%n] %v");
  return s;
}

Loggers& loggers() {
  static Loggers l;
  static std::once_flag made;
  std::call_once(made, [] { make(l, stderr_sink(), LogConfig{}); });
  return l;
}

// systemd sets JOURNAL_STREAM to "device:inode" of the stream it connects
// to the journal; stderr is that stream when they match (systemd.exec(5)).
bool stderr_is_journal() {
  const char* js = std::getenv("JOURNAL_STREAM");
  if (js == nullptr) return false;
  unsigned long long dev = 0, ino = 0;
  if (std::sscanf(js, "%llu:%llu", &dev, &ino) != 2) return false;
  struct stat st {};
  return ::fstat(2, &st) == 0 && static_cast<unsigned long long>(st.st_dev) == dev && static_cast<unsigned long long>(st.st_ino) == ino;
}

Expected<spdlog::level::level_enum> level_named(const nlohmann::json& v, const std::string& path) {
  if (v.is_string())
    for (const char* name : kLevels)
      if (v.get<std::string>() == name) return spdlog::level::from_str(name);
  return invalid(path, "must be one of trace, debug, info, warn, error, critical, off");
}

}  // namespace

Expected<LogConfig> log_config_from_json(const nlohmann::json* section, const std::string& path) {
  LogConfig c;
  if (section == nullptr) return c;
  if (!section->is_object()) return invalid(path, "must be an object: {\"level\", \"components\", \"target\"}");
  PMD_TRY(jf::check_known_fields(*section, path, {"level", "components", "target"}));
  if (const auto* l = jf::optional_member(*section, "level")) {
    PMD_TRY_ASSIGN(c.level, level_named(*l, jf::join(path, "level")));
  }
  if (const auto* comps = jf::optional_member(*section, "components")) {
    const std::string cp = jf::join(path, "components");
    if (!comps->is_object()) return invalid(cp, "must be an object of component: level");
    for (const auto& [name, v] : comps->items()) {
      std::size_t k = 0;
      while (k < kComponentNames.size() && name != kComponentNames[k]) ++k;
      if (k == kComponentNames.size()) return invalid(jf::join(cp, name), "unknown component (daemon, api, controller, plc)");
      PMD_TRY_ASSIGN(c.components[static_cast<LogComponent>(k)], level_named(v, jf::join(cp, name)));
    }
  }
  if (const auto* t = jf::optional_member(*section, "target")) {
    const std::string s = t->is_string() ? t->get<std::string>() : "";
    if (s == "auto") c.target = LogTarget::kAuto;
    else if (s == "journal") c.target = LogTarget::kJournal;
    else if (s == "stderr") c.target = LogTarget::kStderr;
    else return invalid(jf::join(path, "target"), "must be \"auto\", \"journal\" or \"stderr\"");
  }
  return c;
}

void configure_logging(const LogConfig& config) {
  Loggers& l = loggers();
  std::lock_guard lock(l.mu);
  const bool journal = config.target == LogTarget::kJournal || (config.target == LogTarget::kAuto && stderr_is_journal());
  make(l, journal ? spdlog::sink_ptr(std::make_shared<JournalSink>()) : stderr_sink(), config);
}

void configure_logging(const LogConfig& config, spdlog::sink_ptr sink) {
  Loggers& l = loggers();
  std::lock_guard lock(l.mu);
  make(l, std::move(sink), config);
}

void set_log_levels(const LogConfig& c) {
  Loggers& l = loggers();
  std::lock_guard lock(l.mu);
  for (std::size_t k = 0; k < kComponentNames.size(); ++k) {
    const auto it = c.components.find(static_cast<LogComponent>(k));
    l.of[k]->set_level(it != c.components.end() ? it->second : c.level);
  }
}

std::shared_ptr<spdlog::logger> log_of(LogComponent component) {
  Loggers& l = loggers();
  std::lock_guard lock(l.mu);
  return l.of[static_cast<std::size_t>(component)];
}

void log_fault(LogComponent component, int fault_code, long long measurement_id, const std::string& text) {
  t_fault = FaultFields{fault_code, measurement_id};
  log_of(component)->warn("{}", text);
  t_fault = FaultFields{};
}

}  // namespace pmd::controller
