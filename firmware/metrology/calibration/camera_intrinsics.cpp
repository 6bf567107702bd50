#include "metrology/calibration/camera_intrinsics.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace pmd {

namespace {

// 8-bit for the detectors, stretched to the image's own maximum: a 12-bit
// image in a 16-bit container would otherwise keep only 16 grey levels.
cv::Mat to_8bit(const BoardImage& b) {
  cv::Mat m(b.image.height, b.image.width, CV_8U);
  std::uint16_t peak = 1;
  for (std::uint16_t v : b.image.data) peak = std::max(peak, v);
  const double scale = 255.0 / peak;
  for (int y = 0; y < b.image.height; ++y) {
    auto* row = m.ptr<std::uint8_t>(y);
    for (int x = 0; x < b.image.width; ++x)
      row[x] = cv::saturate_cast<std::uint8_t>(std::lround(b.image(x, y) * scale));
  }
  return m;
}

std::string join_names(const std::vector<std::string>& names) {
  std::string s;
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (i) s += ", ";
    if (i == 8) {
      s += "... (" + std::to_string(names.size()) + " in all)";
      break;
    }
    s += names[i];
  }
  return s;
}

}  // namespace

Status validate(const CheckerboardSpec& b) {
  if (b.cols < 3 || b.rows < 3) return invalid("board", "needs at least 3x3 inner corners");
  if (b.cols == b.rows) return invalid("board", "use a board with different corner counts along its two sides (orientation)");
  if (!(b.square_mm > 0) || !std::isfinite(b.square_mm)) return invalid("square_mm", "must be > 0");
  return Status::Ok();
}

std::vector<std::string> CameraCalibration::undetected() const {
  std::vector<std::string> out;
  for (const BoardView& v : views)
    if (!v.detected) out.push_back(v.name);
  return out;
}

std::optional<std::vector<Eigen::Vector2d>> detect_checkerboard(const BoardImage& image, const CheckerboardSpec& board) {
  if (image.image.width <= 0 || image.image.height <= 0) return std::nullopt;
  const cv::Mat gray = to_8bit(image);
  const cv::Size pattern(board.cols, board.rows);
  std::vector<cv::Point2f> corners;
  // The classic detector with sub-pixel refinement is fast (and fails fast
  // with FAST_CHECK); the sector-based detector (Duda & Frese 2018), slower
  // but more robust to blur and uneven light, is the fallback.
  bool found = cv::findChessboardCorners(gray, pattern, corners,
                                         cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE |
                                             cv::CALIB_CB_FAST_CHECK);
  if (found) {
    cv::cornerSubPix(gray, corners, cv::Size(7, 7), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 60, 1e-4));
  } else {
    found = cv::findChessboardCornersSB(gray, pattern, corners, cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_ACCURACY);
  }
  if (!found || corners.size() != static_cast<std::size_t>(board.cols * board.rows)) return std::nullopt;
  std::vector<Eigen::Vector2d> out;
  out.reserve(corners.size());
  for (const cv::Point2f& c : corners) out.emplace_back(c.x, c.y);
  return out;
}

namespace {
Expected<CameraCalibration> calibrate_views(std::span<const BoardCorners> views, int width, int height,
                                            const CameraCalibrationOptions& options, const std::string& board_what,
                                            const std::string& board_kind);
}  // namespace

Expected<CameraCalibration> calibrate_camera(std::span<const BoardImage> images, const CheckerboardSpec& board,
                                             const CameraCalibrationOptions& options) {
  PMD_TRY(validate(board));
  if (images.empty()) return invalid("images", "no checkerboard images given");
  const BoardImage& first = images.front();
  if (first.image.width <= 0 || first.image.height <= 0) return invalid(first.name, "empty image");
  for (const BoardImage& b : images) {
    if (b.image.width != first.image.width || b.image.height != first.image.height)
      return invalid(b.name, "image is " + std::to_string(b.image.width) + "x" + std::to_string(b.image.height) +
                                 ", " + first.name + " is " + std::to_string(first.image.width) + "x" +
                                 std::to_string(first.image.height) + ": the images mix camera settings");
    if (b.bit_depth != first.bit_depth)
      return invalid(b.name, "bit depth " + std::to_string(b.bit_depth) + " differs from " + first.name +
                                 "'s " + std::to_string(first.bit_depth) + ": the images mix camera settings");
  }

  std::vector<Eigen::Vector3d> board_points;
  for (int r = 0; r < board.rows; ++r)
    for (int c = 0; c < board.cols; ++c) board_points.emplace_back(c * board.square_mm, r * board.square_mm, 0.0);
  std::vector<BoardCorners> views;
  for (const BoardImage& im : images) {
    BoardCorners v;
    v.name = im.name;
    if (auto corners = detect_checkerboard(im, board)) {
      v.pixel = std::move(*corners);
      v.board_mm = board_points;
    }
    views.push_back(std::move(v));
  }
  std::ostringstream what;
  what << "the board (" << board.cols << "x" << board.rows << " inner corners)";
  return calibrate_views(views, first.image.width, first.image.height, options, what.str(), "checkerboard");
}

Expected<CameraCalibration> calibrate_camera_from_corners(std::span<const BoardCorners> views, int width, int height,
                                                          const CameraCalibrationOptions& options) {
  return calibrate_views(views, width, height, options, "the board", "board");
}

