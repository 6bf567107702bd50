// Geometric ray tracing of the rig, the ground truth of the tests: for a
// camera pixel centre, the pinhole ray (distortion removed) meets the wafer
// front surface (Newton, 1e-9 mm), reflects specularly about the normal
// (-zx, -zy, 1)/norm and meets the panel (intersect_screen, sag included)
// at screen pixel (u, v). With a rear reflection in the scene, a second ray
// leaves the front surface displaced by 2 h tan(theta_t) in the plane of
// incidence, parallel to the first, and meets the panel at (u2, v2).
#pragma once

#include <optional>

#include <Eigen/Core>

#include "metrology/core/grid.hpp"
#include "sim/scene.hpp"

namespace pmd::sim {

struct PixelTrace {
  Eigen::Vector2d pixel{0, 0};
  Eigen::Vector3d point_w{0, 0, 0};      // where the pixel's ray meets the front surface
  Eigen::Vector3d normal_w{0, 0, 1};     // unit normal (-zx, -zy, 1)/norm, toward the camera side
  Eigen::Vector3d incident_w{0, 0, -1};  // unit direction camera -> point
  Eigen::Vector3d reflected_w{0, 0, 1};  // unit specular direction
  Eigen::Vector2d slope{0, 0};           // (dz/dx, dz/dy) at point_w
  double residual_mm = 0;                // |z - h(x, y)| at point_w
  int iterations = 0;                    // Newton iterations used
  Eigen::Vector2d uv{kNaN, kNaN};        // screen pixel hit; NaN if the ray never meets the screen plane
  bool on_panel = false;                 // uv inside the panel: -0.5 .. W-0.5 and -0.5 .. H-0.5

  // Rear-surface reflection (only when the scene has one and the ray's
  // exit point lies on the wafer).
  bool has_rear = false;
  Eigen::Vector3d rear_exit_w{kNaN, kNaN, kNaN};
  Eigen::Vector2d uv_rear{kNaN, kNaN};
  bool rear_on_panel = false;
};

// Inside the panel's area (pixel centres 0 .. W-1, plus half a pixel).
bool on_panel(const ScreenModel& screen, const Eigen::Vector2d& uv);

// Mirror direction d about unit normal n: d - 2 (d.n) n.
inline Eigen::Vector3d reflect(const Eigen::Vector3d& d, const Eigen::Vector3d& n) { return d - 2.0 * d.dot(n) * n; }

// Precomputed per-scene context. Borrows the scene for its lifetime.
class Tracer {
 public:
  explicit Tracer(const Scene& scene);
  // Empty if the pixel does not see the wafer (ray misses the surface or
  // hits it outside the outline).
  std::optional<PixelTrace> trace(const Eigen::Vector2d& px) const;

 private:
  const Scene& s_;
  Eigen::Vector3d center_w_;
};

std::optional<PixelTrace> trace_pixel(const Scene& scene, const Eigen::Vector2d& px);

// Per camera pixel, the truth the decoder and the reconstruction must find.
struct TruthMaps {
  Image<float> u, v;              // screen px; NaN where no wafer or the reflection misses the panel
  Image<double> x, y, z;          // world point (mm); NaN where the pixel does not see the wafer
  Image<float> slope_x, slope_y;  // true dz/dx, dz/dy at the world point; NaN where no wafer
  int wafer_pixels = 0;           // pixels that see the wafer
  int panel_pixels = 0;           // of those, the ones whose reflection lands on the panel
};

// Traces every pixel centre (threads split the rows; results do not depend
// on the thread count).
TruthMaps trace_all(const Scene& scene, int threads = 2);

}  // namespace pmd::sim
