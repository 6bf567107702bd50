// Helpers shared by the simulator tests.
#pragma once

#include <cmath>
#include <cstdint>
#include <numbers>
#include <vector>

#include "metrology/core/grid.hpp"
#include "sim/scene.hpp"

namespace pmd::sim::testing {

// The default rig with the camera binned by `factor` (same field of view,
// fewer pixels) and no blur, so render tests run quickly.
inline Scene small_scene(double diameter_mm = 300.0, int factor = 4) {
  Scene s = default_scene(diameter_mm);
  CameraModel& c = s.camera;
  const double k = 1.0 / factor;
  c.width /= factor;
  c.height /= factor;
  c.K(0, 0) *= k;
  c.K(1, 1) *= k;
  c.K(0, 2) = (c.K(0, 2) + 0.5) * k - 0.5;
  c.K(1, 2) = (c.K(1, 2) + 0.5) * k - 0.5;
  s.render.blur_sigma_px = 0.0;
  return s;
}

// A sequence of one coarse period (covering the panel) and one short
// period per axis.
inline FringeSequence two_period_sequence(double short_period_px, int steps = 8) {
  FringeSequence q;
  q.periods_u_px = {4080.0, short_period_px};
  q.periods_v_px = {2295.0, short_period_px};
  q.steps = steps;
  return q;
}

// Phase of N phase-shifted samples (DESIGN.md: atan2(-sum I sin d, sum I cos d)).
inline double decode_phase(const std::vector<double>& I) {
  const int N = static_cast<int>(I.size());
  double s = 0, c = 0;
  for (int n = 0; n < N; ++n) {
    const double d = 2.0 * std::numbers::pi * n / N;
    s += I[static_cast<std::size_t>(n)] * std::sin(d);
    c += I[static_cast<std::size_t>(n)] * std::cos(d);
  }
  return std::atan2(-s, c);
}

inline double wrap_pi(double a) { return std::remainder(a, 2.0 * std::numbers::pi); }

}  // namespace pmd::sim::testing
