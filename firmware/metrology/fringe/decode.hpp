// Phase decoding and temporal unwrapping (DESIGN.md "Fringes").
//
// For each (axis, period) group of N equally shifted frames, the
// least-squares N-step estimate per camera pixel is
//   phase      = atan2(-sum I_n sin d_n, sum I_n cos d_n),  d_n = 2*pi*n/N
//   modulation = (2/N) * sqrt(S^2 + C^2),  background = mean of I_n
// and the residual of that fit estimates the pixel's intensity noise.
// Temporal unwrapping starts from the coarsest period (which covers the
// screen, so its phase is already absolute) and walks to finer periods,
// choosing each fringe order from the previous estimate; a pixel whose
// order choice is ambiguous is rejected. The absolute screen coordinate is
// the inverse-variance weighted mean of every period's estimate.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "metrology/core/grid.hpp"
#include "metrology/core/image_view.hpp"
#include "base/status.hpp"
#include "metrology/fringe/decode_kernels.hpp"
#include "metrology/fringe/pattern.hpp"

namespace pmd {

struct DecodeOptions {
  // Minimum fringe modulation B of every period, as a fraction of full
  // scale. Below it the phase is noise (no wafer, stage, dust).
  double min_modulation_fs = 0.02;
  // A pixel is rejected when, at the finer period, the coarser estimate sits
  // further than this fraction of the finer period from the nearest order.
  // 0.5 would never reject; 0.25 leaves 4 sigma for sigma = T/16.
  double max_order_residual = 0.25;
  // Valid mask is eroded by this many pixels. The lens blur carries fringes
  // onto the first dark pixel beyond a boundary (wafer rim, scattering die),
  // which then decodes, and mixes the dark into the next rings, which biases
  // them: with blur sigma 0.8 px at 0.5 mm per pixel the 3rd ring inside the
  // raw boundary is still 3.8x noisier than the interior, the 4th is not
  // (docs/decisions.md).
  int erode_px = 3;
  // Of the eroded rings, the inner ones still look at the wafer; up to
  // min(extend_px, erode_px - 1) of them get their coordinate from a local
  // quadratic fit of the kept pixels (edge_extension.hpp), so the data
  // reach the boundary without the blur's bias. 0 = none (calibration
  // keeps the eroded mask: its rim detection reads it).
  int extend_px = 2;
  // false: the coordinate is the finest period's estimate, the coarser
  // periods only choose its fringe order. true: all periods' estimates are
  // fused with weights (B/T)^2 (the behaviour until the stripe fix), which
  // lets the coarser periods' systematic error in (T/32 times larger in px).
  bool fuse_periods = false;
  // Removes the finest period's panel-periodic error (8-bit levels, gamma,
  // panel pixel structure: it repeats every T/gcd(T, N) panel px), measured
  // on the decoded map itself: residuals of a local quadratic binned by the
  // coordinate modulo that period. Only without fuse_periods.
  bool periodic_correction = true;
  // The instruction set of the per-row kernels; unset: the widest this CPU
  // has. Every one gives the same bits (decode_kernels.hpp); tests and
  // benchmarks compare them.
  std::optional<decode_kernels::Isa> instruction_set = std::nullopt;
  // Bands of rows the fold and the passes after it are cut into, run
  // through parallel_for (the decoder starts no thread of its own: the
  // caller owns the threads and decides when the controller has a core to
  // spare). 1: one band, on the caller's thread. Every pixel sees the same
  // operations whatever the bands: the same bits.
  int parallel_tasks = 1;
  // Runs task(0) .. task(count - 1), each once, possibly at the same time
  // on other threads, and returns when all have run. Needed when
  // parallel_tasks > 1.
  std::function<void(int count, const std::function<void(int)>& task)> parallel_for = nullptr;
};

// min_modulation_fs inside 0..1, max_order_residual inside (0, 0.5],
// erode_px and extend_px inside 0..limits::kMaxErodePx, an
// instruction_set this CPU has, parallel_tasks 1..64 (above 1 with a
// parallel_for).
Status validate(const DecodeOptions& options);

// Decoded phase of one (axis, period) group, on the camera grid.
struct PhaseMap {
  Image<float> phase;       // wrapped, [0, 2*pi)
  Image<float> modulation;  // B, counts
  Image<float> background;  // A, counts
  Image<float> noise;       // residual intensity sigma, counts (0 when N == 3)
  Image<std::uint8_t> clipped;  // 1 if any step hit 0 or the maximum count
};

// Least-squares N-step decode of one group. `steps[n]` is the frame of step
// n; all frames have the same size. max_count = 2^bit_depth - 1.
PhaseMap decode_phase(std::span<const Image<std::uint16_t>* const> steps, int max_count,
                      decode_kernels::Isa isa = decode_kernels::widest());

// Why a pixel was rejected (a bit set per reason).
enum RejectReason : std::uint8_t {
  kRejectNone = 0,
  kRejectLowModulation = 1,
  kRejectClipped = 2,   // a step hit 0 or the maximum count (modulation was adequate)
  kRejectOrder = 4,     // fringe orders of two periods disagree
  kRejectEroded = 8,    // within erode_px of a rejected pixel
};

struct DecodeStats {
  std::size_t pixels = 0, valid = 0, low_modulation = 0, clipped = 0, order_errors = 0, eroded = 0;
  std::size_t extended = 0;  // eroded pixels given a fitted coordinate (counted in valid and eroded too)
};

struct DecodeResult {
  Image<float> u, v;              // absolute screen coordinates, px; NaN where rejected
  Image<float> sigma_u, sigma_v;  // 1-sigma uncertainty of u and v from the fit residuals, px
  Image<float> modulation;        // smallest B over all groups, fraction of full scale
  Image<std::uint8_t> reject;     // RejectReason bits, 0 = valid
  DecodeStats stats;
  std::vector<std::string> warnings;  // e.g. the section 6.3 period rule
};

// One captured frame and what was displayed for it.
struct CapturedFrame {
  FringeFrame shown;
  const Image<std::uint16_t>* image = nullptr;
};

// Decodes a sequence as its frames arrive. Groups are folded into their
// axis's estimate in one fixed order, u coarsest to finest, then v
// coarsest to finest, each as soon as its N steps are in and the groups
// before it are folded, and its frames are let go then. Frames that arrive
// in that order (FringeSequence::frames()) are therefore held one group at
// a time: 8 of 48 frames for the default sequence, against all 48 for a
// decode after the capture. decode() is this decoder fed every frame at
// once, so both give the same bits whatever the order of arrival.
class SequenceDecoder {
 public:
  // The frames to come (what will be shown for each), checked as decode()
  // checks them: fields "frames[i].axis", ".period_px", ".steps", ".step",
  // "steps" (a step missing), "axis", "period_px" (coarsest too short),
  // "bit_depth", and the options.
  static Expected<SequenceDecoder> create(std::span<const FringeFrame> plan, int bit_depth, int screen_width_px,
                                          int screen_height_px, const DecodeOptions& options = {});
  SequenceDecoder(SequenceDecoder&&) noexcept;
  SequenceDecoder& operator=(SequenceDecoder&&) noexcept;
  ~SequenceDecoder();

