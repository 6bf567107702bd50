// Sampling the decoded screen-coordinate maps (camera grid) at sub-pixel
// positions. Bicubic (Keys, a = -0.5) where the 4x4 neighbourhood is valid,
// bilinear where only the 2x2 one is, NaN otherwise: the decoded maps are
// smooth, and bilinear interpolation alone would bias the screen point by
// about h^2/8 times its curvature.
#pragma once

#include <Eigen/Core>

#include "metrology/core/grid.hpp"

namespace pmd {

// Both maps at (px, py); false if either is not available there.
bool sample_uv(const Image<float>& u, const Image<float>& v, double px, double py, double* u_out, double* v_out);

}  // namespace pmd
