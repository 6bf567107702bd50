// Binary masks on the camera grid.
#pragma once

#include <cstdint>

#include "metrology/core/grid.hpp"

namespace pmd {

enum class Border { kValid, kInvalid };

// Chebyshev (square) erosion: out(x, y) = 1 iff every pixel within r of
// (x, y) is nonzero in `mask`. Pixels beyond the image count as `border`.
// Separable, O(pixels x r) in byte-wide vector operations.
Image<std::uint8_t> erode(const Image<std::uint8_t>& mask, int r, Border border);

}  // namespace pmd
