// Upper bounds on every size that comes from a file or an option: every
// input is untrusted. Each is checked before anything of that size is
// allocated, so a corrupt or hostile dataset is refused with one message
// naming the field instead of exhausting memory. The reasons for each
// number are in docs/decisions.md ("Bounded inputs").
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace pmd::limits {

// Camera frames, decoded maps and panel images: at most 32768 px a side
// and 2^28 px in all (the largest machine-vision sensors are ~151 Mpx, 8K
// panels 33 Mpx). One 16-bit frame at the cap is 512 MiB.
inline constexpr int kMaxImageSidePx = 32768;
inline constexpr std::int64_t kMaxImagePixels = std::int64_t{1} << 28;

// Phase steps per period: beyond 64 the noise gain (1/sqrt(N)) is below
// what the 2 % modulation floor can use, and capture time grows linearly.
inline constexpr int kMaxSteps = 64;
// Fringe periods: at least 2 panel px (a shorter period cannot be shown:
// Nyquist), at most 2^20 px (the unwrapping rounds in float, exact below
// 2^22; every panel is far smaller).
inline constexpr double kMinPeriodPx = 2.0;
inline constexpr double kMaxPeriodPx = 1048576.0;
// Frames in one dataset: 2 axes x 8 periods x 64 steps.
inline constexpr std::size_t kMaxFrames = 1024;
// Camera samples over all frames of a dataset (frames x width x height):
// 2^32 samples is 8 GiB of 16-bit counts, 40x the default 48 frames of a
// 2.3 Mpx camera.
inline constexpr std::int64_t kMaxFrameSamples = std::int64_t{1} << 32;

// Mask erosion: the rim blur is 1-3 px; 50 px would erase a 100 px wafer.
inline constexpr int kMaxErodePx = 50;

// Reconstruction and result grids: at most 2^24 nodes (4096 x 4096; a
// 0.073 mm spacing over 300 mm is finer than any camera's footprint on the
// wafer). The RC's sparse solve needs ~1 KiB per node.
inline constexpr std::int64_t kMaxGridNodes = std::int64_t{1} << 24;
// The largest wafer or aperture, mm (450 mm wafers with a generous margin;
// the simulator's scene has the same bound).
inline constexpr double kMaxDiameterMm = 1000.0;

// JSON documents we read (dataset.json, calibration.json, camera.json,
// scenes, summaries): a dataset.json of 1024 frames is ~200 KiB, a
// calibration with a screen sag grid ~1 MiB. Nesting is limited so that a
// document's recursive copy and destruction cannot exhaust the stack.
inline constexpr std::uintmax_t kMaxJsonBytes = std::uintmax_t{64} << 20;
inline constexpr int kMaxJsonDepth = 100;

// Image files (PNG frames, TIFF maps): refused above this size before
// being read into memory (a 2^28 px float32 map compresses to less).
inline constexpr std::uintmax_t kMaxImageFileBytes = std::uintmax_t{2} << 30;

// Empty when a width x height image is within the limits above, else the
// reason in words (the caller names the field).
inline std::string image_size_problem(std::int64_t width, std::int64_t height) {
  const std::string side = " px is outside 1.." + std::to_string(kMaxImageSidePx) + " px";
  if (width < 1 || width > kMaxImageSidePx) return "width " + std::to_string(width) + side;
  if (height < 1 || height > kMaxImageSidePx) return "height " + std::to_string(height) + side;
  if (width * height > kMaxImagePixels)
    return std::to_string(width) + " x " + std::to_string(height) + " = " + std::to_string(width * height) +
           " px is above the limit of " + std::to_string(kMaxImagePixels) + " px";
  return {};
}

}  // namespace pmd::limits
