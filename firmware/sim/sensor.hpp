// The sensor's last step: a signal image (fraction of full scale) to raw
// counts, with photon and read noise, quantized and clipped.
#pragma once

#include <cstdint>
#include <span>

namespace pmd::sim {

struct SensorNoise {
  int bit_depth = 12;          // counts 0 .. 2^bit_depth - 1
  double dark_level_fs = 0.0;  // the photon noise acts on the signal above it
  double read_noise_fs = 0.0;  // Gaussian sigma; 0 = off
  double full_well_e = 0.0;    // electrons at full scale; 0 = no photon noise
};

// counts[i] = round(clip((signal[i] + sigma_i z_i) * (2^b - 1))) with
// sigma_i^2 = read^2 + max(signal[i] - dark, 0) / full_well and z_i the
// i-th normal() of an Rng seeded with `seed` (no draws without noise).
// Rounds half up; a signal that is not a number counts 0. The two spans
// have the same size.
void expose(std::span<const float> signal, const SensorNoise& noise, std::uint64_t seed, std::span<std::uint16_t> counts);

}  // namespace pmd::sim
