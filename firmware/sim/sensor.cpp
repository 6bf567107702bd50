#include "sim/sensor.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>

#include "sim/rng.hpp"

// Built -O3 -fno-math-errno (CMakeLists.txt): the per-pixel loops below
// vectorize (sqrt included, which errno would keep scalar); the same bits
// as scalar code, since every operation is IEEE-rounded and no two are
// contracted. One deviate per pixel in pixel order, whatever the blocks.

namespace pmd::sim {
namespace {

// s * maxc rounded half up, clipped to [0, maxc]; written as selects so
// that the loops vectorize. A NaN fails q > 0 and counts 0.
inline std::uint16_t quantize(double s, double maxc) {
  double q = s * maxc + 0.5;
  q = q > 0.0 ? q : 0.0;
  q = q < maxc ? q : maxc;
  return static_cast<std::uint16_t>(static_cast<std::int32_t>(q));  // q >= 0: truncation
}

}  // namespace

void expose(std::span<const float> signal, const SensorNoise& noise, std::uint64_t seed, std::span<std::uint16_t> counts) {
  const double maxc = static_cast<double>((1 << noise.bit_depth) - 1);
  const std::size_t n = std::min(signal.size(), counts.size());
  const float* in = signal.data();
  std::uint16_t* out = counts.data();
  if (!(noise.read_noise_fs > 0) && !(noise.full_well_e > 0)) {
    for (std::size_t i = 0; i < n; ++i) out[i] = quantize(in[i], maxc);
    return;
  }
  Rng rng(seed);
  const double dark = noise.dark_level_fs, read = noise.read_noise_fs;
  const double read2 = read * read, inv_fw = noise.full_well_e > 0 ? 1.0 / noise.full_well_e : 0.0;
  // The deviates a block at a time (Rng::normals keeps the generator in
  // registers), then the block's pixels.
  std::array<double, 4096> z;
  for (std::size_t b = 0; b < n; b += z.size()) {
    const std::size_t m = std::min(z.size(), n - b);
    rng.normals({z.data(), m});
    const float* s = in + b;
    std::uint16_t* d = out + b;
    if (noise.full_well_e > 0) {
      for (std::size_t i = 0; i < m; ++i) {
        const double si = s[i];
        const double above = si - dark > 0.0 ? si - dark : 0.0;
        d[i] = quantize(si + std::sqrt(read2 + above * inv_fw) * z[i], maxc);
      }
    } else {
      for (std::size_t i = 0; i < m; ++i) d[i] = quantize(s[i] + read * z[i], maxc);
    }
  }
}

}  // namespace pmd::sim
