#include "dataset/charuco.hpp"

#include <algorithm>
#include <cmath>
#include <optional>
#include <utility>

#include <opencv2/aruco.hpp>
#include <opencv2/aruco/charuco.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace pmd {

namespace {

std::optional<cv::aruco::PREDEFINED_DICTIONARY_NAME> dictionary_id(const std::string& name) {
  using namespace cv::aruco;
  static const std::pair<const char*, PREDEFINED_DICTIONARY_NAME> table[] = {
      {"4x4_50", DICT_4X4_50},   {"4x4_100", DICT_4X4_100},   {"4x4_250", DICT_4X4_250},   {"4x4_1000", DICT_4X4_1000},
      {"5x5_50", DICT_5X5_50},   {"5x5_100", DICT_5X5_100},   {"5x5_250", DICT_5X5_250},   {"5x5_1000", DICT_5X5_1000},
      {"6x6_50", DICT_6X6_50},   {"6x6_100", DICT_6X6_100},   {"6x6_250", DICT_6X6_250},   {"6x6_1000", DICT_6X6_1000},
      {"7x7_50", DICT_7X7_50},   {"7x7_100", DICT_7X7_100},   {"7x7_250", DICT_7X7_250},   {"7x7_1000", DICT_7X7_1000}};
  for (const auto& [n, id] : table)
    if (name == n) return id;
  return std::nullopt;
}

Expected<cv::Ptr<cv::aruco::CharucoBoard>> make_board(const CharucoSpec& b) {
  PMD_TRY(validate(b));
  const auto dict = cv::aruco::getPredefinedDictionary(*dictionary_id(b.dictionary));
  return cv::aruco::CharucoBoard::create(b.squares_x, b.squares_y, static_cast<float>(b.square_mm),
                                         static_cast<float>(b.marker_mm), dict);
}

// 8-bit for the detector, stretched to the image's own maximum (12-bit
// data in 16-bit containers; as calibrate_camera does).
cv::Mat to_8bit(const BoardImage& b) {
  cv::Mat m(b.image.height, b.image.width, CV_8U);
  std::uint16_t peak = 1;
  for (std::uint16_t v : b.image.data) peak = std::max(peak, v);
  const double scale = 255.0 / peak;
  for (int y = 0; y < b.image.height; ++y) {
    auto* row = m.ptr<std::uint8_t>(y);
    for (int x = 0; x < b.image.width; ++x) row[x] = cv::saturate_cast<std::uint8_t>(std::lround(b.image(x, y) * scale));
  }
  return m;
}

}  // namespace

Status validate(const CharucoSpec& b) {
  if (b.squares_x < 3) return invalid("squares_x", "needs at least 3 squares");
  if (b.squares_y < 3) return invalid("squares_y", "needs at least 3 squares");
  if (b.squares_x > 200 || b.squares_y > 200) return invalid("squares_x", "more than 200 squares along a side");
  if (!(b.square_mm > 0) || !std::isfinite(b.square_mm)) return invalid("square_mm", "must be > 0");
  if (!(b.marker_mm > 0) || !(b.marker_mm < b.square_mm)) return invalid("marker_mm", "must be > 0 and < square_mm");
  const auto id = dictionary_id(b.dictionary);
  if (!id) return invalid("dictionary", "'" + b.dictionary + "' is not one of 4x4_50 ... 7x7_1000");
  const int white = b.squares_x * b.squares_y / 2;
  const int size = cv::aruco::getPredefinedDictionary(*id)->bytesList.rows;
  if (white > size)
    return invalid("dictionary", b.dictionary + " has " + std::to_string(size) + " markers, the board needs " +
                                     std::to_string(white));
  return Status::Ok();
}

Expected<std::vector<Eigen::Vector3d>> charuco_corners(const CharucoSpec& b) {
  PMD_TRY_ASSIGN(auto board, make_board(b));
  std::vector<Eigen::Vector3d> out;
  for (const cv::Point3f& p : board->chessboardCorners) out.emplace_back(p.x, p.y, p.z);
  return out;
}

