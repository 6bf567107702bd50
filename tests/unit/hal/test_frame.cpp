// Unpacking every pixel format against a packer written from the GenICam
// PFNC and GigE Vision definitions bit by bit (not from the unpacker).
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "hal/frame.hpp"

namespace pmd::hal {
namespace {

// Sets `bits` bits of `value` at bit position `pos` of a little-endian bit stream.
void put_bits(std::vector<std::byte>& out, std::size_t pos, unsigned bits, unsigned value) {
  for (unsigned b = 0; b < bits; ++b) {
    const std::size_t bit = pos + b;
    if ((value >> b) & 1u) out[bit / 8] |= static_cast<std::byte>(1u << (bit % 8));
  }
}

std::vector<std::byte> pack_row(PixelFormat f, const std::vector<std::uint16_t>& px) {
  std::vector<std::byte> out(row_bytes(f, static_cast<int>(px.size())), std::byte{0});
  for (std::size_t x = 0; x < px.size(); ++x) {
    const unsigned v = px[x];
    switch (f) {
      case PixelFormat::kMono8: put_bits(out, 8 * x, 8, v); break;
      case PixelFormat::kMono10:
      case PixelFormat::kMono12:
      case PixelFormat::kMono16: put_bits(out, 16 * x, 16, v); break;
      case PixelFormat::kMono10p: put_bits(out, 10 * x, 10, v); break;
      case PixelFormat::kMono12p: put_bits(out, 12 * x, 12, v); break;
      case PixelFormat::kMono10Packed:
      case PixelFormat::kMono12Packed: {
        // GigE Vision 2.0, "Mono12Packed": byte 0 = p0[11:4], byte 1 = p0[3:0]
        // | p1[3:0] << 4, byte 2 = p1[11:4]; Mono10Packed the same with 2 low bits.
        const unsigned low = f == PixelFormat::kMono12Packed ? 4 : 2;
        const std::size_t g = (x / 2) * 3;
        if (x % 2 == 0) {
          put_bits(out, 8 * g, 8, v >> low);
          put_bits(out, 8 * (g + 1), low, v & ((1u << low) - 1));
        } else {
          put_bits(out, 8 * (g + 2), 8, v >> low);
          put_bits(out, 8 * (g + 1) + 4, low, v & ((1u << low) - 1));
        }
        break;
      }
    }
  }
  return out;
}

TEST(Frame, EveryFormatUnpacksToItsCounts) {
  for (PixelFormat f : {PixelFormat::kMono8, PixelFormat::kMono10, PixelFormat::kMono10Packed, PixelFormat::kMono10p,
                        PixelFormat::kMono12, PixelFormat::kMono12Packed, PixelFormat::kMono12p, PixelFormat::kMono16}) {
    SCOPED_TRACE(std::string(to_string(f)));
    const unsigned maxv = (1u << bit_depth(f)) - 1;
    for (int width : {1, 2, 3, 4, 5, 7, 33}) {
      const int height = 3;
      std::vector<std::vector<std::uint16_t>> rows;
      std::vector<std::byte> bytes;
      const std::size_t stride = row_bytes(f, width) + 3;  // padded rows, as some cameras send
      for (int y = 0; y < height; ++y) {
        std::vector<std::uint16_t> px;
        for (int x = 0; x < width; ++x) px.push_back(static_cast<std::uint16_t>((x * 2654435761u + static_cast<unsigned>(y) * 40503u) % (maxv + 1)));
        px[0] = static_cast<std::uint16_t>(maxv);  // all bits set somewhere
        std::vector<std::byte> row = pack_row(f, px);
        row.resize(stride, std::byte{0xAA});
        bytes.insert(bytes.end(), row.begin(), row.end());
        rows.push_back(px);
      }
      bytes.erase(bytes.end() - 3, bytes.end());  // the last row needs no padding
      FrameInfo info;
      info.width = width;
      info.height = height;
      info.format = f;
      info.stride = stride;
      Image<std::uint16_t> out;
      ASSERT_TRUE(to_counts(info, bytes, out).ok()) << width;
      for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x) ASSERT_EQ(out(x, y), rows[static_cast<std::size_t>(y)][static_cast<std::size_t>(x)]) << "x " << x << " y " << y << " w " << width;
    }
  }
}

// counts_view: the 16-bit formats read in place (padded rows too), the
// same counts as to_counts copies; every other layout is left to to_counts.
TEST(Frame, SixteenBitFramesReadInPlaceAsTheirCounts) {
  const int width = 7, height = 3;
  for (PixelFormat f : {PixelFormat::kMono10, PixelFormat::kMono12, PixelFormat::kMono16}) {
    SCOPED_TRACE(std::string(to_string(f)));
    const std::size_t stride = row_bytes(f, width) + 4;  // padded by two samples
    std::vector<std::uint16_t> words(stride / 2 * height);
    for (std::size_t i = 0; i < words.size(); ++i) words[i] = static_cast<std::uint16_t>((i * 2654435761u) % (1u << bit_depth(f)));
    const std::span<const std::byte> bytes(reinterpret_cast<const std::byte*>(words.data()), stride * (height - 1) + row_bytes(f, width));
    FrameInfo info;
    info.width = width;
    info.height = height;
    info.format = f;
    info.stride = stride;
    const Frame frame(info, bytes, nullptr);
    const auto v = counts_view(frame);
    ASSERT_TRUE(v.has_value());
    EXPECT_EQ(static_cast<const void*>(v->data), static_cast<const void*>(words.data())) << "in place, not a copy";
    EXPECT_EQ(v->stride, stride / 2);
    Image<std::uint16_t> copy;
    ASSERT_TRUE(to_counts(info, bytes, copy).ok());
    for (int y = 0; y < height; ++y)
      for (int x = 0; x < width; ++x) ASSERT_EQ((*v)(x, y), copy(x, y)) << x << " " << y;
    // An odd stride, a short buffer: not in place (to_counts says why).
    FrameInfo odd = info;
    odd.stride = stride - 1;
    EXPECT_FALSE(counts_view(Frame(odd, bytes, nullptr)).has_value());
    EXPECT_FALSE(counts_view(Frame(info, bytes.first(bytes.size() - 1), nullptr)).has_value());
  }
  // 8-bit and packed frames are converted.
  for (PixelFormat f : {PixelFormat::kMono8, PixelFormat::kMono12Packed, PixelFormat::kMono12p}) {
    std::vector<std::byte> bytes(row_bytes(f, width) * height);
    FrameInfo info;
    info.width = width;
    info.height = height;
    info.format = f;
    EXPECT_FALSE(counts_view(Frame(info, bytes, nullptr)).has_value()) << to_string(f);
  }
}

TEST(Frame, ShortBufferIsRefusedWithItsSize) {
  FrameInfo info;
  info.frame_id = 17;
  info.width = 10;
  info.height = 2;
  info.format = PixelFormat::kMono12Packed;
  std::vector<std::byte> bytes(29);  // needs 2 * 15 = 30
  Image<std::uint16_t> out;
  const Status s = to_counts(info, bytes, out);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().code, ErrorCode::kFormat);
  EXPECT_EQ(s.error().message(), "frame 17: 29 bytes, 10 x 2 Mono12Packed needs 30");
}

TEST(Frame, ReleaseRunsOnceWhenTheFrameGoes) {
  int released = 0;
  std::vector<std::byte> buf(4);
  {
    Frame a(FrameInfo{}, buf, [&] { ++released; });
    Frame b = std::move(a);
    EXPECT_TRUE(a.empty());  // NOLINT(bugprone-use-after-move): moved-from is empty by contract
    EXPECT_EQ(released, 0);
    Frame c;
    c = std::move(b);
    EXPECT_EQ(released, 0);
  }
  EXPECT_EQ(released, 1);
}

TEST(Frame, PixelFormatNames) {
  EXPECT_EQ(*parse_pixel_format("Mono12Packed", "f"), PixelFormat::kMono12Packed);
  auto bad = parse_pixel_format("RGB8", "hardware.camera.pixel_format");
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().field, "hardware.camera.pixel_format");
  EXPECT_NE(bad.error().reason.find("Mono16"), std::string::npos) << bad.error().reason;
}

}  // namespace
}  // namespace pmd::hal
