// What is on the support for one measurement, as the controller knows it,
// and the simulated tool that renders it. A real stage holds the wafer the
// handler put there and needs none of this; on the simulated tool
// (hal/sim) the sample is placed in the simulated world before the
// capture, and the rig's own camera and screen are what it measures with
// unless it is given a calibration.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd::hal {

// Where in its process the wafer is measured: on its own, before the film
// is deposited, after it.
enum class SampleStage { kSingle, kPre, kPost };

// A reference sphere on the support pins (calibration step 5): its
// nominal radius (> 0 concave), reflecting diameter and apex height.
struct ReferenceSphere {
  double radius_mm = 500;
  double aperture_mm = 150;
  double apex_z_mm = 0;
};

struct Sample {
  std::string wafer_id;
  SampleStage stage = SampleStage::kSingle;
  std::uint64_t measurement_id = 0;       // a simulated capture's noise differs per measurement
  std::optional<ReferenceSphere> sphere;  // the reference sphere instead of a wafer
};

class Simulation {
 public:
  virtual ~Simulation() = default;
  // Puts the sample in the simulated world: the sphere, or the wafer of a
  // simulated wafer id (docs/config.md); any other id leaves the scene as
  // it is.
  virtual Status place(const Sample& sample) = 0;
  // The wafer diameter of a simulated wafer id, nothing for another id
  // (the built-in recipe that a start without a recipe gets).
  virtual std::optional<double> wafer_diameter_mm(const std::string& wafer_id) const = 0;
  // The rig's own camera and screen.
  virtual CameraModel camera() const = 0;
  virtual ScreenModel screen() const = 0;
};

}  // namespace pmd::hal