Expected<std::vector<CharucoMarker>> charuco_markers(const CharucoSpec& b) {
  PMD_TRY_ASSIGN(auto board, make_board(b));
  const cv::Ptr<cv::aruco::Dictionary>& dict = board->dictionary;
  std::vector<CharucoMarker> out;
  for (std::size_t k = 0; k < board->ids.size(); ++k) {
    CharucoMarker m;
    m.id = board->ids[k];
    for (std::size_t c = 0; c < 4; ++c)
      m.corners_mm[c] = Eigen::Vector2d(board->objPoints[k][c].x, board->objPoints[k][c].y);
    const cv::Mat bits = cv::aruco::Dictionary::getBitsFromByteList(dict->bytesList.rowRange(m.id, m.id + 1),
                                                                     dict->markerSize);
    const int n = dict->markerSize + 2;
    m.cells_per_side = n;
    m.cells.assign(static_cast<std::size_t>(n * n), 0);
    for (int r = 0; r < dict->markerSize; ++r)
      for (int c = 0; c < dict->markerSize; ++c)
        m.cells[static_cast<std::size_t>((r + 1) * n + c + 1)] = bits.at<std::uint8_t>(r, c) ? 1 : 0;
    out.push_back(std::move(m));
  }
  return out;
}

namespace {

Expected<BoardCorners> detect(const cv::Ptr<cv::aruco::CharucoBoard>& board, const BoardImage& image, BoardCorners out) {
  const cv::Mat gray = to_8bit(image);
  auto params = cv::aruco::DetectorParameters::create();
  params->cornerRefinementMethod = cv::aruco::CORNER_REFINE_SUBPIX;
  std::vector<std::vector<cv::Point2f>> marker_corners;
  std::vector<int> marker_ids;
  cv::aruco::detectMarkers(gray, board->dictionary, marker_corners, marker_ids, params);
  if (marker_ids.size() < 2) return out;
  std::vector<cv::Point2f> corners;
  std::vector<int> ids;
  // Without a camera model: each corner from the homography of its
  // neighbouring markers (minMarkers = 2: a corner is taken only between
  // two markers that were both found), then cornerSubPix.
  cv::aruco::interpolateCornersCharuco(marker_corners, marker_ids, gray, board, corners, ids);
  if (corners.empty()) return out;
  // OpenCV 4.6 returns these corners 0.5 px off along x and y (it shifts
  // them by -0.5 px for cornerSubPix and back by +0.5 px after, but
  // cornerSubPix converges to the saddle point whatever the start: the
  // shift back is a bias: opencv#25539, fixed upstream by opencv#28380). Measured
  // here on simulated boards: 0.71 px RMS against the truth, the principal
  // point 0.54 px off. So refine once more in cornerSubPix's own pixel
  // convention, the one findChessboardCorners and this project use (pixel
  // (0, 0) the centre of the first pixel). The window (11 x 11) stays
  // clear of the markers while their inset from the square's corner,
  // (square - marker) / 2 along each side, spans more than ~7 px in the
  // image.
  cv::cornerSubPix(gray, corners, cv::Size(5, 5), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 60, 1e-4));
  for (std::size_t i = 0; i < ids.size(); ++i) {
    const int id = ids[i];
    if (id < 0 || static_cast<std::size_t>(id) >= board->chessboardCorners.size()) continue;
    const cv::Point3f& p = board->chessboardCorners[static_cast<std::size_t>(id)];
    out.board_mm.emplace_back(p.x, p.y, p.z);
    out.pixel.emplace_back(corners[i].x, corners[i].y);
  }
  return out;
}

}  // namespace

Expected<BoardCorners> detect_charuco(const BoardImage& image, const CharucoSpec& b) {
  PMD_TRY_ASSIGN(auto board, make_board(b));
  if (image.image.width <= 0 || image.image.height <= 0) return invalid(image.name, "empty image");
  BoardCorners out;
  out.name = image.name;
  // OpenCV reports trouble by exception; none leaves this Expected API.
  return catch_bad_alloc(image.name, [&]() -> Expected<BoardCorners> {
    try {
      return detect(board, image, std::move(out));
    } catch (const cv::Exception& e) {
      return Error{ErrorCode::kNumerical, image.name, std::string("ChArUco detection failed: ") + e.what()};
    }
  });
}

}  // namespace pmd
