// The "camera" and "screen" JSON blocks shared by dataset.json, scene files
// and calibration.json (docs/dataset-format.md).
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd {

enum class PoseRequirement { kRequired, kOptional };

// Reads and validates a camera block. With kOptional, a null or absent
// R_wc / t_wc_mm leaves the identity pose (calibration datasets).
Expected<CameraModel> camera_from_json(const nlohmann::json& j, const std::string& path,
                                       PoseRequirement pose = PoseRequirement::kRequired);
nlohmann::json camera_to_json(const CameraModel& cam);

Expected<ScreenModel> screen_from_json(const nlohmann::json& j, const std::string& path,
                                       PoseRequirement pose = PoseRequirement::kRequired);
nlohmann::json screen_to_json(const ScreenModel& screen);

Expected<SagGrid> sag_from_json(const nlohmann::json& j, const std::string& path);
nlohmann::json sag_to_json(const SagGrid& sag);

}  // namespace pmd
