// The per-row kernels of the fringe decode (decode.cpp), one row of one
// (axis, period) group at a time: the N-step sums, the phase, modulation
// and residual noise, and that group's step of the temporal unwrapping,
// fused so that nothing but the frames and the axis's running estimate
// crosses memory. Internal to the decoder; tests use it to compare the
// instruction sets.
//
// Every pixel sees the same operations in the same order whatever the
// lane width, the instruction set, its column or the rows of a call, and
// the file is built without floating-point contraction (no FMA): the
// decode gives the same bits on every x86-64 (and on an ARM controller).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "metrology/core/isa.hpp"

namespace pmd::decode_kernels {

// The instruction sets the kernels are built for (metrology/core/isa.hpp).
using cpu::Isa;
using cpu::is_supported;
using cpu::name;
using cpu::supported;
using cpu::widest;

// One (axis, period) group's constants.
struct Group {
  int steps = 0;                   // N
  const float* cosd = nullptr;     // cos(2 pi n / N), N of them
  const float* sind = nullptr;     // sin(2 pi n / N)
  float max_count = 0;             // 2^bit_depth - 1
  // The unwrapping (decode.cpp, SequenceDecoder::State::fold_ready).
  float period = 0;                // T, screen px
  float noise_gain = 0;            // T / (2 pi) * sqrt(2 / N)
  float order_residual = 0;        // above it the order is ambiguous (infinity for the coarsest)
  float weight_scale = 0;          // 1: the period makes the coordinate, 0: it picks the order only
  bool first = false;              // the axis's coarsest period: starts the estimate at `start`
  float start = 0;                 // the first estimate, screen px (the screen's centre)
  bool last = false;               // the axis's finest period: writes the coordinate
  float min_modulation = 0;        // counts; below it a pixel is rejected (last only)
};

// One row of an axis's running estimate and of the decode's outputs. The
// estimate is read unless `first` and written unless `last`; reject,
// coord and sigma are written by the last group only.
struct AxisRow {
  float* prev = nullptr;    // the estimate so far, screen px
  float* sum_w = nullptr;   // the sums of the inverse-variance fusion
  float* sum_wu = nullptr;
  float* sum_w2s2 = nullptr;
  std::uint32_t* bad = nullptr;  // RejectReason bits so far
  float* modulation = nullptr;   // smallest B over every group so far (both axes), counts
  std::uint8_t* reject = nullptr;
  float* coord = nullptr;
  float* sigma = nullptr;
};

// Folds one group's row (rows[n]: step n's row, `width` samples) into the
// axis's estimate.
// `isa` must be supported by this CPU.
void fold(Isa isa, const std::uint16_t* const* rows, const Group& g, const AxisRow& r, int width);

// One group's decoded row, for decode_phase().
struct PhaseRow {
  float* phase = nullptr;       // wrapped, [0, 2 pi)
  float* modulation = nullptr;  // B, counts
  float* background = nullptr;  // A, counts
  float* noise = nullptr;       // residual sigma, counts
  std::uint8_t* clipped = nullptr;
};
void phase(Isa isa, const std::uint16_t* const* rows, const Group& g, const PhaseRow& out, int width);

// Subtracts a table of the finest period's panel-periodic error from every
// finite coordinate of a map (decode.cpp, correct_periodic_error):
// lut[k], k = 0 .. bins, belongs to the place (k + 0.5) / bins of the
// period, lut[bins] = lut[0]; linear between bins.
void subtract_periodic(Isa isa, float* coord, std::size_t n, const double* lut, int bins, double inv_period);

// The kernels' atan2: |error| < 5e-7 rad, result in (-pi, pi].
float atan2(float y, float x);

}  // namespace pmd::decode_kernels
