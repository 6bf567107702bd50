// A complete calibration.json content for file-format tests: the section
// 6.1 rig of the simulator, a stage frame, a 3 x 2 sag grid, three mirrors
// and two sources. Shared by the calibration-file tests and the golden-file
// generator (tests/unit/dataset/test_golden.cpp).
#pragma once

#include <ctime>
#include <string>

#include "dataset/calibration_file.hpp"
#include "sim/scene.hpp"

namespace pmd::test {

inline CalibrationFile sample_calibration() {
  const sim::Scene s = sim::default_scene();
  CalibrationFile c;
  c.camera = s.camera;
  c.has_stage = true;
  c.screen = s.screen;
  SagGrid g;
  g.nx = 3;
  g.ny = 2;
  g.u0 = 100;
  g.v0 = 50;
  g.du = 1000;
  g.dv = 1000;
  g.z_mm = {0, 0.1, 0.2, -0.1, 0.0, 0.3};
  c.screen.sag = g;
  for (int k = 0; k < 3; ++k)
    c.mirrors.push_back({"poses/p" + std::to_string(k), Eigen::Vector3d(0.1 * k, -0.4, -0.9).normalized(), 630.0 + k,
                         1e-4, 2e-3, {20000, 0.005, 0.02, 0.004, 0.009, 0.02}});
  c.stage = StageRecord{"flat", 10.0, "notch", 1e-5, 1e-4, 1e-3, 0.06, 300.01, 0.05, {15000, 0.005, 0.02, 0.004, 0.009, 0.02}};
  c.camera_rms_px = 0.12;
  c.camera_std = {1.7, 1.7, 2.8, 2.0, {0.005, 0.1, 1e-4, 1e-4, 0.7}};
  c.screen_rotation_std_deg = {1e-4, 5e-5, 3e-5};
  c.screen_translation_std_mm = {4e-4, 2e-3, 2e-3};
  c.sigma0_mm = 0.0032;
  c.residuals = {60000, 0.0045, 0.018, 0.0038, 0.008, 0.015};
  c.residuals_without_sag = c.residuals;
  c.sag_pv_mm = 0.4;
  c.sources = {{"camera", "camera.json", std::string(64, 'a')}, {"pose", "poses/p0", std::string(64, 'b')}};
  c.created = "2025-11-20T14:03:07Z";
  c.software = "pmd-lab test";
  return c;
}

// The sample made this second (its `created` now, in ISO 8601 UTC), for
// tests of a calibration's age.
inline CalibrationFile sample_calibration_made_now() {
  CalibrationFile c = sample_calibration();
  const std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  c.created = buf;
  return c;
}

}  // namespace pmd::test