namespace {

// `board_what` and `board_kind` only word the messages.
Expected<CameraCalibration> calibrate_views(std::span<const BoardCorners> views, int width, int height,
                                            const CameraCalibrationOptions& options, const std::string& board_what,
                                            const std::string& board_kind) {
  if (views.empty()) return invalid("images", "no board views given");
  if (width <= 0 || height <= 0) return invalid("width", "camera size must be > 0");
  CameraCalibration out;
  std::vector<std::vector<cv::Point3f>> object_points;
  std::vector<std::vector<cv::Point2f>> image_points;
  std::vector<std::size_t> view_of;  // detected view -> index in `views`
  for (std::size_t i = 0; i < views.size(); ++i) {
    const BoardCorners& bc = views[i];
    if (bc.board_mm.size() != bc.pixel.size())
      return invalid(bc.name, std::to_string(bc.board_mm.size()) + " board points for " +
                                  std::to_string(bc.pixel.size()) + " pixels");
    BoardView v;
    v.name = bc.name;
    if (bc.size() >= kMinBoardCorners) {
      std::vector<cv::Point3f> obj;
      std::vector<cv::Point2f> pts;
      for (std::size_t k = 0; k < bc.size(); ++k) {
        if (!bc.pixel[k].allFinite() || !bc.board_mm[k].allFinite())
          return invalid(bc.name, "corner " + std::to_string(k) + " is not finite");
        obj.emplace_back(static_cast<float>(bc.board_mm[k].x()), static_cast<float>(bc.board_mm[k].y()),
                         static_cast<float>(bc.board_mm[k].z()));
        pts.emplace_back(static_cast<float>(bc.pixel[k].x()), static_cast<float>(bc.pixel[k].y()));
      }
      v.detected = true;
      v.corners = static_cast<int>(bc.size());
      object_points.push_back(std::move(obj));
      image_points.push_back(std::move(pts));
      view_of.push_back(i);
      out.corners.push_back(bc);
    }
    out.views.push_back(v);
  }
  if (static_cast<int>(image_points.size()) < options.min_images) {
    std::ostringstream os;
    os << board_what << " was found in " << image_points.size() << " of " << views.size() << " images, need >= " << options.min_images;
    const auto missing = out.undetected();
    if (!missing.empty()) os << "; not detected: " << join_names(missing);
    return Error{ErrorCode::kDegenerate, "images", os.str()};
  }

  int flags = 0;
  if (options.fix_k3) flags |= cv::CALIB_FIX_K3;
  if (options.fix_tangential) flags |= cv::CALIB_ZERO_TANGENT_DIST;
  if (options.square_pixels) flags |= cv::CALIB_FIX_ASPECT_RATIO;  // the ratio of the initial K (eye: 1)
  const cv::Size size(width, height);
  cv::Mat K = cv::Mat::eye(3, 3, CV_64F), dist = cv::Mat::zeros(5, 1, CV_64F);
  std::vector<cv::Mat> rvecs, tvecs;
  cv::Mat std_intr, std_extr, per_view;
  double rms = 0;
  try {
    rms = cv::calibrateCamera(object_points, image_points, size, K, dist, rvecs, tvecs, std_intr, std_extr, per_view,
                              flags, cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-12));
  } catch (const cv::Exception& e) {
    return Error{ErrorCode::kNumerical, "images", std::string("camera calibration failed: ") + e.what()};
  }
  if (!std::isfinite(rms)) return Error{ErrorCode::kNumerical, "images", "camera calibration did not converge"};

  CameraModel& cam = out.camera;
  cam.width = size.width;
  cam.height = size.height;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) cam.K(r, c) = K.at<double>(r, c);
  cam.K(1, 0) = cam.K(2, 0) = cam.K(2, 1) = 0.0;
  cam.K(2, 2) = 1.0;
  for (int k = 0; k < 5; ++k) cam.dist[static_cast<std::size_t>(k)] = dist.at<double>(k);
  out.rms_px = rms;
  auto sd = [&](int k) { return k < std_intr.rows ? std_intr.at<double>(k) : 0.0; };
  out.std.fx = options.square_pixels ? sd(1) : sd(0);  // with a fixed aspect only fy is free; fx follows it
  out.std.fy = sd(1);
  out.std.cx = sd(2);
  out.std.cy = sd(3);
  for (int k = 0; k < 5; ++k) out.std.dist[static_cast<std::size_t>(k)] = sd(4 + k);
  for (std::size_t k = 0; k < view_of.size(); ++k) {
    BoardView& v = out.views[view_of[k]];
    v.rms_px = per_view.at<double>(static_cast<int>(k));
    if (v.rms_px > options.warn_view_rms_px)
      out.warnings.push_back(v.name + ": reprojection RMS " + std::to_string(v.rms_px) +
                             " px is high (motion blur, bent board or misdetection?)");
  }
  for (std::size_t k = 0; k < view_of.size(); ++k) {
    cv::Mat Rm;
    cv::Rodrigues(rvecs[k], Rm);
    BoardPose p;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) p.R(r, c) = Rm.at<double>(r, c);
      p.t(r) = tvecs[k].at<double>(r);
    }
    out.board_poses.push_back(p);
  }
  for (const std::string& n : out.undetected()) out.warnings.push_back(n + ": " + board_kind + " not detected, image not used");
  PMD_TRY(validate(cam, "camera"));
  return out;
}

}  // namespace

}  // namespace pmd
