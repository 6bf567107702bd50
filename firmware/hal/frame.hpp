// A camera frame as the hardware delivers it: the bytes stay in the
// backend's buffer (no copy) until the Frame is destroyed, which hands the
// buffer back to the backend's bounded pool. Hold a frame only as long as
// the pipeline reads it: while every buffer is held the camera has nowhere
// to put the next frame and the backend counts an underrun.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <string_view>

#include "metrology/core/grid.hpp"
#include "metrology/core/image_view.hpp"
#include "base/status.hpp"

namespace pmd::hal {

// Monochrome pixel formats (GenICam PFNC names). "Packed" are the GigE
// Vision legacy layouts (two pixels in three bytes, the high bits of each
// pixel in a byte of its own); "p" are the PFNC LSB-first bit streams.
enum class PixelFormat {
  kMono8,
  kMono10,        // one pixel per 16-bit little-endian word, 10 bits used
  kMono10Packed,  // GigE Vision legacy: 2 pixels in 3 bytes
  kMono10p,       // PFNC: 4 pixels in 5 bytes, LSB first
  kMono12,
  kMono12Packed,  // GigE Vision legacy: 2 pixels in 3 bytes
  kMono12p,       // PFNC: 2 pixels in 3 bytes, LSB first
  kMono16,
};

std::string_view to_string(PixelFormat format);
// The format with this PFNC name. Errors name `field` and list the known names.
Expected<PixelFormat> parse_pixel_format(std::string_view name, const std::string& field);
int bit_depth(PixelFormat format);
// Bytes one row of `width` pixels takes (packed rows are whole bytes).
std::size_t row_bytes(PixelFormat format, int width);

struct FrameInfo {
  std::uint64_t frame_id = 0;          // the device's block / frame id
  std::uint64_t device_timestamp_ns = 0;  // the device's clock (0 when it has none)
  std::chrono::nanoseconds host_timestamp{0};  // CLOCK_MONOTONIC when the frame was complete on the host
  int width = 0, height = 0;
  PixelFormat format = PixelFormat::kMono8;
  std::size_t stride = 0;  // bytes from one row to the next
};

class Frame {
 public:
  Frame() = default;
  // `release` runs once, when the frame is destroyed or reset.
  Frame(FrameInfo info, std::span<const std::byte> bytes, std::function<void()> release)
      : info_(info), bytes_(bytes), release_(std::move(release)) {}
  Frame(Frame&& other) noexcept { *this = std::move(other); }
  Frame& operator=(Frame&& other) noexcept;
  Frame(const Frame&) = delete;
  Frame& operator=(const Frame&) = delete;
  ~Frame() { reset(); }

  const FrameInfo& info() const { return info_; }
  std::span<const std::byte> bytes() const { return bytes_; }
  bool empty() const { return bytes_.empty(); }
  // Hands the buffer back now.
  void reset();

 private:
  FrameInfo info_;
  std::span<const std::byte> bytes_;
  std::function<void()> release_;
};

// Whether `bytes` hold the frame: height rows of the format's row bytes at
// its stride (stride 0: rows back to back). Errors (kFormat) name the frame.
Status check_frame_bytes(const FrameInfo& info, std::span<const std::byte> bytes);

// The frame's pixels in place, without a copy, where they already are
// 16-bit counts: Mono10, Mono12 and Mono16 (little-endian words) at an
// even stride and address, on a little-endian host. std::nullopt for the
// other formats (Mono8, the packed ones), for a layout that is not so, and
// for bytes that check_frame_bytes refuses: those go through to_counts.
// The view is valid while the frame holds its buffer.
std::optional<ImageView<std::uint16_t>> counts_view(const Frame& frame);

// The frame's pixels as 16-bit counts (the camera's bit depth, not
// rescaled), whatever the packing. Errors (kFormat): the buffer is shorter
// than height rows of the format's row bytes at the frame's stride.
Expected<Image<std::uint16_t>> to_counts(const Frame& frame);
// The same into an existing image (resized; no allocation when it already fits).
Status to_counts(const FrameInfo& info, std::span<const std::byte> bytes, Image<std::uint16_t>& out);

}  // namespace pmd::hal
