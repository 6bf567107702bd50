// PNG and TIFF sizes are read from the header and checked before decoding.
#include "dataset/images.hpp"

#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "dataset/result.hpp"
#include "metrology/core/limits.hpp"

namespace pmd {
namespace {

namespace fs = std::filesystem;
using Bytes = std::vector<unsigned char>;

void put_be32(Bytes& b, std::size_t at, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) b[at + static_cast<std::size_t>(k)] = static_cast<unsigned char>(v >> (24 - 8 * k));
}

// A real 16-bit grayscale PNG from OpenCV's encoder.
Bytes encoded_png(int w, int h) {
  cv::Mat m(h, w, CV_16UC1, cv::Scalar(1000));
  std::vector<unsigned char> buf;
  EXPECT_TRUE(cv::imencode(".png", m, buf));
  return buf;
}

// The same file with the IHDR size changed (the CRC no longer matches, so
// a decoder that got this far would refuse it for another reason).
Bytes with_png_size(Bytes b, std::uint32_t w, std::uint32_t h) {
  put_be32(b, 16, w);
  put_be32(b, 20, h);
  return b;
}

TEST(PngHeader, ReadsTheSizeOfARealPng) {
  const auto s = png_header_size(encoded_png(7, 5), "f.png");
  ASSERT_TRUE(s.ok()) << s.error().message();
  EXPECT_EQ(*s, (ImageSize{7, 5}));
  const auto img = decode_frame_png(encoded_png(7, 5), "f.png");
  ASSERT_TRUE(img.ok()) << img.error().message();
  EXPECT_EQ(img->width, 7);
  EXPECT_EQ(img->height, 5);
  EXPECT_EQ(img->data[0], 1000);
}

TEST(PngHeader, OversizeIsRefusedBeforeDecoding) {
  // 2^31 - 1 px wide; then sides within 32768 but 30000 x 30000 px in all.
  // Both messages are the header check's: a decode would have failed on
  // the CRC with "not a readable image".
  auto r = decode_frame_png(with_png_size(encoded_png(7, 5), 2147483647u, 1), "f.png");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "f.png");
  EXPECT_EQ(r.error().code, ErrorCode::kFormat);
  EXPECT_NE(r.error().reason.find("width 2147483647 px is outside 1..32768 px"), std::string::npos) << r.error().reason;
  r = decode_frame_png(with_png_size(encoded_png(7, 5), 30000, 30000), "f.png");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().reason.find("above the limit of 268435456 px"), std::string::npos) << r.error().reason;
}

TEST(PngHeader, DeclaredSizeMustMatchBeforeDecoding) {
  // The dataset says 64 x 48; the file says 7 x 5.
  const auto r = decode_frame_png(encoded_png(7, 5), "f.png", ImageSize{64, 48});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().reason, "is 7x5, camera.width x height is 64x48");
}

TEST(PngHeader, RefusesWhatIsNotAGrayscalePng) {
  EXPECT_EQ(png_header_size(Bytes{1, 2, 3}, "f.png").error().reason, "not a PNG file");
  cv::Mat rgb(4, 4, CV_8UC3, cv::Scalar(1, 2, 3));
  Bytes buf;
  ASSERT_TRUE(cv::imencode(".png", rgb, buf));
  EXPECT_EQ(png_header_size(buf, "f.png").error().reason, "frame must be single-channel grayscale");
  Bytes jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", cv::Mat(4, 4, CV_8UC1, cv::Scalar(9)), jpeg));
  EXPECT_EQ(decode_frame_png(jpeg, "f.png").error().reason, "not a PNG file");
}

Bytes encoded_tiff(int w, int h) {
  cv::Mat m(h, w, CV_32FC1, cv::Scalar(0.25));
  Bytes buf;
  EXPECT_TRUE(cv::imencode(".tiff", m, buf));
  return buf;
}

// A minimal classic TIFF header and one directory: width, length, 32 bits
// per sample, samples per pixel, IEEE float samples, as LONG / SHORT
// entries. Enough for the header check; no pixel data.
Bytes tiff_header(bool little, std::uint32_t w, std::uint32_t h, std::uint16_t samples) {
  Bytes b;
  auto u16 = [&](std::uint32_t v) {
    if (little) b.insert(b.end(), {static_cast<unsigned char>(v), static_cast<unsigned char>(v >> 8)});
    else b.insert(b.end(), {static_cast<unsigned char>(v >> 8), static_cast<unsigned char>(v)});
  };
  auto u32 = [&](std::uint32_t v) {
    if (little) { u16(v & 0xffff); u16(v >> 16); }
    else { u16(v >> 16); u16(v & 0xffff); }
  };
  b.push_back(little ? 'I' : 'M');
  b.push_back(little ? 'I' : 'M');
  u16(42);
  u32(8);
  u16(5);
  u16(256); u16(4); u32(1); u32(w);
  u16(257); u16(4); u32(1); u32(h);
  u16(258); u16(3); u32(1); u16(32); u16(0);
  u16(277); u16(3); u32(1); u16(samples); u16(0);
  u16(339); u16(3); u32(1); u16(3); u16(0);
  u32(0);
  return b;
}

