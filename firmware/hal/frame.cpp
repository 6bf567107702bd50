#include "hal/frame.hpp"

#include <array>
#include <bit>
#include <cstdint>
#include <cstring>

namespace pmd::hal {
namespace {

struct FormatName {
  PixelFormat format;
  std::string_view name;
  int bits;
};
constexpr std::array<FormatName, 8> kFormats{{
    {PixelFormat::kMono8, "Mono8", 8},
    {PixelFormat::kMono10, "Mono10", 10},
    {PixelFormat::kMono10Packed, "Mono10Packed", 10},
    {PixelFormat::kMono10p, "Mono10p", 10},
    {PixelFormat::kMono12, "Mono12", 12},
    {PixelFormat::kMono12Packed, "Mono12Packed", 12},
    {PixelFormat::kMono12p, "Mono12p", 12},
    {PixelFormat::kMono16, "Mono16", 16},
}};

std::uint16_t byte_at(const std::byte* p, std::size_t i) { return std::to_integer<std::uint16_t>(p[i]); }

// Bytes from one row to the next: the frame's, or rows back to back (0).
std::size_t stride_of(const FrameInfo& info) { return info.stride == 0 ? row_bytes(info.format, info.width) : info.stride; }

// One row of `width` pixels from `src` into `dst`.
void unpack_row(PixelFormat f, const std::byte* src, int width, std::uint16_t* dst) {
  const auto w = static_cast<std::size_t>(width);
  switch (f) {
    case PixelFormat::kMono8:
      for (std::size_t x = 0; x < w; ++x) dst[x] = byte_at(src, x);
      return;
    case PixelFormat::kMono10:
    case PixelFormat::kMono12:
    case PixelFormat::kMono16:
      // Little-endian 16-bit words, as GigE Vision and USB3 Vision send them.
      for (std::size_t x = 0; x < w; ++x)
        dst[x] = static_cast<std::uint16_t>(byte_at(src, 2 * x) | (byte_at(src, 2 * x + 1) << 8));
      return;
    case PixelFormat::kMono10Packed:
    case PixelFormat::kMono12Packed: {
      // Byte 0: pixel 0's high bits; byte 1: the low bits of pixel 0 (bits
      // 0..) and of pixel 1 (bits 4..); byte 2: pixel 1's high bits.
      const int low = f == PixelFormat::kMono12Packed ? 4 : 2;
      const std::uint16_t mask = static_cast<std::uint16_t>((1u << low) - 1u);
      for (std::size_t x = 0; x < w; ++x) {
        const std::size_t g = (x / 2) * 3;
        const std::uint16_t mid = byte_at(src, g + 1);
        if (x % 2 == 0)
          dst[x] = static_cast<std::uint16_t>((byte_at(src, g) << low) | (mid & mask));
        else
          dst[x] = static_cast<std::uint16_t>((byte_at(src, g + 2) << low) | ((mid >> 4) & mask));
      }
      return;
    }
    case PixelFormat::kMono10p:
    case PixelFormat::kMono12p: {
      // A little-endian bit stream: pixel x occupies bits [x*b, x*b + b).
      const std::size_t b = f == PixelFormat::kMono12p ? 12 : 10;
      for (std::size_t x = 0; x < w; ++x) {
        const std::size_t bit = x * b;
        const std::size_t i = bit / 8;
        const unsigned shift = static_cast<unsigned>(bit % 8);
        // shift is even and b + shift <= 16: two bytes always hold the
        // pixel, and both lie inside the row (row_bytes rounds up).
        const std::uint32_t v = byte_at(src, i) | (static_cast<std::uint32_t>(byte_at(src, i + 1)) << 8);
        dst[x] = static_cast<std::uint16_t>((v >> shift) & ((1u << b) - 1u));
      }
      return;
    }
  }
}

}  // namespace

std::string_view to_string(PixelFormat format) {
  for (const auto& f : kFormats)
    if (f.format == format) return f.name;
  return "unknown";
}

Expected<PixelFormat> parse_pixel_format(std::string_view name, const std::string& field) {
  for (const auto& f : kFormats)
    if (f.name == name) return f.format;
  std::string known;
  for (const auto& f : kFormats) known.append(known.empty() ? "" : ", ").append(f.name);
  return invalid(field, std::string("unknown pixel format \"").append(name).append("\" (known: ").append(known).append(")"));
}

int bit_depth(PixelFormat format) {
  for (const auto& f : kFormats)
    if (f.format == format) return f.bits;
  return 0;
}

std::size_t row_bytes(PixelFormat format, int width) {
  const auto w = static_cast<std::size_t>(width);
  switch (format) {
    case PixelFormat::kMono8: return w;
    case PixelFormat::kMono10:
    case PixelFormat::kMono12:
    case PixelFormat::kMono16: return 2 * w;
    case PixelFormat::kMono10Packed:
    case PixelFormat::kMono12Packed: return (3 * w + 1) / 2;
    case PixelFormat::kMono10p: return (10 * w + 7) / 8;
    case PixelFormat::kMono12p: return (12 * w + 7) / 8;
  }
  return 0;
}

Frame& Frame::operator=(Frame&& other) noexcept {
  if (this != &other) {
    reset();
    info_ = other.info_;
    bytes_ = other.bytes_;
    release_ = std::move(other.release_);
    other.bytes_ = {};
    other.release_ = nullptr;
  }
  return *this;
}

void Frame::reset() {
  bytes_ = {};
  if (release_) {
    auto release = std::move(release_);
    release_ = nullptr;
    release();
  }
}

Status check_frame_bytes(const FrameInfo& info, std::span<const std::byte> bytes) {
  if (info.width <= 0 || info.height <= 0)
    return Error{ErrorCode::kFormat, "frame", "has no pixels (" + std::to_string(info.width) + " x " + std::to_string(info.height) + ")"};
  const std::size_t rb = row_bytes(info.format, info.width);
  const std::size_t stride = stride_of(info);
  if (stride < rb)
    return Error{ErrorCode::kFormat, "frame.stride", std::to_string(stride) + " bytes is less than one row of " + std::string(to_string(info.format)) + " (" + std::to_string(rb) + ")"};
  const std::size_t need = stride * static_cast<std::size_t>(info.height - 1) + rb;
  if (bytes.size() < need)
    return Error{ErrorCode::kFormat, "frame " + std::to_string(info.frame_id),
                 std::to_string(bytes.size()) + " bytes, " + std::to_string(info.width) + " x " + std::to_string(info.height) + " " +
                     std::string(to_string(info.format)) + " needs " + std::to_string(need)};
  return Status::Ok();
}

std::optional<ImageView<std::uint16_t>> counts_view(const Frame& frame) {
  const FrameInfo& info = frame.info();
  if constexpr (std::endian::native != std::endian::little) return std::nullopt;
  if (info.format != PixelFormat::kMono10 && info.format != PixelFormat::kMono12 && info.format != PixelFormat::kMono16)
    return std::nullopt;
  if (!check_frame_bytes(info, frame.bytes()).ok()) return std::nullopt;
  const std::size_t stride = stride_of(info);
  const void* data = frame.bytes().data();
  if (stride % sizeof(std::uint16_t) != 0 || reinterpret_cast<std::uintptr_t>(data) % alignof(std::uint16_t) != 0)
    return std::nullopt;
  // The buffer holds the camera's little-endian 16-bit words, which is what
  // to_counts would copy them into.
  return ImageView<std::uint16_t>{static_cast<const std::uint16_t*>(data), info.width, info.height,
                                  stride / sizeof(std::uint16_t)};
}

Status to_counts(const FrameInfo& info, std::span<const std::byte> bytes, Image<std::uint16_t>& out) {
  PMD_TRY(check_frame_bytes(info, bytes));
  const std::size_t stride = stride_of(info);
  return catch_bad_alloc("frame", [&]() -> Status {
    if (out.width != info.width || out.height != info.height) out = Image<std::uint16_t>(info.width, info.height);
    for (int y = 0; y < info.height; ++y)
      unpack_row(info.format, bytes.data() + stride * static_cast<std::size_t>(y), info.width,
                 out.data.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(info.width));
    return Status::Ok();
  });
}

Expected<Image<std::uint16_t>> to_counts(const Frame& frame) {
  Image<std::uint16_t> out;
  PMD_TRY(to_counts(frame.info(), frame.bytes(), out));
  return out;
}

}  // namespace pmd::hal
