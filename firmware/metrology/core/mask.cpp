#include "metrology/core/mask.hpp"

#include <algorithm>
#include <vector>

namespace pmd {

namespace {

// out[x] = 1 iff in[x - r .. x + r] are all nonzero, `in` padded with r
// samples of the border's value on either side. Byte-wide and branch-free
// so the loop vectorises.
void and_window(const std::uint8_t* __restrict in, int n, int r, std::uint8_t* __restrict out) {
  for (int x = 0; x < n; ++x) {
    std::uint8_t all = 1;
    for (int k = 0; k <= 2 * r; ++k) all &= static_cast<std::uint8_t>(in[x + k] != 0);
    out[x] = all;
  }
}

}  // namespace

// Separable: rows, then columns, each a windowed AND. O(pixels x r) in
// byte-wide vector operations, and every pass runs along rows, so the
// column pass reads memory in order: for the few pixels the decode erodes
// (3 by default, 50 at most) several times faster than run lengths that
// walked down the columns.
Image<std::uint8_t> erode(const Image<std::uint8_t>& mask, int r, Border border) {
  if (r <= 0) return mask;
  const int W = mask.width, H = mask.height;
  const auto w = static_cast<std::size_t>(W);
  const std::uint8_t outside = border == Border::kValid ? 1 : 0;
  Image<std::uint8_t> rows(W, H, 0), out(W, H, 0);
  std::vector<std::uint8_t> line(w + 2 * static_cast<std::size_t>(r), outside);
  for (int y = 0; y < H; ++y) {
    std::copy_n(mask.data.data() + static_cast<std::size_t>(y) * w, w, line.data() + r);
    and_window(line.data(), W, r, rows.data.data() + static_cast<std::size_t>(y) * w);
  }
  for (int y = 0; y < H; ++y) {
    std::uint8_t* __restrict o = out.data.data() + static_cast<std::size_t>(y) * w;
    const bool cut = outside == 0 && (y - r < 0 || y + r >= H);  // the window leaves the image
    if (cut) continue;                                            // out stays 0
    std::fill(o, o + w, std::uint8_t{1});
    for (int yy = std::max(0, y - r); yy <= std::min(H - 1, y + r); ++yy) {
      const std::uint8_t* __restrict in = rows.data.data() + static_cast<std::size_t>(yy) * w;
      for (std::size_t x = 0; x < w; ++x) o[x] &= in[x];
    }
  }
  return out;
}

}  // namespace pmd
