#include "controller/daemon_config.hpp"


#include "hal/config.hpp"
#include "json/json_fields.hpp"

namespace pmd::controller {

nlohmann::json strip_comments(const nlohmann::json& doc) {
  if (doc.is_array()) {
    nlohmann::json out = nlohmann::json::array();
    for (const auto& v : doc) out.push_back(strip_comments(v));
    return out;
  }
  if (!doc.is_object()) return doc;
  nlohmann::json out = nlohmann::json::object();
  for (const auto& [k, v] : doc.items())
    if (k != "//") out[k] = strip_comments(v);
  return out;
}

nlohmann::json controller_part(const nlohmann::json& doc) {
  nlohmann::json part = doc;
  if (part.is_object())
    for (const char* k : kServerSections) part.erase(k);
  return part;
}


nlohmann::json default_sim_hardware() {
  return nlohmann::json{{"sim", {{"vblank_hz", 60}}},
                        {"display", {{"backend", "sim"}}},
                        {"camera", {{"backend", "sim"}, {"pixel_format", "Mono12"}}},
                        {"trigger", {{"backend", "sim"}}},
                        {"stage", {{"backend", "sim"}}}};
}

Expected<ControllerConfig> controller_config_from_json(const nlohmann::json& j, const std::string& path) {
  PMD_TRY(jf::check_known_fields(j, path, {"hardware", "state_dir", "calibration", "calibration_max_age_days", "capture", "processing", "store"}));
  ControllerConfig c;
  if (const auto* hw = jf::optional_member(j, "hardware")) c.hardware = *hw;
  PMD_TRY_ASSIGN(const std::string dir, jf::string_or(j, "state_dir", path, ""));
  if (!dir.empty()) c.state_dir = dir;
  if (jf::optional_member(j, "calibration") != nullptr) {
    PMD_TRY_ASSIGN(const std::string cal, jf::string(j, "calibration", path));
    c.calibration = cal;
  }
  if (jf::optional_member(j, "calibration_max_age_days") != nullptr) {
    PMD_TRY_ASSIGN(const double d, jf::number(j, "calibration_max_age_days", path));
    if (!(d > 0)) return invalid(jf::join(path, "calibration_max_age_days"), "must be > 0");
    c.calibration_max_age_days = d;
  }
  if (const auto* cap = jf::optional_member(j, "capture")) {
    const std::string p = jf::join(path, "capture");
    PMD_TRY(jf::check_known_fields(*cap, p, {"retries", "frame_timeout_ms"}));
    PMD_TRY_ASSIGN(c.frame_retries, jf::integer_or(*cap, "retries", p, c.frame_retries));
    if (c.frame_retries < 0 || c.frame_retries > 10) return invalid(jf::join(p, "retries"), "must be 0 .. 10");
    PMD_TRY_ASSIGN(const int ms, jf::integer_or(*cap, "frame_timeout_ms", p, static_cast<int>(c.frame_timeout.count())));
    if (ms < 10 || ms > 600000) return invalid(jf::join(p, "frame_timeout_ms"), "must be 10 .. 600000");
    c.frame_timeout = std::chrono::milliseconds(ms);
  }
  if (const auto* pr = jf::optional_member(j, "processing")) {
    const std::string p = jf::join(path, "processing");
    PMD_TRY(jf::check_known_fields(*pr, p, {"overlap", "threads", "nice", "scheduling"}));
    PMD_TRY_ASSIGN(c.overlap, jf::boolean_or(*pr, "overlap", p, c.overlap));
    PMD_TRY_ASSIGN(c.threads, jf::integer_or(*pr, "threads", p, c.threads));
    if (c.threads < 1 || c.threads > 256) return invalid(jf::join(p, "threads"), "must be 1 .. 256");
    PMD_TRY_ASSIGN(c.processing_priority.nice, jf::integer_or(*pr, "nice", p, c.processing_priority.nice));
    if (c.processing_priority.nice < 0 || c.processing_priority.nice > 19) return invalid(jf::join(p, "nice"), "must be 0 .. 19");
    PMD_TRY_ASSIGN(const std::string scheduling,
                   jf::string_or(*pr, "scheduling", p, hal::to_string(c.processing_priority.scheduling)));
    const auto parsed = hal::parse_bulk_scheduling(scheduling);
    if (!parsed) return invalid(jf::join(p, "scheduling"), "must be \"idle\" or \"nice\", not \"" + scheduling + "\"");
    c.processing_priority.scheduling = *parsed;
  }
  if (const auto* st = jf::optional_member(j, "store")) {
    const std::string p = jf::join(path, "store");
    PMD_TRY(jf::check_known_fields(*st, p, {"quota_mb"}));
    PMD_TRY_ASSIGN(const double mb, jf::number_or(*st, "quota_mb", p, 0));
    if (mb < 0 || mb > 1e9) return invalid(jf::join(p, "quota_mb"), "must be 0 (none) .. 1e9");
    c.quota_bytes = static_cast<std::uint64_t>(mb * 1024 * 1024);
  }
  return c;
}

}  // namespace pmd::controller
