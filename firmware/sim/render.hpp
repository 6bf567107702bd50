// Image formation: what the camera records while the panel shows a pattern.
//
// Per pixel that sees the wafer, signal (fraction of full scale)
//   s = dark + exposure * reflectance * (L(u, v) + M2/M1 * L(u2, v2))
// with L the panel luminance, (code/255)^panel_gamma per panel pixel,
// linearly interpolated between pixel centres and 0 outside the panel;
// pixels that see the stage get dark + stage_level. Then Gaussian lens
// blur, photon noise (Gaussian approximation, variance (s - dark)/full_well
// in fs^2), read noise, and quantization to 0 .. 2^bit_depth - 1 (clipped).
// Noise comes from a generator seeded by (scene seed, frame index), so a
// frame is bit-identical whatever the thread count.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "metrology/core/grid.hpp"
#include "metrology/fringe/pattern.hpp"
#include "sim/scene.hpp"
#include "sim/trace_cache.hpp"

namespace pmd::sim {

struct RenderedSequence {
  std::vector<FringeFrame> frames;             // scene.sequence.frames(), in order
  std::vector<Image<std::uint16_t>> images;    // raw counts, one per frame
};

// A scene traced once (both reflections), ready to render any number of
// frames. Thread-safe for concurrent render calls.
class Renderer {
 public:
  // Validates the scene and traces every camera pixel with `threads` workers
  // (or takes the tables from the trace cache, when PMD_SIM_TRACE_CACHE
  // names one: sim/trace_cache.hpp).
  static Expected<Renderer> create(const Scene& scene, int threads = 2);

  // The panel showing `frame` (8-bit codes pre-compensated for
  // render.precomp_gamma, as pattern_profile()); frame_index seeds the noise.
  Image<std::uint16_t> render_frame(const FringeFrame& frame, std::uint64_t frame_index) const;
  // The panel showing 8-bit codes constant along the other axis: one code
  // per panel column (axis u) or row (axis v).
  Expected<Image<std::uint16_t>> render_profile(Axis axis, std::span<const std::uint8_t> codes,
                                                std::uint64_t frame_index) const;
  // The panel showing any 8-bit image (row-major, height_px rows of width_px),
  // interpolated bilinearly between pixel centres.
  Expected<Image<std::uint16_t>> render_panel(std::span<const std::uint8_t> codes, std::uint64_t frame_index) const;

  const Scene& scene() const { return scene_; }
  std::size_t lit_pixels() const { return t_.idx.size(); }  // pixels that receive light from the panel

 private:
  Renderer() = default;
  std::vector<float> luminance(std::span<const std::uint8_t> codes) const;
  Image<std::uint16_t> profile_frame(Axis axis, std::span<const std::uint8_t> codes, std::uint64_t frame_index) const;
  // Blur, noise and quantization of a signal image (modified in place).
  Image<std::uint16_t> finish(std::vector<float>& signal, std::uint64_t frame_index) const;

  static Expected<TraceTables> trace(const Scene& scene, int threads);

  Scene scene_;
  std::vector<float> lut_;  // code -> panel luminance
  TraceTables t_;           // base: dark + stage level (no panel light)
};

// Traces the scene and renders scene.sequence.frames(), frame k seeded with
// (render.seed, k); `threads` workers trace rows, then share the frames.
Expected<RenderedSequence> render(const Scene& scene, int threads = 2);

}  // namespace pmd::sim
