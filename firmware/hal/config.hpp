// Reading the hardware config's common parts: the camera's settings and a
// trigger pulse. Backend-specific fields are read by each backend; every
// field a section does not know is refused by name (a typo in a config must
// not silently fall back to a default).
#pragma once

#include <initializer_list>
#include <string>
#include <string_view>

#include <nlohmann/json_fwd.hpp>

#include "hal/camera.hpp"
#include "hal/trigger.hpp"
#include "base/status.hpp"

namespace pmd::hal {

// "pixel_format", "exposure_us", "gain_db", "roi" [x, y, w, h], "buffers",
// "trigger": {"enabled", "source", "activation"}.
Expected<CameraSettings> parse_camera_settings(const nlohmann::json& camera, const std::string& path);
// "width_us", "active_low".
Expected<PulseSettings> parse_pulse_settings(const nlohmann::json& trigger, const std::string& path);

}  // namespace pmd::hal