TEST(TiffHeader, ReadsTheSizeOfOpenCvsTiff) {
  const auto s = tiff_header_size(encoded_tiff(9, 4), "m.tif");
  ASSERT_TRUE(s.ok()) << s.error().message();
  EXPECT_EQ(*s, (ImageSize{9, 4}));
  const auto img = decode_tiff(encoded_tiff(9, 4), "m.tif");
  ASSERT_TRUE(img.ok()) << img.error().message();
  EXPECT_FLOAT_EQ(img->data[35], 0.25f);
}

TEST(TiffHeader, ReadsBothByteOrders) {
  for (bool little : {true, false}) {
    const auto s = tiff_header_size(tiff_header(little, 300, 200, 1), "m.tif");
    ASSERT_TRUE(s.ok()) << s.error().message();
    EXPECT_EQ(*s, (ImageSize{300, 200}));
  }
}

TEST(TiffHeader, OversizeAndMultiChannelAreRefusedBeforeDecoding) {
  auto s = tiff_header_size(tiff_header(true, 2147483647u, 1, 1), "m.tif");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().reason.find("width 2147483647 px is outside 1..32768 px"), std::string::npos) << s.error().reason;
  s = tiff_header_size(tiff_header(false, 20000, 20000, 1), "m.tif");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().reason.find("above the limit of 268435456 px"), std::string::npos) << s.error().reason;
  s = tiff_header_size(tiff_header(true, 10, 10, 65535), "m.tif");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().reason, "must be a single-channel float32 TIFF");
}

TEST(TiffHeader, TilesLargerThanTheImageAreRefused) {
  // A 20 x 10 image may have 32 x 16 tiles (multiples of 16), not 4096 x 4096.
  Bytes b = tiff_header(true, 20, 10, 1);
  // Drop the next-directory offset, add two entries. (erase, not
  // resize(size() - 4): GCC 12 at -O1 with ASan cannot see that size() >= 4
  // and stops on -Wstringop-overflow.)
  b.erase(b.end() - 4, b.end());
  b[8] = 7;
  for (std::uint32_t tag : {322u, 323u}) {
    const std::uint32_t v = 4096;
    for (std::uint32_t x : {tag & 0xffu, tag >> 8, 4u, 0u, 1u, 0u, 0u, 0u, v & 0xffu, (v >> 8) & 0xffu, 0u, 0u})
      b.push_back(static_cast<unsigned char>(x));
  }
  b.insert(b.end(), 4, 0);
  const auto s = tiff_header_size(b, "m.tif");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().reason, "TIFF tiles are larger than the image");
}

TEST(TiffHeader, DirectoryOutsideTheFileIsRefused) {
  Bytes b = tiff_header(true, 10, 10, 1);
  b[4] = 0xff;  // IFD offset far past the end
  EXPECT_EQ(tiff_header_size(b, "m.tif").error().reason, "TIFF directory lies outside the file");
  b = tiff_header(true, 10, 10, 1);
  b[8] = 0xff;  // 255 entries in a directory of 5
  EXPECT_EQ(tiff_header_size(b, "m.tif").error().reason, "TIFF directory runs past the end of the file");
}

TEST(TiffHeader, MapMustMatchItsGridBeforeDecoding) {
  const fs::path p = fs::temp_directory_path() / "pmd_images_map.tif";
  {
    const Bytes b = encoded_tiff(9, 4);
    std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
  }
  Grid g;
  g.nx = 4;
  g.ny = 9;
  const auto r = read_map_tiff(p, g);
  fs::remove(p);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, p.string());
  EXPECT_EQ(r.error().reason, "is 9x4, the grid is 4x9");
}

// An image whose samples are not width x height (built by hand) is
// refused by the writers before they read a row, and nothing is written.
TEST(ImageWriters, ImagesWithoutWidthTimesHeightSamplesAreRefused) {
  const fs::path d = fs::temp_directory_path() / ("pmd_writers_" + std::to_string(::getpid()));
  fs::create_directories(d);
  Image<std::uint16_t> frame(8, 4);
  frame.height = 5;  // 40 samples for 8 x 5
  const Status png = write_frame_png(d / "f.png", frame, 12);
  ASSERT_FALSE(png.ok());
  EXPECT_EQ(png.error().reason, "empty image, or not width x height samples");
  EXPECT_FALSE(fs::exists(d / "f.png"));
  Image<float> map(8, 4);
  map.width = 9;
  const Status tif = write_tiff(d / "m.tif", map);
  ASSERT_FALSE(tif.ok());
  EXPECT_EQ(tif.error().reason, "empty image, or not width x height samples");
  EXPECT_FALSE(fs::exists(d / "m.tif"));
  fs::remove_all(d);
}

TEST(GridFromJson, NodeCountIsBounded) {
  const nlohmann::json j{{"x0_mm", 0}, {"y0_mm", 0}, {"dx_mm", 1}, {"dy_mm", 1}, {"nx", 100000}, {"ny", 100000}};
  const auto g = grid_from_json(j, "grid");
  ASSERT_FALSE(g.ok());
  EXPECT_EQ(g.error().field, "grid.nx");
  EXPECT_NE(g.error().reason.find("above the limit of 16777216"), std::string::npos) << g.error().reason;
}

}  // namespace
}  // namespace pmd
