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

Status write_heatmap_png(const Map& map, const HeatmapOptions& options, const std::string& path) {
  return write_png(heatmap_png(map, options), path);
}

Status write_image_heatmap_png(const Image<float>& image, const HeatmapOptions& options, const std::string& path) {
  return write_png(image_heatmap_png(image, options), path);
}

Status write_profile_png(const std::vector<PlotSeries>& series, const ProfilePlotOptions& options, const std::string& path) {
  return write_png(profile_png(series, options), path);
}

}  // namespace pmd
