#include "dataset/images.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "dataset/files.hpp"
#include "dataset/json_fields.hpp"
#include "dataset/result.hpp"

namespace pmd {

namespace fs = std::filesystem;

namespace {

Status encode_and_write(const fs::path& path, const cv::Mat& m, const char* ext, const std::vector<int>& params = {}) {
  std::vector<unsigned char> buf;
  bool ok = false;
  try {
    ok = cv::imencode(ext, m, buf, params);
  } catch (const cv::Exception& e) {
    return Error{ErrorCode::kIo, path.string(), std::string("cannot encode: ") + e.what()};
  }
  if (!ok) return Error{ErrorCode::kIo, path.string(), "cannot encode image"};
  return write_file_atomic(path, buf);
}

Expected<cv::Mat> read_any(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return Error{ErrorCode::kNotFound, path.string(), "no such file"};
  cv::Mat m;
  try {
    m = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception&) {
    m = cv::Mat();
  }
  if (m.empty()) return Error{ErrorCode::kFormat, path.string(), "not a readable image"};
  return m;
}

}  // namespace

Status write_frame_png(const fs::path& path, const Image<std::uint16_t>& img, int bit_depth) {
  // Compression level 1: frames are noisy, higher levels cost much time
  // and save little.
  const std::vector<int> params{cv::IMWRITE_PNG_COMPRESSION, 1};
  cv::Mat m16(img.height, img.width, CV_16UC1, const_cast<std::uint16_t*>(img.data.data()));
  if (bit_depth <= 8) {
    cv::Mat m8;
    m16.convertTo(m8, CV_8UC1);
    return encode_and_write(path, m8, ".png", params);
  }
  return encode_and_write(path, m16, ".png", params);
}

Expected<Image<std::uint16_t>> read_frame_png(const fs::path& path) {
  PMD_TRY_ASSIGN(cv::Mat m, read_any(path));
  if (m.channels() != 1) return Error{ErrorCode::kFormat, path.string(), "frame must be single-channel grayscale"};
  if (m.depth() == CV_8U) m.convertTo(m, CV_16U);
  if (m.depth() != CV_16U) return Error{ErrorCode::kFormat, path.string(), "frame must be 8- or 16-bit"};
  Image<std::uint16_t> out(m.cols, m.rows);
  for (int y = 0; y < m.rows; ++y) {
    const auto* row = m.ptr<std::uint16_t>(y);
    std::copy(row, row + m.cols, &out(0, y));
  }
  return out;
}

Status write_tiff(const fs::path& path, const Image<float>& img) {
  cv::Mat m(img.height, img.width, CV_32FC1, const_cast<float*>(img.data.data()));
  return encode_and_write(path, m, ".tiff");
}

Expected<Image<float>> read_tiff(const fs::path& path) {
  PMD_TRY_ASSIGN(cv::Mat m, read_any(path));
  if (m.type() != CV_32FC1) return Error{ErrorCode::kFormat, path.string(), "must be a single-channel float32 TIFF"};
  Image<float> out(m.cols, m.rows);
  for (int y = 0; y < m.rows; ++y) {
    const auto* row = m.ptr<float>(y);
    std::copy(row, row + m.cols, &out(0, y));
  }
  return out;
}

Status write_map_tiff(const fs::path& path, const Map& map) {
  Image<float> img(map.grid.nx, map.grid.ny);
  for (std::size_t i = 0; i < map.v.size(); ++i) img.data[i] = static_cast<float>(map.v[i]);
  return write_tiff(path, img);
}

Expected<Map> read_map_tiff(const fs::path& path, const Grid& grid) {
  PMD_TRY_ASSIGN(Image<float> img, read_tiff(path));
  if (img.width != grid.nx || img.height != grid.ny)
    return Error{ErrorCode::kFormat, path.string(),
                 "is " + std::to_string(img.width) + "x" + std::to_string(img.height) + ", the grid is " +
                     std::to_string(grid.nx) + "x" + std::to_string(grid.ny)};
  Map m(grid);
  for (std::size_t i = 0; i < m.v.size(); ++i) m.v[i] = img.data[i];
  return m;
}

Status write_map_with_sidecar(const fs::path& path, const Map& map, const std::string& unit) {
  PMD_TRY(write_map_tiff(path, map));
  nlohmann::json side{{"format", "pmd-map/1"}, {"grid", grid_to_json(map.grid)}, {"unit", unit}};
  return write_text_atomic(path.string() + ".json", side.dump(2) + "\n");
}

Expected<Map> read_map_with_sidecar(const fs::path& path) {
  const fs::path side = path.string() + ".json";
  PMD_TRY_ASSIGN(const nlohmann::json j, jf::read_json_file(side));
  PMD_TRY_ASSIGN(const nlohmann::json* g, jf::member(j, "grid", side.string()));
  PMD_TRY_ASSIGN(Grid grid, grid_from_json(*g, side.string() + ":grid"));
  return read_map_tiff(path, grid);
}

}  // namespace pmd
