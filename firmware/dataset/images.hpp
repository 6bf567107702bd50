// Frames (grayscale PNG, raw counts) and maps (single-channel float32 TIFF,
// NaN = no data) on disk. Writes are atomic; reads name the file on error.
#pragma once

#include <cstdint>
#include <filesystem>

#include "metrology/core/grid.hpp"
#include "metrology/core/status.hpp"

namespace pmd {

// 8-bit PNG when every count fits in 8 bits and bit_depth <= 8, else 16-bit.
Status write_frame_png(const std::filesystem::path& path, const Image<std::uint16_t>& img, int bit_depth);
Expected<Image<std::uint16_t>> read_frame_png(const std::filesystem::path& path);

Status write_tiff(const std::filesystem::path& path, const Image<float>& img);
Expected<Image<float>> read_tiff(const std::filesystem::path& path);

// A Map as float32 TIFF: column i, row j is x0 + i*dx, y0 + j*dy, row 0 at
// the smallest y. The grid itself lives in the result's summary.json or in
// a sidecar (see write_map_with_sidecar).
Status write_map_tiff(const std::filesystem::path& path, const Map& map);
Expected<Map> read_map_tiff(const std::filesystem::path& path, const Grid& grid);

// Standalone map: TIFF plus "<path>.json" holding the grid and unit.
Status write_map_with_sidecar(const std::filesystem::path& path, const Map& map, const std::string& unit);
Expected<Map> read_map_with_sidecar(const std::filesystem::path& path);

}  // namespace pmd
