#include "metrology/core/mask.hpp"

#include <algorithm>
#include <vector>

namespace pmd {

namespace {

// Along one line of n samples read by get(k): 1 where the nonzero run
// through k reaches at least r beyond it on both sides.
template <class Get, class Set>
void erode_line(int n, int r, bool border_valid, std::vector<int>& before, Get get, Set set) {
  const int far = r + 1;  // a run this long is as good as unbounded
  int run = border_valid ? far : 0;
  for (int k = 0; k < n; ++k) before[static_cast<std::size_t>(k)] = run = get(k) ? std::min(run + 1, far) : 0;
  run = border_valid ? far : 0;
  for (int k = n - 1; k >= 0; --k) {
    run = get(k) ? std::min(run + 1, far) : 0;
    set(k, std::min(run, before[static_cast<std::size_t>(k)]) > r);
  }
}

}  // namespace

Image<std::uint8_t> erode(const Image<std::uint8_t>& mask, int r, Border border) {
  if (r <= 0) return mask;
  const int W = mask.width, H = mask.height;
  const bool bv = border == Border::kValid;
  Image<std::uint8_t> rows(W, H, 0), out(W, H, 0);
  std::vector<int> before(static_cast<std::size_t>(std::max(W, H)));
  for (int y = 0; y < H; ++y)
    erode_line(
        W, r, bv, before, [&](int x) { return mask(x, y) != 0; },
        [&](int x, bool ok) { rows(x, y) = ok ? 1 : 0; });
  for (int x = 0; x < W; ++x)
    erode_line(
        H, r, bv, before, [&](int y) { return rows(x, y) != 0; },
        [&](int y, bool ok) { out(x, y) = ok ? 1 : 0; });
  return out;
}

}  // namespace pmd
