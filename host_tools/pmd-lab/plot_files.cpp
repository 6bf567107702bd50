#include "pmd-lab/plot_files.hpp"

#include <span>

#include "dataset/files.hpp"

namespace pmd {
namespace {

Status write_png(const Expected<std::vector<unsigned char>>& png, const std::string& path) {
  if (!png.ok()) return png.error();
  return write_file_atomic(path, std::span<const unsigned char>(png->data(), png->size()));
}

}  // namespace

MapSamples<double> samples_of(const Map& map) {
  const Grid& g = map.grid;
  return {g.x0_mm, g.y0_mm, g.dx_mm, g.dy_mm, g.nx, g.ny, std::span<const double>(map.v)};
}

ImageSamples samples_of(const Image<float>& image) { return {image.width, image.height, std::span<const float>(image.data)}; }

ImageSize heatmap_image_size(const Grid& g, const HeatmapOptions& options) {
  const PngSize s = heatmap_png_size(g.nx * g.dx_mm, g.ny * g.dy_mm, options);
  return {s.width, s.height};
}

ImageSize heatmap_image_size(int image_width, int image_height, const HeatmapOptions& options) {
  const PngSize s = heatmap_png_size(image_width, image_height, options);
  return {s.width, s.height};
}

Status write_heatmap_png(const Map& map, const HeatmapOptions& options, const std::string& path) {
  return write_png(heatmap_png(samples_of(map), options), path);
}

Status write_image_heatmap_png(const Image<float>& image, const HeatmapOptions& options, const std::string& path) {
  return write_png(image_heatmap_png(samples_of(image), options), path);
}

Status write_profile_png(const std::vector<PlotSeries>& series, const ProfilePlotOptions& options, const std::string& path) {
  return write_png(profile_png(series, options), path);
}

}  // namespace pmd
