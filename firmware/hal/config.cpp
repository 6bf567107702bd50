#include "hal/config.hpp"

#include <cmath>

#include <nlohmann/json.hpp>

#include "json/json_fields.hpp"

namespace pmd::hal {

Expected<CameraSettings> parse_camera_settings(const nlohmann::json& camera, const std::string& path) {
  CameraSettings s;
  PMD_TRY_ASSIGN(const std::string format, jf::string_or(camera, "pixel_format", path, "Mono8"));
  PMD_TRY_ASSIGN(s.pixel_format, parse_pixel_format(format, jf::join(path, "pixel_format")));
  PMD_TRY_ASSIGN(s.exposure_us, jf::number_or(camera, "exposure_us", path, s.exposure_us));
  if (!(s.exposure_us > 0) || s.exposure_us > 1e7)
    return invalid(jf::join(path, "exposure_us"), "must be > 0 and <= 10 s");
  if (jf::optional_member(camera, "gain_db") != nullptr) {
    PMD_TRY_ASSIGN(const double g, jf::number(camera, "gain_db", path));
    if (g < 0 || g > 48) return invalid(jf::join(path, "gain_db"), "must be 0 .. 48 dB");
    s.gain_db = g;
  }
  if (jf::optional_member(camera, "roi") != nullptr) {
    PMD_TRY_ASSIGN(const std::vector<double> r, jf::numbers(camera, "roi", path, 4));
    for (double v : r)
      if (v != std::floor(v) || v < 0 || v > kMaxCameraSide)
        return invalid(jf::join(path, "roi"), "must be 4 whole numbers [x, y, width, height] within 0 .. " + std::to_string(kMaxCameraSide));
    s.roi = Roi{static_cast<int>(r[0]), static_cast<int>(r[1]), static_cast<int>(r[2]), static_cast<int>(r[3])};
    if (s.roi->width < 1 || s.roi->height < 1) return invalid(jf::join(path, "roi"), "width and height must be >= 1");
  }
  PMD_TRY_ASSIGN(s.buffers, jf::integer_or(camera, "buffers", path, s.buffers));
  if (s.buffers < 2 || s.buffers > kMaxCameraBuffers)
    return invalid(jf::join(path, "buffers"), "must be 2 .. " + std::to_string(kMaxCameraBuffers) + ", got " + std::to_string(s.buffers));
  if (const nlohmann::json* t = jf::optional_member(camera, "trigger")) {
    const std::string tp = jf::join(path, "trigger");
    PMD_TRY(jf::check_known_fields(*t, tp, {"enabled", "source", "activation"}));
    PMD_TRY_ASSIGN(s.trigger.enabled, jf::boolean_or(*t, "enabled", tp, true));
    PMD_TRY_ASSIGN(s.trigger.source, jf::string_or(*t, "source", tp, s.trigger.source));
    PMD_TRY_ASSIGN(s.trigger.activation, jf::string_or(*t, "activation", tp, s.trigger.activation));
  }
  return s;
}

Expected<PulseSettings> parse_pulse_settings(const nlohmann::json& trigger, const std::string& path) {
  PulseSettings p;
  PMD_TRY_ASSIGN(const int us, jf::integer_or(trigger, "width_us", path, static_cast<int>(p.width.count())));
  if (us < 1 || us > 1000000) return invalid(jf::join(path, "width_us"), "must be 1 .. 1000000 us, got " + std::to_string(us));
  p.width = std::chrono::microseconds(us);
  PMD_TRY_ASSIGN(p.active_low, jf::boolean_or(trigger, "active_low", path, false));
  return p;
}

}  // namespace pmd::hal
