// The two image formats of the tool's files, encoded and decoded in
// memory with libpng and libtiff directly (internal to pmd_dataset; the
// public face is images.hpp). pmdd does not load OpenCV's imgcodecs for
// them, which brings GDAL, GDCM and a hundred other libraries with it
// (40 MB of a daemon's resident memory; docs/decisions.md "Memory").
//
// The decoders trust nothing: each is called after images.cpp's header
// check has bounded the size, and must find that same size, one channel
// and the sample format the header claims.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "metrology/core/grid.hpp"
#include "metrology/core/image_view.hpp"
#include "base/status.hpp"

namespace pmd::codec {

// An 8- or 16-bit grayscale PNG of width x height (interlaced or not),
// as 16-bit counts (8-bit samples are widened, not scaled).
Expected<Image<std::uint16_t>> decode_gray_png(std::span<const unsigned char> bytes, int width, int height,
                                               const std::string& name);

// A grayscale PNG, 8-bit when bit_depth <= 8 (counts above 255 refused),
// 16-bit otherwise; zlib level `level` (1: frames are noisy, higher levels
// cost much time and save little), the "up" filter on every row and
// Huffman coding only (codecs.cpp says why).
Expected<std::vector<unsigned char>> encode_gray_png(ImageView<std::uint16_t> img, int bit_depth, int level,
                                                     const std::string& name);

// A single-channel float32 TIFF of width x height, strips or tiles, any
// compression libtiff reads.
Expected<Image<float>> decode_float_tiff(std::span<const unsigned char> bytes, int width, int height,
                                         const std::string& name);

// A single-channel float32 TIFF: Deflate with the floating-point predictor
// (TIFF Technical Note 3) at zlib level `zip_level` (0: uncompressed),
// strips of about 64 KiB; every TIFF reader reads it. Level 1 is what the
// tool stores (docs/performance.md "Stored maps").
inline constexpr int kMapZipLevel = 1;
Expected<std::vector<unsigned char>> encode_float_tiff(const Image<float>& img, const std::string& name,
                                                       int zip_level = kMapZipLevel);

}  // namespace pmd::codec
