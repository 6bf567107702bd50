// The plot library's pictures written as files, the way every file pmd
// writes is written (dataset/files.hpp write_file_atomic): the whole PNG to
// a temporary beside `path`, fsynced and renamed over it, so a reader never
// sees a partial file. On failure the temporary is removed and the error is
// kIo naming the path; a picture that cannot be drawn is plot's error.
#pragma once

#include <string>
#include <vector>

#include "common/plot.hpp"
#include "metrology/core/grid.hpp"

namespace pmd {

// The firmware's maps and images as the plot library's plain samples.
MapSamples<double> samples_of(const Map& map);
ImageSamples samples_of(const Image<float>& image);

// Size of the PNG write_heatmap_png / write_image_heatmap_png will produce.
ImageSize heatmap_image_size(const Grid& grid, const HeatmapOptions& options);
ImageSize heatmap_image_size(int image_width, int image_height, const HeatmapOptions& options);

Status write_heatmap_png(const Map& map, const HeatmapOptions& options, const std::string& path);
Status write_image_heatmap_png(const Image<float>& image, const HeatmapOptions& options, const std::string& path);
Status write_profile_png(const std::vector<PlotSeries>& series, const ProfilePlotOptions& options, const std::string& path);

}  // namespace pmd
