// Frames (grayscale PNG, raw counts) and maps (single-channel float32 TIFF,
// NaN = no data) on disk. Writes are atomic; reads name the file on error.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>

#include "metrology/core/grid.hpp"
#include "metrology/core/image_view.hpp"
#include "base/status.hpp"

namespace pmd {

// The size an image file declares, read from its header without decoding:
// the PNG IHDR chunk; the first TIFF directory's ImageWidth/ImageLength
// (classic and BigTIFF, either byte order). Checked against
// limits::kMaxImageSidePx / kMaxImagePixels. The TIFF reader also refuses
// anything but one float32 sample a pixel and repeated sizing tags, the PNG
// reader anything but 8- or 16-bit grayscale. Errors name `name`.
Expected<ImageSize> png_header_size(std::span<const unsigned char> bytes, const std::string& name);
Expected<ImageSize> tiff_header_size(std::span<const unsigned char> bytes, const std::string& name);

// 8-bit PNG when every count fits in 8 bits and bit_depth <= 8, else 16-bit.
Status write_frame_png(const std::filesystem::path& path, const Image<std::uint16_t>& img, int bit_depth);
// The same from rows that live elsewhere (a camera buffer, any stride).
Status write_frame_png(const std::filesystem::path& path, ImageView<std::uint16_t> img, int bit_depth);
// Reads a grayscale 8- or 16-bit PNG frame. The header is checked before
// decoding: against the limits, and against `expected` (the dataset's
// camera.width x height) when given, so a frame can never make the reader
// allocate more than declared.
// A mismatch reads "NAME: is 64x48, camera.width x height is 1920x1200",
// `expected_name` being what declared the size.
Expected<Image<std::uint16_t>> read_frame_png(const std::filesystem::path& path,
                                              std::optional<ImageSize> expected = std::nullopt,
                                              const std::string& expected_name = "camera.width x height");
Expected<Image<std::uint16_t>> decode_frame_png(std::span<const unsigned char> bytes, const std::string& name,
                                                std::optional<ImageSize> expected = std::nullopt,
                                                const std::string& expected_name = "camera.width x height");

Status write_tiff(const std::filesystem::path& path, const Image<float>& img);
// Reads a single-channel float32 TIFF; the header is checked before
// decoding (limits, and `expected` when given).
Expected<Image<float>> read_tiff(const std::filesystem::path& path, std::optional<ImageSize> expected = std::nullopt,
                                 const std::string& expected_name = "the grid");
Expected<Image<float>> decode_tiff(std::span<const unsigned char> bytes, const std::string& name,
                                   std::optional<ImageSize> expected = std::nullopt,
                                   const std::string& expected_name = "the grid");

// A Map as float32 TIFF: column i, row j is x0 + i*dx, y0 + j*dy, row 0 at
// the smallest y. The grid itself lives in the result's summary.json or in
// a sidecar (see write_map_with_sidecar).
Status write_map_tiff(const std::filesystem::path& path, const Map& map);
Expected<Map> read_map_tiff(const std::filesystem::path& path, const Grid& grid);

// Standalone map: TIFF plus "<path>.json" holding the grid and unit.
Status write_map_with_sidecar(const std::filesystem::path& path, const Map& map, const std::string& unit);
Expected<Map> read_map_with_sidecar(const std::filesystem::path& path);

}  // namespace pmd
