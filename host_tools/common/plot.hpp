// Pictures for people: PNG heatmaps of maps (height, curvature, stress) and
// camera-grid images, and line plots of profiles. Not an interchange format
// (that is TIFF + JSON, see docs/dataset-format.md).
//
// Each returns the PNG's bytes; writing them is the caller's (pmd-lab's
// plot_files.hpp through dataset's durable writes, pmdctl's through the
// SDK's save_file_atomic), so this library touches no file.
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "base/status.hpp"

namespace pmd {

enum class Colormap {
  kAuto,       // kDiverging for a symmetric range, else kTurbo
  kTurbo,      // OpenCV's turbo (rainbow-like, high contrast)
  kViridis,    // perceptually uniform
  kDiverging,  // blue (negative) - white (0) - red (positive), ColorBrewer RdBu
};

struct HeatmapOptions {
  std::string title{};
  std::string unit{};                   // colorbar unit, e.g. "um", "1/m", "MPa"
  double scale = 1.0;                  // displayed value = map value * scale (1000: mm -> um)
  double wafer_diameter_mm = 0.0;      // > 0: draw the wafer outline and the notch at -y (maps only)
  bool symmetric = false;              // colour range [-m, m] about 0, m = max |value|
  std::optional<double> vmin{}, vmax{};  // displayed units; override the automatic range
  // > 0: the automatic range spans these percentiles (e.g. 0.5 -> 0.5 % .. 99.5 %),
  // so a few edge outliers do not wash out the map; values beyond saturate.
  double robust_percent = 0.0;
  Colormap colormap = Colormap::kAuto;
  int width_px = 900;                  // 400 .. 4000; the height follows the map's aspect
  bool show_stats = true;              // subtitle with min / max / mean / PV / valid count
  std::string x_label{}, y_label{};    // default "x (mm)", "y (mm)" (maps), "column (px)", "row (px)" (images)
};

// A map as plain values: sample (i, j) at x = x0 + i dx, y = y0 + j dy
// (mm), stored at index j * nx + i (DESIGN.md's map layout: row j = 0 is
// the smallest y); NaN is no data. Float (the SDK's maps) or double (the
// firmware's).
template <class T>
struct MapSamples {
  double x0_mm = 0, y0_mm = 0, dx_mm = 0, dy_mm = 0;
  int nx = 0, ny = 0;
  std::span<const T> values;
};

// A camera-grid image as plain values: pixel (col, row) at index
// row * width + col, row 0 at the top as the camera sees it.
struct ImageSamples {
  int width = 0, height = 0;
  std::span<const float> values;
};

struct PngSize {
  int width = 0, height = 0;
};
// The size of the PNG a heatmap of that extent (mm, or px for an image)
// gets.
PngSize heatmap_png_size(double extent_x, double extent_y, const HeatmapOptions& options);

// World-frame map, +y up (row 0, the smallest y, at the bottom), equal
// scale on both axes, NaN light grey. Errors: "map" empty or inconsistent,
// "map.grid" spacing, "width_px", "scale", "robust_percent", "vmin"/"vmax"
// (non-finite or vmin >= vmax).
Expected<std::vector<unsigned char>> heatmap_png(const MapSamples<double>& map, const HeatmapOptions& options);
Expected<std::vector<unsigned char>> heatmap_png(const MapSamples<float>& map, const HeatmapOptions& options);

// Camera-grid image (e.g. decoded screen coordinate u or v per pixel). Non-finite values light grey.
Expected<std::vector<unsigned char>> image_heatmap_png(const ImageSamples& image, const HeatmapOptions& options);

struct PlotSeries {
  std::string label{};                            // legend entry; empty = none
  std::vector<std::pair<double, double>> points{};  // (x, y); non-finite points are skipped
  bool dashed = false;                            // e.g. a reference instrument
};

struct ProfilePlotOptions {
  std::string title{};
  std::string x_label{};  // e.g. "x (mm)"
  std::string y_label{};  // e.g. "sigma_x (MPa)"
  int width_px = 900;   // 300 .. 4000
  int height_px = 520;  // 200 .. 4000
  std::optional<double> ymin{}, ymax{};
};

// Line plot of up to 8 series with axes, grid, tick labels and a legend.
// A gap in x wider than 3 median spacings breaks the line (missing data
// stays visible). Errors: "series" empty / no finite point / more than 8,
// "width_px", "height_px", "ymin"/"ymax".
Expected<std::vector<unsigned char>> profile_png(const std::vector<PlotSeries>& series, const ProfilePlotOptions& options);

}  // namespace pmd