  // Frame k of the plan. The first frame sets the image size (bounded by
  // limits::image_size_problem); every later one must have it. The owned
  // form keeps the image until its group is folded; the borrowed one
  // needs it alive until then (at the latest until finish()). Errors name
  // "frames[k]" or "frames[k].file"; on bad_alloc, "frames".
  Status add(std::size_t k, Image<std::uint16_t>&& image);
  Status add(std::size_t k, const Image<std::uint16_t>* image);
  // A frame read in place (a camera's buffer: no copy). `owner` keeps its
  // samples alive; the decoder lets it go once the frame's group is folded
  // (or the frame is refused, or the decoder is destroyed), which is when
  // a camera buffer goes back to its pool. The stride may exceed the width.
  Status add(std::size_t k, ImageView<std::uint16_t> frame, std::shared_ptr<const void> owner);
  // A borrowed frame that waits for finish() even when its group could be
  // folded: with every frame in memory already (decode()), one fold over
  // all groups keeps each row's running estimate in cache instead of
  // writing it full size between groups.
  Status add_deferred(std::size_t k, const Image<std::uint16_t>* image);
  // Every frame added: the unwrapped coordinates, the erosion, statistics.
  // Once only.
  Expected<DecodeResult> finish();

  std::size_t frames_held() const;       // added and not yet folded
  std::size_t peak_frames_held() const;  // the most at any time

 private:
  struct State;
  explicit SequenceDecoder(std::unique_ptr<State> s);
  // `samples`: what an Image holds (checked against width x height), or
  // std::nullopt for a view.
  Status add_checked(std::size_t k, ImageView<std::uint16_t> frame, std::optional<std::size_t> samples,
                     std::shared_ptr<const void> owner, bool fold);
  std::unique_ptr<State> s_;
};

// Groups frames by (axis, period), checks that each group is a complete set
// of 0..N-1 steps of one N >= 3 with equal mean/amp, that both axes are
// present and their coarsest period covers the screen, and decodes. Every
// size is bounded first (metrology/core/limits.hpp): frame count, steps,
// periods, image size, and that each image holds width x height samples.
// Errors name the field: "frames[i].step", "frames[i].axis", "period_px",
// "steps", "image" (size mismatch), "bit_depth".
Expected<DecodeResult> decode(std::span<const CapturedFrame> frames, int bit_depth, int screen_width_px,
                              int screen_height_px, const DecodeOptions& options = {});

// Vectorisable atan2 with |error| < 5e-7 rad, result in (-pi, pi].
float fast_atan2(float y, float x);

}  // namespace pmd
